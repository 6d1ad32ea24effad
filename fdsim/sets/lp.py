"""Linear programmes with equality constraints and bounds, solved by HiGHS.

``minimize c^T x  subject to  A x = b,  lower <= x <= upper``.

Every LP of fdsim goes through :func:`solve`: the MDF certificate (proof of
Theorem 5.3), the isolability programme and the zonotope norm.  HiGHS is called
through its own Python binding, ``highspy``, which loads in about 0.01 s;
``scipy.optimize``, which wraps the same solver, loads all of its solvers and would
add about 0.15 s to the start-up of ``fdsim mdf``.

HiGHS's presolve is off by default.  fdsim's programmes have a few equality rows
(``n_y``, or ``n_y`` per point of a block) and thousands of bounded columns, nothing
for presolve to remove, and it took most of the time: without it, on the manipulator
(R with 3182 generators), the six MDF programmes take about a sixth of the time, the
30 isolability programmes a third and the zonotope norm a fifth, with results equal
to within HiGHS's tolerances (``python benchmarks/bench_analysis.py --lp`` prints the
times and the differences).

The statuses are those of ``scipy.optimize.linprog``: 0 optimal, 1 an iteration
or time limit, 2 infeasible, 3 unbounded, 4 anything else.  ``eq_duals`` are the
Lagrange multipliers of ``A x = b`` (the partial derivatives of the optimal value
with respect to ``b``), as ``linprog``'s ``eqlin.marginals``.
"""
from __future__ import annotations

from dataclasses import dataclass

import highspy
import numpy as np

from fdsim.errors import FdsimError

__all__ = ["LPResult", "solve"]

_S = highspy.HighsModelStatus
_STATUS = {
    _S.kOptimal: 0,
    _S.kTimeLimit: 1,
    _S.kIterationLimit: 1,
    _S.kInfeasible: 2,
    _S.kModelError: 2,
    _S.kUnbounded: 3,
}


@dataclass(frozen=True, eq=False)
class LPResult:
    """The outcome of :func:`solve`.

    Attributes
    ----------
    status : int
        0 optimal, 1 a limit reached, 2 infeasible, 3 unbounded, 4 otherwise.
    x : ndarray or None
        The primal solution (``None`` unless ``status == 0``).
    eq_duals : ndarray or None
        The multipliers of ``A x = b`` (``None`` unless ``status == 0``).
    message : str
        HiGHS's name of its model status.
    """

    status: int
    x: np.ndarray | None
    eq_duals: np.ndarray | None
    message: str


def _columns(A) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``A`` (dense, or any scipy sparse matrix) in compressed-column form:
    ``start, index, value``, without explicit zeros."""
    if hasattr(A, "tocsc"):
        A = A.tocsc()
        A.eliminate_zeros()
        A.sort_indices()
        return (A.indptr.astype(np.int32), A.indices.astype(np.int32),
                np.asarray(A.data, dtype=float))
    A = np.asarray(A, dtype=float)
    cols, rows = np.nonzero(A.T)
    start = np.zeros(A.shape[1] + 1, dtype=np.int32)
    np.cumsum(np.bincount(cols, minlength=A.shape[1]), out=start[1:])
    return start, rows.astype(np.int32), A.T[cols, rows]


def solve(c, A, b, lower, upper, *, feasibility_tol: float | None = None, presolve: bool = False) -> LPResult:
    """``min c^T x`` over ``A x = b``, ``lower <= x <= upper`` (``+-inf``: no bound).

    Parameters
    ----------
    c : array_like, shape (n,)
    A : array_like or scipy sparse matrix, shape (m, n)
    b : array_like, shape (m,)
    lower, upper : array_like, shape (n,)
    feasibility_tol : float, optional
        HiGHS's primal and dual feasibility tolerances (its default, 1e-7, when
        omitted).
    presolve : bool
        Run HiGHS's presolve (off by default: the module docstring).

    Returns
    -------
    LPResult

    Raises
    ------
    FdsimError
        If HiGHS refuses an option (a tolerance out of its range).
    """
    c = np.asarray(c, dtype=float)
    b = np.asarray(b, dtype=float)
    n, m = c.size, b.size
    start, index, value = _columns(A)
    model = highspy.HighsLp()
    model.num_col_, model.num_row_ = n, m
    model.col_cost_ = c
    model.col_lower_ = np.broadcast_to(np.asarray(lower, dtype=float), (n,)).copy()
    model.col_upper_ = np.broadcast_to(np.asarray(upper, dtype=float), (n,)).copy()
    model.row_lower_ = b
    model.row_upper_ = b
    model.a_matrix_.format_ = highspy.MatrixFormat.kColwise
    model.a_matrix_.num_col_, model.a_matrix_.num_row_ = n, m
    model.a_matrix_.start_ = start
    model.a_matrix_.index_ = index
    model.a_matrix_.value_ = value
    h = highspy.Highs()
    options = {"output_flag": False, "presolve": "on" if presolve else "off"}
    if feasibility_tol is not None:
        options["primal_feasibility_tolerance"] = options["dual_feasibility_tolerance"] = float(feasibility_tol)
    for key, val in options.items():
        if h.setOptionValue(key, val) != highspy.HighsStatus.kOk:
            raise FdsimError(f"HiGHS option {key}: expected a value it accepts, found {val!r}")
    h.passModel(model)
    h.run()
    model_status = h.getModelStatus()
    status = _STATUS.get(model_status, 4)
    message = h.modelStatusToString(model_status)
    if status != 0:
        return LPResult(status, None, None, message)
    solution = h.getSolution()
    return LPResult(0, np.array(solution.col_value, dtype=float), np.array(solution.row_dual, dtype=float),
                    message)
