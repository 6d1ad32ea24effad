"""Vectorised Monte Carlo simulation of the residual generator (1)-(5).

A batch of runs advances together, one time step at a time; runs sit along the
last axis of every array, so that one small matrix product per step propagates
all of them.  Runs are grouped in blocks of :data:`BLOCK_RUNS`; block ``b`` draws
from an SFC64 generator seeded by the ``b``-th :class:`numpy.random.SeedSequence`
child of the seed, so that
the numbers, and every count, are the same whatever the number of workers or the
order in which blocks complete.

Time convention (Figs. 3-7): steps ``k = 1..K``; the fault is active for
``k > onset`` (``onset = 10``): an actuator fault ``f_k = f`` enters ``x_{k+1}``
from ``k = onset + 1``, a sensor fault ``s_k = s`` enters ``y_k`` from
``k = onset + 1``.

Bounded disturbance models (``xi`` are the generator coefficients of ``W_z`` and
``V_z``):

``uniform``
    ``xi ~ U[-1, 1]`` independently.
``vertex``
    ``xi`` independent random signs.
``worst``
    An adversary that drives the bounded residual ``r_z`` to a vertex of ``R_z``
    at the evaluation step ``K``: for a direction ``d`` the inputs at step ``k``
    are ``sign(d^T C A_cl^{K-1-k} [E_z H_w, -L F_z H_v])`` and the initial bounded
    error is the support point of ``E_z`` in direction ``(C A_cl^{K-1})^T d``.
    Healthy runs cycle systematically through the vertices of ``R_z`` (in the
    plane; otherwise seeded random directions, the first replaced by the vertex
    of smallest coverage found by :func:`fdsim.simulation.adversary.healthy_target`).
    Faulty runs aim at the reachable point that maximises the miss probability
    ``P(x + lambda f + r_g in R)``, found by Frank-Wolfe
    (:func:`fdsim.simulation.adversary.faulty_target`; on the exact coverage in
    the plane, on an importance-sampled one for n_y >= 3, started from the
    support point in ``-n``, ``n`` the normal of the facet of ``R ⊕ -R`` hit by
    ``lambda f*``) and driven by a convex combination of sign tables.  The
    coverage ``x -> P(x + r_g in R)`` is log-concave, so its minimum over
    ``R_z`` is at a vertex.
"""
from __future__ import annotations

import itertools
import weakref
import zlib
from collections.abc import Sequence
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from dataclasses import dataclass
from math import comb

import numpy as np
from threadpoolctl import threadpool_limits

from fdsim import _jit
from fdsim import tolerances as tol
from fdsim.analysis.transient import bounded_residual_sets
from fdsim.choices import DISTURBANCES, INITS, MODES  # noqa: F401  (re-exported)
from fdsim.errors import SimulationError
from fdsim.model.persistence import Persistence
from fdsim.simulation.adversary import faulty_target, healthy_target
from fdsim.simulation.budget import check_run_memory, run_memory
from fdsim.tolerances import BURN_IN_RTOL

#: Runs per block: the unit of randomness.  Changing it changes the numbers.
BLOCK_RUNS = 16384


@dataclass(frozen=True)
class FaultInjection:
    """A step fault of ``magnitude`` (absolute units) from ``k = onset + 1``."""

    kind: str
    index: int
    magnitude: float

    @property
    def label(self) -> str:
        """Short label: ``f<index>`` for an actuator fault, ``s<index>`` for a sensor fault."""
        return f"{'f' if self.kind == 'actuator' else 's'}{self.index}"


def _sqrt_factor(Q: np.ndarray) -> np.ndarray:
    """``S`` with ``S S^T = Q`` for a positive semidefinite ``Q``; zero-variance
    directions are dropped (so semidefinite covariances draw fewer numbers).  The
    rule is the one of :func:`fdsim.analysis.gaussian.confidence_zonotope`."""
    lam, V = np.linalg.eigh(Q)
    keep = lam > 0.0
    return V[:, keep] * np.sqrt(lam[keep])


_BURN_IN: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def burn_in_steps(model, rtol: float = BURN_IN_RTOL, cap: int = 5000) -> int:
    """Smallest ``B`` with ``||C A_cl^B||_2 <= rtol ||C||_2`` (bounded burn-in length).

    Kept per model (immutable): every plan of a study asks for it, and a slowly
    decaying observer takes hundreds of 2-norms."""
    per = _BURN_IN.setdefault(model, {})
    if (rtol, cap) not in per:
        per[(rtol, cap)] = _burn_in_steps(model.C, model.A_cl, rtol, cap)
    return per[(rtol, cap)]


def _burn_in_steps(C: np.ndarray, A_cl: np.ndarray, rtol: float, cap: int) -> int:
    M = C.copy()
    ref = np.linalg.norm(C, 2)
    for b in range(cap):
        if np.linalg.norm(M, 2) <= rtol * ref:
            return b
        M = M @ A_cl
    return cap


@dataclass(eq=False)
class Counts:
    """Integer tallies of one configuration; adding blocks is exact and order-free.

    ``alarms[k-1]``: runs with ``r_k`` not in ``R``.  ``first_alarm[j]``: runs whose
    first alarm is at step ``j + 1`` (index ``K``: never).  ``first_detection``:
    the same for alarms after the onset, indexed by delay ``k - onset - 1``
    (last index: never).  ``first_isolation``: first step after onset at which the
    decision equals the injected fault.  ``final_decision[label]``: decisions at
    step ``K``.  ``vertex_alarms``/``vertex_runs``: per worst-case target vertex.
    """

    runs: int
    alarms: np.ndarray
    first_alarm: np.ndarray
    first_detection: np.ndarray
    first_isolation: np.ndarray
    final_decision: np.ndarray
    vertex_alarms: np.ndarray
    vertex_runs: np.ndarray
    pre_onset_alarm_runs: int = 0

    @classmethod
    def zeros(cls, steps: int, onset: int, n_labels: int, n_vertices: int) -> "Counts":
        """Zero counts sized for ``steps`` steps, fault ``onset``, ``n_labels`` labels and
        ``n_vertices`` vertices."""
        z = lambda n: np.zeros(n, dtype=np.int64)  # noqa: E731
        return cls(0, z(steps), z(steps + 1), z(steps - onset + 1), z(steps - onset + 1), z(n_labels),
                   z(n_vertices), z(n_vertices))

    def add(self, other: "Counts") -> None:
        """Add the counts of ``other`` in place."""
        self.runs += other.runs
        self.pre_onset_alarm_runs += other.pre_onset_alarm_runs
        for name in ("alarms", "first_alarm", "first_detection", "first_isolation", "final_decision",
                     "vertex_alarms", "vertex_runs"):
            getattr(self, name).__iadd__(getattr(other, name))


@dataclass(frozen=True, eq=False)
class SimulationPlan:
    """Everything one configuration needs, precomputed once (immutable).

    Built by :func:`make_plan`; consumed by :func:`simulate_block`.
    """

    steps: int
    onset: int
    disturbance: str
    init: str
    mode: str
    fault: FaultInjection | None
    n_x: int
    n_y: int
    T_healthy: np.ndarray          # rows [e_next; r], columns [e; 1; xi; z]
    T_faulty: np.ndarray
    p_b: int                       # bounded coefficients per step
    p_g: int                       # standard normals per step
    e_g_mean: np.ndarray
    e_g_factor: np.ndarray         # stationary e_g = mean + factor @ z
    H_W: np.ndarray                # bounded input generators in the error equation
    c_W: np.ndarray
    burn_in: int
    worst_signs: np.ndarray | None  # (K, p_b, n_vertices): signs (int8), or float coefficients in [-1, 1]
    worst_init: np.ndarray | None   # (n_x, n_vertices)
    worst_directions: np.ndarray | None
    model: object = None
    plant: dict | None = None
    initial: object = None          # init = "given": the InitialLaw (E0, mean, cov)

    @property
    def n_vertices(self) -> int:
        """Number of worst-case vertex directions (0 without worst-case signs)."""
        return 0 if self.worst_signs is None else self.worst_signs.shape[2]


#: Target directions per product in the initial error of :func:`_worst_case_tables`.
WORST_INIT_CHUNK = 512


def _worst_case_tables(model, analysis, steps: int, directions: np.ndarray, init_set=None):
    """Signs of the impulse response ``d^T C A_cl^j H_W`` and the initial bounded
    error that maximise ``d^T r_z,K`` for each direction ``d`` (columns).  The
    initial error is taken in ``init_set`` (default: the mRPI set of the analysis)."""
    A_cl, C = model.A_cl, model.C
    H_W = analysis.mrpi.H_W
    n_w = model.W_z.n_generators
    FzHv = model.F_z @ model.V_z.generators
    n_dir = directions.shape[1]
    p_b = H_W.shape[1]
    signs = np.empty((steps, p_b, n_dir), dtype=np.int8)
    M = C.copy()                                   # C A_cl^j, j = K-1-k
    for k in range(steps - 1, 0, -1):              # k = K-1 .. 1  (0-based step index k-1)
        g = (M @ H_W).T @ directions               # (p_b, n_dir)
        signs[k - 1] = np.where(g >= 0, 1, -1)
        M = M @ A_cl
    # Step K: the bounded measurement error enters r_K directly.
    last = np.ones((p_b, n_dir), dtype=np.int8)
    last[n_w:] = np.where((FzHv.T @ directions) >= 0, 1, -1)
    signs[steps - 1] = last
    # Initial bounded error: support point of E_z in direction (C A_cl^{K-1})^T d.
    E = analysis.mrpi.set if init_set is None else init_set
    g0 = M.T @ directions                          # M = C A_cl^{K-1}
    # A few hundred directions at a time: the sign matrix of all of them would be
    # generators x directions floats (160 MB for the manipulator's 3180 x 6360).
    init = np.empty((E.dim, n_dir))
    for a in range(0, n_dir, WORST_INIT_CHUNK):
        g = g0[:, a:a + WORST_INIT_CHUNK]
        init[:, a:a + g.shape[1]] = E.center[:, None] + E.generators @ np.where(E.generators.T @ g >= 0, 1.0, -1.0)
    return signs, init


def _coverage_affordable(R) -> bool:
    m = R.compact().n_generators
    return 2 * comb(m, R.dim - 1) <= tol.ADVERSARY_MAX_FACETS


def worst_case_directions(R_z, n_random: int = 512, seed: int = 12345, analysis=None) -> np.ndarray:
    """Target directions, one per vertex of ``R_z`` in the plane (the bisector of the
    two edge normals, inside the vertex's normal cone); otherwise seeded random
    directions (and both signs in one dimension).  For ``n_y >= 3`` with an
    ``analysis`` whose ``R`` has at most ``ADVERSARY_MAX_FACETS`` facets, the first
    random direction is replaced by the support direction of the vertex of smallest
    coverage found by :func:`fdsim.simulation.adversary.healthy_target`."""
    n = R_z.dim
    if n >= 3 and analysis is not None and _coverage_affordable(analysis.R):
        rng = np.random.default_rng(seed)
        d = rng.standard_normal((n, n_random))
        d /= np.linalg.norm(d, axis=0)
        d[:, 0] = healthy_target(analysis, n_random=n_random, seed=seed).direction
        return d
    if n == 1:
        return np.array([[1.0, -1.0]])
    if n == 2:
        V = R_z.vertices_2d() - R_z.center
        m = V.shape[0]
        if m >= 3:
            edges = np.roll(V, -1, axis=0) - V                   # CCW edges
            normals = np.stack([edges[:, 1], -edges[:, 0]], axis=1)
            normals /= np.linalg.norm(normals, axis=1, keepdims=True)
            d = normals + np.roll(normals, 1, axis=0)            # vertex i between edges i-1 and i
            return (d / np.linalg.norm(d, axis=1, keepdims=True)).T
    rng = np.random.default_rng(seed)
    d = rng.standard_normal((n, n_random))
    return d / np.linalg.norm(d, axis=0)


def make_plan(
    model,
    analysis,
    *,
    steps: int,
    onset: int = 10,
    disturbance: str = "uniform",
    init: str = "stationary",
    mode: str = "error",
    fault: FaultInjection | None = None,
    feedback: np.ndarray | None = None,
    u_ref: np.ndarray | None = None,
    initial=None,
    worst_directions: np.ndarray | None = None,
) -> SimulationPlan:
    """Precompute the dynamics, the noise model and the fault of one configuration.

    ``init = "given"`` draws the initial error from ``initial`` (a
    :class:`fdsim.analysis.transient.InitialLaw`): its bounded part in ``E0`` by the
    disturbance model (uniform or random-vertex coefficients, or the support
    point of the adversary), its Gaussian part from ``N(mean, cov)``; the
    adversary then targets the vertices of ``R_z,K`` of :mod:`fdsim.analysis.transient`.
    ``worst_directions`` (columns) overrides the adversary's target directions.
    """
    if disturbance not in DISTURBANCES:
        raise SimulationError(f"disturbance must be one of {', '.join(DISTURBANCES)}, got {disturbance!r}")
    if init not in INITS:
        raise SimulationError(f"init must be one of {', '.join(INITS)}, got {init!r}")
    if mode not in MODES:
        raise SimulationError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
    if steps <= onset:
        raise SimulationError(f"steps must be after the fault onset ({onset}), got {steps}")
    if init == "given" and initial is None:
        raise SimulationError('init = "given" needs the initial law ([initial]: E_0, mean, covariance)')
    if fault is not None and not (np.isfinite(fault.magnitude) and fault.magnitude >= 0):
        raise SimulationError(f"fault magnitude must be finite and >= 0, got {fault.magnitude}")
    n_x, n_y = model.n_x, model.n_y
    A_cl, C, L = model.A_cl, model.C, model.L
    Hw, Hv = model.W_z.generators, model.V_z.generators
    cw, cv = model.W_z.center, model.V_z.center
    Sw, Sv = _sqrt_factor(model.Q_w), _sqrt_factor(model.Q_v)
    n_w, n_v = Hw.shape[1], Hv.shape[1]
    p_b = n_w + n_v
    p_g = Sw.shape[1] + Sv.shape[1]
    # Error-equation (4) and residual (5) coefficients of [xi_w, xi_v] and [z_w, z_v].
    Me_b = np.hstack([model.E_z @ Hw, -L @ model.F_z @ Hv])
    Mr_b = np.hstack([np.zeros((n_y, n_w)), model.F_z @ Hv])
    Me_g = np.hstack([model.E_g @ Sw, -L @ model.F_g @ Sv])
    Mr_g = np.hstack([np.zeros((n_y, Sw.shape[1])), model.F_g @ Sv])
    ce = model.E_z @ cw - L @ model.F_z @ cv + model.E_g @ model.w_mean - L @ model.F_g @ model.v_mean
    cr = model.F_z @ cv + model.F_g @ model.v_mean
    if disturbance in ("uniform", "vertex"):
        # The engine draws u ~ U[0, 1) (uniform) or a random bit (vertex); xi = 2 u - 1.
        ce = ce - Me_b.sum(axis=1)
        cr = cr - Mr_b.sum(axis=1)
        Me_b, Mr_b = 2 * Me_b, 2 * Mr_b
    fe = np.zeros(n_x)
    fr = np.zeros(n_y)
    if fault is not None:
        col = model.fault_column(fault.kind, fault.index) * fault.magnitude
        if fault.kind == "actuator":
            fe = col                                   # (13)
        else:
            fe, fr = -L @ col, col                     # e+ = A_cl e - L P_i s,  r = C e + P_i s
    T_h = np.block([[A_cl, ce[:, None], Me_b, Me_g], [C, cr[:, None], Mr_b, Mr_g]])
    T_f = T_h.copy()
    T_f[:n_x, n_x] += fe
    T_f[n_x:, n_x] += fr
    signs = w_init = dirs = None
    if disturbance == "worst":
        init_set = initial.E0 if init == "given" else None
        if worst_directions is not None:
            dirs = np.asarray(worst_directions, dtype=float).reshape(n_y, -1)
            signs, w_init = _worst_case_tables(model, analysis, steps, dirs, init_set)
        elif fault is None:
            if init == "given":

                dirs = worst_case_directions(bounded_residual_sets(model, initial.E0, steps)[-1])
            else:
                dirs = worst_case_directions(analysis.R_z, analysis=analysis)
            signs, w_init = _worst_case_tables(model, analysis, steps, dirs, init_set)
        else:
            fm = analysis.fault(fault.kind, fault.index)
            d = fm.facet_normal if fm.facet_normal is not None else fm.direction
            nrm = np.linalg.norm(d)
            if nrm > 0 and fm.simulable and init != "given":
                # The hardest reachable r_z,K: Frank-Wolfe on log P(x + lambda f + r_g in R) (exact in
                # the plane, sampled for n_y >= 3), realised by the same convex combination of sign
                # tables (fdsim.simulation.adversary).
                tgt = faulty_target(model, analysis, fm, fault.magnitude, steps)
                S, e1 = _worst_case_tables(model, analysis, steps, tgt.directions)
                signs = (S.astype(float) @ tgt.weights)[:, :, None]
                w_init = (e1 @ tgt.weights)[:, None]
                dirs = tgt.directions[:, :1]
            else:
                # Push r_z back across the facet of R ⊕ -R that lambda f* hits (the faulty set
                # touches R there), or against lambda when no facet is known.
                dirs = (-d / nrm)[:, None] if nrm > 0 else worst_case_directions(analysis.R_z)[:, :1]
                signs, w_init = _worst_case_tables(model, analysis, steps, dirs, init_set)
    plant = None
    if mode == "plant":
        K = model.K if feedback is None else feedback
        rho_open = float(np.max(np.abs(np.linalg.eigvals(model.A))))
        if K is None and rho_open >= 1.0:
            raise SimulationError(
                f"plant mode: the plant is open-loop unstable (spectral radius of A {rho_open:.3f}) and plant.K is "
                f"not set; x and x_hat would grow without bound and their difference lose all precision. "
                f"Set plant.K (or plant.K = \"lqr\") or use mode = \"error\""
            )
        K = np.zeros((model.B.shape[1], n_x)) if K is None else K
        u0 = np.zeros(model.B.shape[1]) if u_ref is None else np.asarray(u_ref, float)
        plant = {"K": K, "u_ref": u0}
    gss = analysis.gaussian
    g_mean, g_cov = (gss.beta, gss.Phi) if init != "given" else (initial.mean, initial.cov)
    return SimulationPlan(
        steps=steps, onset=onset, disturbance=disturbance, init=init, mode=mode, fault=fault,
        n_x=n_x, n_y=n_y, T_healthy=T_h, T_faulty=T_f, p_b=p_b, p_g=p_g,
        e_g_mean=g_mean, e_g_factor=_sqrt_factor(g_cov),
        H_W=np.hstack([model.E_z @ Hw, -L @ model.F_z @ Hv]),
        c_W=model.E_z @ cw - L @ model.F_z @ cv,
        burn_in=burn_in_steps(model) if init == "stationary" else 0,
        worst_signs=signs, worst_init=w_init, worst_directions=dirs,
        model=model, plant=plant, initial=initial if init == "given" else None,
    )


def _draw_bounded(plan: SimulationPlan, rng, out: np.ndarray, k: int, vert: np.ndarray | None) -> None:
    """Fill ``out`` (p_b, n) with the bounded coefficients of step ``k`` (0-based)."""
    if plan.disturbance == "uniform":
        rng.random(out=out)
    elif plan.disturbance == "vertex":
        nbytes = (out.size + 7) // 8
        bits = np.unpackbits(np.frombuffer(rng.bytes(nbytes), dtype=np.uint8), count=out.size)
        out[...] = bits.reshape(out.shape)
    else:
        out[...] = plan.worst_signs[k][:, vert]


def _burn_in_map(plan: SimulationPlan) -> np.ndarray:
    """``[A_cl | c_W - H_W 1 | 2 H_W]``: one burn-in step (4), ``e <- A_cl e + H_W (2 u - 1)
    + c_W``, as a product with the stacked ``[e; 1; u]``."""
    return np.hstack([plan.model.A_cl, (plan.c_W - plan.H_W.sum(axis=1))[:, None], 2.0 * plan.H_W])


def _step_map(T: np.ndarray, n_x: int) -> np.ndarray:
    """``T`` (rows ``[e_next; r]``) with its rows as ``[r; e_next]``: one product with the
    state rows ``[e; 1; xi; z]`` gives ``[r_k; e_{k+1}]``, (5) and (4)."""
    return np.ascontiguousarray(np.vstack([T[n_x:], T[:n_x]]))


def _initial_error(plan: SimulationPlan, rng, n: int, vert) -> np.ndarray:
    """Initial estimation error (n_x, n): zero, or stationary (e_z inside E_z by a
    bounded burn-in, e_g ~ N(beta_inf, Phi_inf) exactly).

    The burn-in step ``e <- A_cl e + H_W (2 u - 1) + c_W`` (4) is one product of
    ``[A_cl | c_W - H_W 1 | 2 H_W]`` with the stacked ``[e; 1; u]``, on two
    preallocated buffers; ``u`` is drawn straight into its rows."""
    e = np.zeros((plan.n_x, n))
    if plan.init == "zero":
        return e
    if plan.init == "given":
        return _given_initial_error(plan, rng, n, vert)
    if plan.disturbance == "worst":
        e += plan.worst_init[:, vert]
    elif plan.burn_in:
        n_x = plan.n_x
        T = _burn_in_map(plan)
        X = np.empty((n_x + 1 + plan.p_b, n))
        Xn = np.empty_like(X)
        X[:n_x] = 0.0
        X[n_x] = Xn[n_x] = 1.0
        for _ in range(plan.burn_in):
            _draw_bounded(plan, rng, X[n_x + 1:], 0, None)
            np.matmul(T, X, out=Xn[:n_x])
            X, Xn = Xn, X
        e[...] = X[:n_x]
    z = rng.standard_normal((plan.e_g_factor.shape[1], n))
    e += plan.e_g_mean[:, None] + plan.e_g_factor @ z
    return e


def _given_initial_error(plan: SimulationPlan, rng, n: int, vert) -> np.ndarray:
    """``init = "given"``: ``e_1 = e_z + e_g``, ``e_z`` in ``E0`` (coefficients
    U[-1, 1], random signs, or the adversary's support point), ``e_g ~ N(mean, cov)``."""
    E0 = plan.initial.E0
    if plan.disturbance == "worst":
        e = plan.worst_init[:, vert].copy()
    else:
        xi = np.empty((E0.n_generators, n))
        _draw_bounded(plan, rng, xi, 0, None)
        e = E0.center[:, None] + E0.generators @ (2.0 * xi - 1.0)
    z = rng.standard_normal((plan.e_g_factor.shape[1], n))
    return e + plan.e_g_mean[:, None] + plan.e_g_factor @ z


def simulate_block(plan: SimulationPlan, detectors, seed: np.random.SeedSequence, n: int,
                   first_run: int = 0, record: bool = False, isolate: bool = True,
                   vertex_of_run: np.ndarray | None = None, final_only: bool = False,
                   shifted: Sequence[tuple[SimulationPlan, np.ndarray]] = ()):
    """Simulate ``n`` runs with their own random stream and evaluate every detector
    on the same residuals.  Returns a dict name -> :class:`Counts` (and the
    trajectories when ``record``: a dict with the residuals ``r`` (K, n_y, n), the
    per-step ``draws`` (K, p_b + p_g, n) and the initial error ``e0``).  ``isolate`` evaluates the
    isolation decision at every step after the onset (otherwise at step K only).
    ``vertex_of_run``: the worst-case target of every run (indexed by run number),
    instead of cycling through all of them.  ``final_only`` evaluates the detectors
    at step K alone (memoryless ones only): the counts of the earlier steps stay
    zero, and the alarms and decisions at K are those of a full evaluation.

    ``shifted``: ``(plan_i, offsets_i, detectors_i)`` triples (:func:`fault_offsets`); the
    detectors ``detectors_i`` are also evaluated, with the tallies of ``plan_i``, on the
    residuals plus ``offsets_i[k]`` at every step (:func:`run_group`), and ``(counts,
    [counts_i, ...])`` is returned (``detectors`` may then be empty: the residuals of
    ``plan`` itself are not tallied)."""
    if final_only:
        _check_memoryless([*detectors, *(d for _, _, dets in shifted for d in dets)])
    rng = np.random.Generator(np.random.SFC64(seed))
    K, onset, n_x, n_y = plan.steps, plan.onset, plan.n_x, plan.n_y
    vert = None
    if plan.disturbance == "worst":
        vert = ((first_run + np.arange(n)) % plan.n_vertices if vertex_of_run is None
                else np.asarray(vertex_of_run[first_run:first_run + n], dtype=np.int64))
    trackers = [_Tracker(d, plan, n, vert) for d in detectors]
    groups = [(off, [_Tracker(d, p, n, vert) for d in dets]) for p, off, dets in shifted]
    moved = np.empty((n_y, n)) if groups else None
    # State rows [r; e; 1; xi; z]: one product of [T_r; T_e] with the rows [e; 1; xi; z]
    # gives [r_k; e_{k+1}], (5) and (4), straight into the other buffer.
    ne = n_x + n_y
    rows = ne + 1 + plan.p_b + plan.p_g
    X = np.empty((rows, n))
    Xn = np.empty((rows, n))
    X[ne] = 1.0
    Xn[ne] = 1.0
    e0 = _initial_error(plan, rng, n, vert)
    X[n_y:ne] = e0
    b0, b1 = ne + 1, ne + 1 + plan.p_b
    ps = _PlantState(plan, e0, n) if plan.mode == "plant" else None
    if ps is None:
        fused = [_step_map(T, n_x) for T in (plan.T_healthy, plan.T_faulty)]
    rec = {"r": np.empty((K, n_y, n)), "draws": np.empty((K, rows - b0, n)), "e0": e0.copy()} if record else None
    for k in range(K):                              # step k+1
        _draw_bounded(plan, rng, X[b0:b1], k, vert)
        rng.standard_normal(out=X[b1:])
        if ps is not None:
            r = ps.step(X[b0:b1], X[b1:], k >= onset)
            drawn = X
        else:
            np.matmul(fused[k >= onset], X[n_y:], out=Xn[:ne])    # [r_k; e_{k+1}]
            r = Xn[:n_y]
            drawn = X
            X, Xn = Xn, X
        if record:
            rec["r"][k] = r
            rec["draws"][k] = drawn[b0:]
        if final_only and k < K - 1:
            continue
        for t in trackers:
            t.update(k, r, isolate)
        for off, ts in groups:
            np.add(r, off[k][:, None], out=moved)
            for t in ts:
                t.update(k, moved, isolate)
    out = {d.name: t.finish() for d, t in zip(detectors, trackers)}
    if groups:
        out = (out, [{t.d.name: t.finish() for t in ts} for _, ts in groups])
    return (out, rec) if record else out


def _check_memoryless(detectors) -> None:
    """Refuse a detector whose step-K decision depends on the earlier steps (a
    persistence rule, or a per-block state such as a Kalman filter's)."""
    for d in detectors:
        if Persistence.of(getattr(d, "persistence", 1)).n > 1 or hasattr(d, "fresh"):
            raise SimulationError(f"detector {d.name} keeps a state over the steps: it needs every step, "
                                  "not final_only")


class _Tracker:
    """Per-detector tallies inside one block.  First-event histograms are built
    from per-step counts of runs that have had no event yet (boolean passes only)."""

    def __init__(self, detector, plan: SimulationPlan, n: int, vert):
        self.d, self.plan, self.vert, self.n = detector, plan, vert, n
        # A per-step detector (time-varying healthy sets R_k, fdsim.analysis.transient) needs the step.
        self.time_varying = getattr(detector, "time_varying", False)
        # Labels of a subset of the runs (SetDetector.decide_rows), if the detector has them.
        self.decide_rows = getattr(detector, "decide_rows", None)
        # Persistence: "inside" until m of the last n steps were exits (fdsim.model.persistence).
        rule = Persistence.of(getattr(detector, "persistence", 1))
        self.alarm_state = rule.start(n) if rule.n > 1 else None
        K, onset = plan.steps, plan.onset
        labels = detector.labels
        self.c = Counts.zeros(K, onset, len(labels), plan.n_vertices)
        self.c.runs = n
        if vert is not None:
            self.c.vertex_runs += np.bincount(vert, minlength=plan.n_vertices)
        f = plan.fault
        self.true_label = 0 if f is None else (labels.index(f.label) if f.label in labels else -1)
        # Runs still waiting for their first alarm / detection / isolation, and how many.
        self.pending = {key: [np.ones(n, dtype=bool), np.empty(n, dtype=bool), n]
                        for key in ("alarm", "detection", "isolation")}

    def _first(self, key: str, hist: np.ndarray, j: int, stay: np.ndarray) -> int:
        """Runs still pending that do not ``stay`` have their first event at index ``j``.
        Returns the number of runs that ``stay``."""
        p = self.pending[key]
        if _jit.ENABLED:                          # one call without the interpreter lock (fdsim._jit)
            n_stay, left = _jit.advance_pending(stay, p[0])
        else:
            np.logical_and(p[0], stay, out=p[1])
            n_stay, left = int(np.count_nonzero(stay)), int(np.count_nonzero(p[1]))
            p[0], p[1] = p[1], p[0]
        hist[j] += p[2] - left
        p[2] = left
        return n_stay

    def update(self, k: int, r: np.ndarray, isolate: bool) -> None:
        """Tally step ``k`` (0-based) for the residuals ``r`` (n_y, n): alarms, first
        alarm/detection/isolation and, at the last step, the final decision."""
        plan, c = self.plan, self.c
        inside = self.d.inside_at(k, r) if self.time_varying else self.d.inside(r)
        if self.alarm_state is not None:
            inside = ~self.alarm_state.update(~inside)
        c.alarms[k] += self.n - self._first("alarm", c.first_alarm, k, inside)
        faulty = plan.fault is not None and k >= plan.onset
        if faulty:
            self._first("detection", c.first_detection, k - plan.onset, inside)
        final = k == plan.steps - 1
        tracking = isolate and faulty and self.d.can_isolate and self.true_label > 0
        if tracking and not final and self.decide_rows is not None:
            # Only the runs still waiting for their first isolation, and outside R, can be
            # isolated now: the others keep their state whatever their label.
            stay = np.ones(self.n, dtype=bool)
            rows = np.flatnonzero(self.pending["isolation"][0] & ~inside)
            if rows.size:
                stay[rows] = self.decide_rows(r, rows) != self.true_label
            self._first("isolation", c.first_isolation, k - plan.onset, stay)
        elif tracking or final:
            label = self.d.decide(r, inside)
            if faulty and self.true_label > 0:
                self._first("isolation", c.first_isolation, k - plan.onset, label != self.true_label)
            if final:
                c.final_decision += np.bincount(label, minlength=c.final_decision.size)
                if self.vert is not None:
                    c.vertex_alarms += np.bincount(self.vert[~inside], minlength=plan.n_vertices)

    def finish(self) -> Counts:
        """Add the runs still pending to the last bins and return the counts."""
        c = self.c
        c.first_alarm[-1] += self.pending["alarm"][2]
        c.first_detection[-1] += self.pending["detection"][2]
        c.first_isolation[-1] += self.pending["isolation"][2]
        c.pre_onset_alarm_runs = int(c.first_alarm[: self.plan.onset].sum())
        return c


class _PlantState:
    """Plant (1) and observer (2) propagated separately, ``u = u_ref - K x_hat``."""

    def __init__(self, plan: SimulationPlan, e0: np.ndarray, n: int):
        m = plan.model
        self.m = m
        self.plan = plan
        self.xh = np.zeros((plan.n_x, n))
        self.x = self.xh + e0
        Hw, Hv = m.W_z.generators, m.V_z.generators
        Sw, Sv = _sqrt_factor(m.Q_w), _sqrt_factor(m.Q_v)
        self.Hw, self.Hv, self.Sw, self.Sv = Hw, Hv, Sw, Sv

    def step(self, xi: np.ndarray, z: np.ndarray, faulty: bool) -> np.ndarray:
        """One step from the drawn bounded coefficients ``xi`` (p_b, n) and standard normals ``z``."""
        p, m = self.plan, self.m
        n_x = p.n_x
        n_w = self.Hw.shape[1]
        if p.disturbance in ("uniform", "vertex"):
            xi = 2.0 * xi - 1.0
        nw_g = self.Sw.shape[1]
        w_z = m.W_z.center[:, None] + self.Hw @ xi[:n_w]
        v_z = m.V_z.center[:, None] + self.Hv @ xi[n_w:]
        w_g = m.w_mean[:, None] + self.Sw @ z[:nw_g]
        v_g = m.v_mean[:, None] + self.Sv @ z[nw_g:]
        f = np.zeros(n_x)
        s = np.zeros(p.n_y)
        if faulty and p.fault is not None:
            col = m.fault_column(p.fault.kind, p.fault.index) * p.fault.magnitude
            if p.fault.kind == "actuator":
                f = col
            else:
                s = col
        u = p.plant["u_ref"][:, None] - p.plant["K"] @ self.xh
        y = m.C @ self.x + s[:, None] + m.F_z @ v_z + m.F_g @ v_g            # (1b)
        r = y - m.C @ self.xh                                                 # (3b), (2b)
        self.x = m.A @ self.x + m.B @ u + f[:, None] + m.E_z @ w_z + m.E_g @ w_g   # (1a)
        self.xh = m.A @ self.xh + m.B @ u + m.L @ r                           # (2a)
        return r


class BlockSeeds(Sequence):
    """(seed sequence, first run, number of runs) of every block, made on demand.

    Block ``b`` gets ``SeedSequence(entropy, spawn_key=(b,))``, exactly the
    ``b``-th child that ``SeedSequence(seed).spawn(n_blocks)`` returns, so the
    numbers are those of a spawned list; but memory does not grow with the
    number of runs (no list of seed objects is built).
    """

    def __init__(self, seed, runs: int):
        self.root = np.random.SeedSequence(seed)
        self.runs = int(runs)
        self.n_blocks = -(-self.runs // BLOCK_RUNS)

    def __len__(self) -> int:
        return self.n_blocks

    def __getitem__(self, b):
        if isinstance(b, slice):
            return [self[i] for i in range(*b.indices(self.n_blocks))]
        b = int(b)
        if b < 0:
            b += self.n_blocks
        if not 0 <= b < self.n_blocks:
            raise IndexError(f"block {b} of {self.n_blocks}")
        r = self.root
        child = np.random.SeedSequence(r.entropy, spawn_key=(*r.spawn_key, b), pool_size=r.pool_size)
        return child, b * BLOCK_RUNS, min(BLOCK_RUNS, self.runs - b * BLOCK_RUNS)

    def __iter__(self):
        return (self[b] for b in range(self.n_blocks))


def block_seeds(seed, runs: int) -> BlockSeeds:
    """(seed sequence, first run, number of runs) of every block, lazily."""
    return BlockSeeds(seed, runs)


def _check_run(plan: SimulationPlan, detectors, runs: int, jobs: int, n_tallies: int) -> None:
    """Refuse a run of fewer than one run or thread, or one whose estimated memory
    (:func:`fdsim.simulation.budget.run_memory`, ``n_tallies`` sets of detector tallies)
    exceeds what the machine has."""
    if runs < 1:
        raise SimulationError(f"runs must be >= 1, got {runs}")
    if jobs < 1:
        raise SimulationError(f"jobs must be >= 1, got {jobs}")
    need = run_memory(steps=plan.steps, onset=plan.onset, n_x=plan.n_x, n_y=plan.n_y, p_draws=plan.p_b + plan.p_g,
                      n_labels=max((len(d.labels) for d in detectors), default=0), n_vertices=plan.n_vertices,
                      n_detectors=n_tallies, runs=runs, jobs=jobs, block_runs=BLOCK_RUNS)
    check_run_memory(need, steps=plan.steps, runs=runs, jobs=jobs)


def run(plan: SimulationPlan, detectors, runs: int, seed, jobs: int = 2, progress=None,
        isolate: bool = True, first_run: int = 0, client=None,
        vertex_of_run: np.ndarray | None = None, final_only: bool = False) -> dict[str, Counts]:
    """Simulate ``runs`` runs in blocks on ``jobs`` threads (or on the Dask
    ``client``) and evaluate every detector.  The result does not depend on
    ``jobs``, the cluster or the completion order.  ``progress(done_runs)`` is
    called as blocks complete.  ``first_run`` numbers the runs from there on (the
    worst-case targets cycle on from it), so that a later round of a sequential
    study continues the cycle of the earlier ones.  ``vertex_of_run`` (``runs``
    vertex indices) sets the target of every run instead (the rounds of
    :class:`fdsim.stats.Elimination`).  ``final_only``: see :func:`simulate_block`."""
    _check_run(plan, detectors, runs, jobs, len(detectors))
    totals = {d.name: Counts.zeros(plan.steps, plan.onset, len(d.labels), plan.n_vertices) for d in detectors}

    def merge(part):
        for name, cnt in part.items():
            totals[name].add(cnt)
        if progress:
            progress(next(iter(totals.values())).runs)

    if vertex_of_run is not None and len(vertex_of_run) != runs:
        raise SimulationError(f"vertex_of_run must give the target of each of the {runs} runs, "
                              f"got {len(vertex_of_run)}")

    def block(ss, first, n):
        if vertex_of_run is not None:
            return simulate_block(plan, detectors, ss, n, first, isolate=isolate, vertex_of_run=vertex_of_run,
                                  final_only=final_only)
        return simulate_block(plan, detectors, ss, n, first_run + first, isolate=isolate, final_only=final_only)

    map_blocks(block,
               block_seeds(seed, runs), jobs, merge, client=client)
    return totals


def shifts_apply(plan: SimulationPlan) -> bool:
    """Whether a fault changes the residuals of ``plan``'s runs only by its own noise-free
    residual (:func:`fault_offsets`): the error equation (4)-(5) is propagated (error
    mode: the fault sits in the constant column of the step matrix, so the residual is
    affine in it) and the draws do not depend on the fault (a uniform or vertex
    disturbance; the adversary aims at each fault)."""
    return grouped_faults(plan.mode, plan.disturbance)


def grouped_faults(mode: str, disturbance: str) -> bool:
    """Whether a study simulates its faulty configurations under ``disturbance`` as shifts
    of the healthy runs (:func:`run_group`): where :func:`shifts_apply` holds, that is in
    error mode under a uniform or a vertex disturbance."""
    return mode == "error" and disturbance in ("uniform", "vertex")


def fault_offsets(plan: SimulationPlan) -> np.ndarray:
    """``(K, n_y)``: the fault's own residual at every step, by (4)-(5) from a zero error:
    ``d_{k+1} = A_cl d_k + f_e``, ``r_k = C d_k + f_r`` for ``k > onset`` (``f_e``, ``f_r``
    the fault's columns of :attr:`SimulationPlan.T_faulty`).  The residuals of ``plan`` are
    those of its healthy plan plus these, on the same draws (:func:`shifts_apply`)."""
    n_x, K = plan.n_x, plan.steps
    A_cl, C = plan.T_healthy[:n_x, :n_x], plan.T_healthy[n_x:, :n_x]
    fe = plan.T_faulty[:n_x, n_x] - plan.T_healthy[:n_x, n_x]
    fr = plan.T_faulty[n_x:, n_x] - plan.T_healthy[n_x:, n_x]
    out = np.zeros((K, plan.n_y))
    d = np.zeros(n_x)
    for k in range(plan.onset, K):          # step k+1, faulty from the onset on
        out[k] = C @ d + fr
        d = A_cl @ d + fe
    return out


def check_shifted(base: SimulationPlan, plans: Sequence[SimulationPlan]) -> None:
    """Refuse ``plans`` that are not faults of ``base``'s healthy plan under :func:`shifts_apply`."""
    if base.fault is not None or not shifts_apply(base):
        raise SimulationError("faults are shifts of the healthy runs only for the healthy plan of an error-mode "
                              f"study under a uniform or vertex disturbance, got mode {base.mode}, disturbance "
                              f"{base.disturbance}")
    for p in plans:
        same = (p.steps, p.onset, p.disturbance, p.init, p.mode) == (base.steps, base.onset, base.disturbance,
                                                                      base.init, base.mode)
        if not same or not np.array_equal(p.T_healthy, base.T_healthy):
            raise SimulationError("every shifted plan must be a fault of the base plan's healthy model")


def run_group(base: SimulationPlan, plans: Sequence[SimulationPlan], detectors, runs: int, seed,
              jobs: int = 2, progress=None, isolate: bool = True, client=None,
              with_base: bool = True, final_only: bool = False) -> tuple[dict[str, Counts] | None,
                                                                           list[dict[str, Counts]]]:
    """The counts of the healthy plan ``base`` (``None`` unless ``with_base``) and of every
    plan in ``plans`` (its faults) from one set of ``runs`` runs of ``base`` on ``seed``:
    common random numbers, each plan's residuals those of ``base`` plus its
    :func:`fault_offsets` (the residuals of simulating the plan itself on the same seed,
    up to the rounding of the sum, where :func:`shifts_apply` holds; refused otherwise).
    ``base``'s counts are those of :func:`run` on the same seed, count for count.  A study's
    faults so cost one simulation and a detector evaluation each, and share their runs
    with the healthy configuration.  ``progress(done_runs)``; other arguments as
    :func:`run` (``final_only``: see :func:`simulate_block`); the result does not depend
    on ``jobs`` or the cluster."""
    check_shifted(base, plans)
    if not (with_base or plans):
        raise SimulationError("nothing to tally: neither the healthy plan's counts nor a fault plan")
    _check_run(base, detectors, runs, jobs, len(detectors) * (int(with_base) + len(plans)))
    shifted = [(p, fault_offsets(p), detectors) for p in plans]
    tallied = [base] * with_base + list(plans)
    totals = [{d.name: Counts.zeros(base.steps, base.onset, len(d.labels), 0) for d in detectors} for _ in tallied]

    def merge(part):
        own, cnts = part if shifted else (part, [])
        for tot, cnt in zip(totals, [own] * with_base + cnts):
            for name, c in cnt.items():
                tot[name].add(c)
        if progress:
            progress(next(iter(totals[0].values())).runs)

    def block(ss, first, n):
        return simulate_block(base, detectors if with_base else [], ss, n, first, isolate=isolate, shifted=shifted,
                              final_only=final_only)

    map_blocks(block, block_seeds(seed, runs), jobs, merge, client=client)
    return (totals[0], totals[1:]) if with_base else (None, totals)


def run_shifted(base: SimulationPlan, plans: Sequence[SimulationPlan], detectors, runs: int, seed,
                jobs: int = 2, progress=None, isolate: bool = True, client=None) -> list[dict[str, Counts]]:
    """The counts of every plan in ``plans`` by :func:`run_group`, without those of ``base``
    (whose residuals are then not tallied).  A power curve so costs one simulation and a
    detector evaluation per point, and its points share their runs."""
    return run_group(base, plans, detectors, runs, seed, jobs, progress, isolate, client, with_base=False)[1]


def run_power_curve(base, plans: Sequence[SimulationPlan], detectors, runs: int, seed,
                    point_seeds: Sequence, jobs: int = 2, progress=None, client=None,
                    label: str = "power") -> list[dict[str, Counts]]:
    """The counts of every point of a power curve (``plans``: one fault at each magnitude),
    isolation not evaluated.  Where :func:`shifts_apply` holds, from one simulation of the
    healthy plan ``base()`` (a callable: the plan is built only then) with ``seed``
    (:func:`run_shifted`); otherwise one simulation per point, point ``i`` with
    ``point_seeds[i]``.  ``progress(label, done, total)`` counts runs times points in
    either case."""
    n_pts = len(plans)
    if shifts_apply(plans[0]):
        cb = (lambda n: progress(label, n * n_pts, runs * n_pts)) if progress else None
        return run_shifted(base(), plans, detectors, runs, seed, jobs, cb, isolate=False, client=client)
    out = []
    for i, (plan, s) in enumerate(zip(plans, point_seeds)):
        cb = (lambda n, d0=i * runs: progress(label, d0 + n, runs * n_pts)) if progress else None
        out.append(run(plan, detectors, runs, s, jobs, cb, False, client=client))
    return out


def map_blocks(fn, blocks, jobs: int, on_result, client=None) -> None:
    """Apply ``fn(seed, first_run, n)`` to every block on ``jobs`` threads (BLAS
    limited to one thread each), or on the workers of a Dask ``client``
    (:func:`fdsim.simulation.cluster.map_blocks_dask`); ``on_result`` is called in the
    calling thread as blocks complete, so it needs no lock.  Ctrl-C cancels the
    blocks not started."""
    if client is not None:
        from fdsim.simulation.cluster import map_blocks_dask  # deferred: dask, the optional extra fdsim[dask]

        return map_blocks_dask(fn, blocks, client, on_result)

    with threadpool_limits(limits=1, user_api="blas"):
        if jobs == 1 or len(blocks) == 1:
            for b in blocks:
                on_result(fn(*b))
            return
        with ThreadPoolExecutor(max_workers=jobs) as ex:
            # A bounded window of blocks in flight: memory does not grow with the
            # number of blocks (the merge is exact and order-free).
            todo = iter(blocks)
            futs = {ex.submit(fn, *b) for b in itertools.islice(todo, 2 * jobs)}
            try:
                while futs:
                    done, futs = wait(futs, return_when=FIRST_COMPLETED)
                    for fut in done:
                        on_result(fut.result())
                        nxt = next(todo, None)
                        if nxt is not None:
                            futs.add(ex.submit(fn, *nxt))
            except BaseException:
                for f in futs:
                    f.cancel()
                raise


def config_seed(seed: int, *key) -> list[int]:
    """Entropy for one configuration: the scenario seed and a stable key hash."""
    return [int(seed), zlib.crc32("|".join(map(str, key)).encode())]


def fault_residual_at(model, fault: FaultInjection, steps: int, onset: int) -> np.ndarray:
    """The noise-free residual of ``fault`` (its magnitude included) at the evaluation step K,
    the last of ``steps``: the fault's own part of ``r_K``, by the error equation (6b) from a
    zero error (the engine's faulty runs less its healthy ones on the same noise)."""
    col = model.fault_column(fault.kind, fault.index) * fault.magnitude
    fe, fr = (col, np.zeros(model.n_y)) if fault.kind == "actuator" else (-model.L @ col, col)
    e = np.zeros(model.n_x)
    r = np.zeros(model.n_y)
    for k in range(steps):
        on = k >= onset
        r = model.C @ e + (fr if on else 0)
        e = model.A_cl @ e + (fe if on else 0)
    return r


def fault_transient(model, fault: FaultInjection, steps: int, onset: int, direction: np.ndarray) -> float:
    """Relative distance of the noise-free faulty residual at step K from its steady
    value ``lambda f``: how far from steady state the evaluation step is."""
    r = fault_residual_at(model, FaultInjection(fault.kind, fault.index, 1.0), steps, onset)
    nrm = np.linalg.norm(direction)
    return float(np.linalg.norm(r - direction) / nrm) if nrm > 0 else 0.0
