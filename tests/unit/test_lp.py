"""fdsim.sets.lp: HiGHS through its own binding gives what scipy.optimize.linprog
(the same solver through scipy) gives: the optimum, the statuses, and the
equality multipliers with linprog's sign convention."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import sparse
from scipy.optimize import linprog

from fdsim.errors import FdsimError
from fdsim.sets import lp


def _reference(c, A, b, lower, upper):
    return linprog(c, A_eq=A, b_eq=b, bounds=np.column_stack([lower, upper]), method="highs")


def _random_lp(rng, m, n):
    """A feasible, bounded LP: ``A x0 = b`` for an ``x0`` inside box bounds."""
    A = rng.standard_normal((m, n))
    A[rng.random((m, n)) < 0.3] = 0.0
    x0 = rng.uniform(-0.5, 0.5, n)
    return rng.standard_normal(n), A, A @ x0, -np.ones(n), np.ones(n)


@pytest.mark.parametrize("seed", range(12))
def test_optimum_and_multipliers_match_linprog(seed):
    rng = np.random.default_rng(seed)
    m, n = int(rng.integers(1, 5)), int(rng.integers(5, 40))
    c, A, b, lower, upper = _random_lp(rng, m, n)
    got, ref = lp.solve(c, A, b, lower, upper), _reference(c, A, b, lower, upper)
    assert got.status == ref.status == 0
    assert c @ got.x == pytest.approx(ref.fun, rel=1e-9, abs=1e-9)
    assert np.abs(A @ got.x - b).max() < 1e-8
    assert np.all(got.x >= lower - 1e-9) and np.all(got.x <= upper + 1e-9)
    # The multipliers: the optimal value's derivative with respect to b.  It is
    # checked by a finite difference, which does not depend on the solver's vertex.
    step = 1e-6
    for i in range(m):
        db = np.zeros(m)
        db[i] = step
        moved = lp.solve(c, A, b + db, lower, upper)
        assert (c @ moved.x - c @ got.x) / step == pytest.approx(got.eq_duals[i], rel=1e-4, abs=1e-6)
    np.testing.assert_allclose(got.eq_duals, ref.eqlin.marginals, rtol=1e-7, atol=1e-9)


def test_sparse_and_dense_matrices_give_the_same_solution():
    rng = np.random.default_rng(5)
    c, A, b, lower, upper = _random_lp(rng, 3, 30)
    dense = lp.solve(c, A, b, lower, upper)
    sp = lp.solve(c, sparse.csr_array(A), b, lower, upper)
    np.testing.assert_array_equal(dense.x, sp.x)
    np.testing.assert_array_equal(dense.eq_duals, sp.eq_duals)


def test_statuses_are_linprogs():
    # x1 + x2 = 3 with both in [0, 1]: infeasible (2).
    inf = lp.solve([1.0, 1.0], [[1.0, 1.0]], [3.0], [0.0, 0.0], [1.0, 1.0])
    assert inf.status == _reference(np.ones(2), [[1.0, 1.0]], [3.0], [0.0, 0.0], [1.0, 1.0]).status == 2
    assert inf.x is None and inf.eq_duals is None and inf.message
    # min -x1 with x1 - x2 = 0, both unbounded above: unbounded (3).
    unb = lp.solve([-1.0, 0.0], [[1.0, -1.0]], [0.0], [0.0, 0.0], [np.inf, np.inf])
    ref = _reference(np.array([-1.0, 0.0]), [[1.0, -1.0]], [0.0], [0.0, 0.0], [np.inf, np.inf])
    assert unb.status == ref.status == 3


def test_a_fixed_variable_and_free_bounds():
    # max x0 (min -x0) over x0 - 2 x1 = b, x1 in [-1, 1], x0 free: x0 = b + 2, so the
    # optimal value -(b + 2) has derivative -1 in b.
    got = lp.solve([-1.0, 0.0], [[1.0, -2.0]], [0.0], [-np.inf, -1.0], [np.inf, 1.0])
    assert got.status == 0 and got.x[0] == pytest.approx(2.0)
    assert got.eq_duals[0] == pytest.approx(-1.0)
    # With x0 fixed at 1 the problem is a feasibility problem.
    fixed = lp.solve([0.0, 0.0], [[1.0, -2.0]], [0.0], [1.0, -1.0], [1.0, 1.0])
    assert fixed.status == 0 and fixed.x[1] == pytest.approx(0.5)


def test_the_feasibility_tolerance_reaches_the_solver():
    # A tolerance outside HiGHS's range is refused by HiGHS itself, with a one-line
    # error naming the option: the tolerance is handed over, not dropped.
    c, A, b, lower, upper = _random_lp(np.random.default_rng(2), 2, 10)
    assert lp.solve(c, A, b, lower, upper, feasibility_tol=1e-9).status == 0
    with pytest.raises(FdsimError, match=r"primal_feasibility_tolerance: expected .* found -1\.0"):
        lp.solve(c, A, b, lower, upper, feasibility_tol=-1.0)


@pytest.mark.parametrize("seed", range(6))
def test_presolve_off_and_on_agree(seed):
    # fdsim solves with HiGHS's presolve off (the module docstring): the same optimum as
    # with it, on programmes of fdsim's shape (a few rows, many bounded columns).
    rng = np.random.default_rng(100 + seed)
    c, A, b, lower, upper = _random_lp(rng, int(rng.integers(2, 4)), 400)
    off, on = lp.solve(c, A, b, lower, upper), lp.solve(c, A, b, lower, upper, presolve=True)
    assert off.status == on.status == 0
    assert c @ off.x == pytest.approx(c @ on.x, rel=1e-9, abs=1e-9)
