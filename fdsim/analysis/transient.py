"""The transient stage (Remark 5.2): the MDF within ``d`` steps of the onset and
the time-varying healthy sets ``R_k`` of a run that does not start stationary.

Time convention (that of the simulation engine, Figs. 3-7): steps ``k = 1, 2, ...``;
``r_k = C e_k + F v_k (+ P_i s)`` and ``e_{k+1} = A_cl e_k + ...`` with
``A_cl = A - L C``, (4)-(5); a fault of the onset ``k0`` is active for ``k > k0``:
``f_k = f`` enters ``e_{k+1}`` from ``k = k0 + 1`` and ``s_k = s`` enters ``r_k``
from ``k = k0 + 1``.  Counting ``d = k - k0`` (the fault has been active at steps
``k0 + 1 .. k0 + d``), the fault term of the residual at step ``k0 + d`` is
``lambda_d f`` with

* actuator (13): the fault first reaches the error at step ``k0 + 2``, so
  ``lambda_d = C sum_{j=0}^{d-2} A_cl^j G_i`` (``lambda_1 = 0``);
* sensor (Remark 5.3): ``e+ = A_cl e - L P_i s`` and ``r = C e + P_i s``, so
  ``sigma_d = P_i - C sum_{j=0}^{d-2} A_cl^j L P_i`` (``sigma_1 = P_i``).

Both tend to the steady shifts of Theorem 5.3 (``lambda_i = C (I - A_cl)^{-1} G_i``,
``sigma_i = (I - C (I - A_cl)^{-1} L) P_i``) as ``d -> inf``.  The formula
``C sum_{j<d} A_cl^j G_i`` counts the steps since the fault entered the state;
here it is the shift at step ``k0 + d + 1``.

``MDF_d`` is the MDF of Theorem 5.3 for the direction ``lambda_d`` against the
healthy set of step ``k0 + d``: the steady ``R`` (18a) for a stationary start, the
time-varying ``R_k`` otherwise.

Time-varying sets.  With an initial error ``e_1 = e_z,1 + e_g,1``, ``e_z,1`` in a
zonotope ``E_0`` and ``e_g,1 ~ N(m_0, P_0)`` (:class:`InitialLaw`), (6a)-(6b) give,
exactly and for every admissible bounded sequence,

* ``e_z,k in E_k = A_cl^{k-1} E_0 ⊕ sum_{i=0}^{k-2} A_cl^i W`` with
  ``W = E_z W_z ⊕ (-L F_z) V_z`` (the partial sums of the mRPI series (7));
* ``e_g,k ~ N(m_k, P_k)``, ``m_{k+1} = A_cl m_k + gamma``, ``P_{k+1} = A_cl P_k A_cl^T
  + Gamma`` (the recursion whose fixed point is (9a)-(9b));

so ``r_k = r_z,k + r_g,k`` with ``r_z,k in R_z,k = C E_k ⊕ F_z V_z`` (8) and
``r_g,k ~ N(mu_k, Q_k)``, ``mu_k = C m_k + F_g v_mean``, ``Q_k = C P_k C^T + F_g Q_v
F_g^T`` (10).  ``R_k = R_z,k ⊕ R_g,k`` with ``R_g,k`` the confidence zonotope of
Theorem 5.1 for ``N(mu_k, Q_k)`` satisfies ``P(r_k in R_k) >= 1 - alpha`` at every
``k >= 1`` (the argument of Theorem 5.2, step by step): a detector valid from the
first step, without burn-in.  As ``k -> inf``, ``R_k`` tends to ``C F_inf ⊕ F_z V_z
⊕ R_g``, which the steady ``R`` (built on an outer approximation of ``F_inf``)
contains.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import pandas as pd

from fdsim import tolerances as tol
from fdsim.analysis.calibration import calibrated_confidence
from fdsim.analysis.core import analyse_scenario, with_analysis
from fdsim.analysis.gaussian import confidence_zonotope, steady_state
from fdsim.analysis.mdf import FAULT_KINDS, compute_mdf, difference_facets
from fdsim.errors import ScenarioError, SimulationError
from fdsim.model.checks import as_int
from fdsim.model.config import FIELDS, config_from_kwargs
from fdsim.model.initial import InitialLaw, make_initial, zero_initial  # noqa: F401  (re-exported)
from fdsim.model.scenario import as_scenario
from fdsim.sets.membership import MembershipOracle
from fdsim.sets.zonotope import Zonotope

__all__ = ["InitialLaw", "make_initial", "zero_initial", "mdf_within", "delay_directions", "HealthySets", "healthy_sets",
           "bounded_residual_sets", "DelayMDFTable", "delay_mdf", "scenario_delay_mdf", "PerStepSetDetector",
           "per_step_hybrid"]


# ------------------------------------------------------------ fault directions
def delay_directions(model, kind: str, index: int, D: int) -> np.ndarray:
    """``(D, n_y)``: row ``d - 1`` is the residual shift per unit fault at step
    ``onset + d`` (``lambda_d`` or ``sigma_d``, module docstring), d = 1..D."""
    if kind not in FAULT_KINDS:
        raise ScenarioError(f"fault kind must be one of {', '.join(FAULT_KINDS)}, got {kind!r}")
    col = model.fault_column(kind, index)
    if kind == "actuator":
        fe, fr = col, np.zeros(model.n_y)                 # (13)
    else:
        fe, fr = -(model.L @ col), col                    # e+ = A_cl e - L P_i s,  r = C e + P_i s
    out = np.empty((D, model.n_y))
    e = np.zeros(model.n_x)                               # fault part of e at step onset + d
    for d in range(D):
        out[d] = model.C @ e + fr
        e = model.A_cl @ e + fe
    return out


# ---------------------------------------------------------- time-varying sets
@dataclass(frozen=True, eq=False)
class HealthySets:
    """The healthy residual sets ``R_k`` of steps ``k = 1..steps`` (module docstring).

    ``R_z[k-1]``, ``R_g[k-1]``, ``R[k-1]``; ``mu[k-1]``, ``Q[k-1]`` the Gaussian law
    of ``r_g,k``; ``probability[k-1] = P(r_g,k in R_g,k)`` (exact for the box).
    """

    initial: InitialLaw
    alpha: float
    confidence_set: str
    R_z: tuple[Zonotope, ...]
    R_g: tuple[Zonotope, ...]
    R: tuple[Zonotope, ...]
    mu: np.ndarray
    Q: np.ndarray
    probability: np.ndarray

    @property
    def steps(self) -> int:
        """Number of steps covered, the ``k`` of the last set ``R_k``."""
        return len(self.R)

    def at(self, k: int) -> Zonotope:
        """``R_k`` (1-based step)."""
        if not 1 <= k <= self.steps:
            raise SimulationError(f"step must be in 1..{self.steps}, got {k}")
        return self.R[k - 1]


def bounded_residual_sets(model, E0: Zonotope, steps: int) -> list[Zonotope]:
    """``R_z,k = C E_k ⊕ F_z V_z``, k = 1..steps, with ``E_1 = E0`` and
    ``E_{k+1} = A_cl E_k ⊕ W`` (6a), computed in the residual space: the
    generators of ``R_z,k`` are ``[C A_cl^{k-1} H_E0, C A_cl^i H_W (i < k-1), F_z H_v]``."""
    A_cl, C = model.A_cl, model.C
    W = model.E_z @ model.W_z + (-(model.L @ model.F_z)) @ model.V_z      # input set of (6a)
    FV = model.F_z @ model.V_z
    M = C.copy()                                # C A_cl^{k-1}
    c_e = E0.center.copy()                      # centre of E_k
    blocks: list[np.ndarray] = []               # C A_cl^i H_W, i < k - 1
    out = []
    for k in range(1, steps + 1):
        gens = np.hstack([M @ E0.generators, *blocks, FV.generators])
        out.append(Zonotope(C @ c_e + FV.center, gens))
        blocks.append(M @ W.generators)         # C A_cl^{k-1} H_W joins at step k + 1
        M = M @ A_cl
        c_e = A_cl @ c_e + W.center
    return out


def healthy_sets(model, initial: InitialLaw, steps: int, alpha: float, confidence_set: str = "paper",
                 gaussian_scale: float = 1.0) -> HealthySets:
    """``R_k = R_z,k ⊕ R_g,k`` for k = 1..steps from the initial law (module docstring).

    ``gaussian_scale`` multiplies the generators of every ``R_g,k``; it exists for
    negative controls, not for use.
    """
    if steps < 1:
        raise SimulationError(f"steps must be >= 1, got {steps}")
    gss = steady_state(model)
    A_cl, C = model.A_cl, model.C
    R_z = bounded_residual_sets(model, initial.E0, steps)
    FQF = model.F_g @ model.Q_v @ model.F_g.T
    m, P = initial.mean.astype(float), initial.cov.astype(float)
    mus, Qs, R_g, R, prob = [], [], [], [], []
    for k in range(steps):
        mu = C @ m + model.F_g @ model.v_mean                       # (10), step by step
        Q = C @ P @ C.T + FQF
        Q = 0.5 * (Q + Q.T)
        if confidence_set == "calibrated":
            # The smallest box that still covers every vertex of this step's R_z,k (fdsim.analysis.calibration).

            conf = calibrated_confidence(R_z[k], mu, Q, alpha)
        else:
            conf = confidence_zonotope(mu, Q, alpha, confidence_set)    # Theorem 5.1
        Rg = Zonotope(conf.set.center, gaussian_scale * conf.set.generators)
        mus.append(mu)
        Qs.append(Q)
        R_g.append(Rg)
        prob.append(conf.probability)
        R.append((R_z[k] + Rg).compact())
        m = A_cl @ m + gss.gamma_mean                               # mean recursion, fixed point (9a)
        P = A_cl @ P @ A_cl.T + gss.gamma_cov                       # covariance recursion, fixed point (9b)
        P = 0.5 * (P + P.T)
    return HealthySets(initial, alpha, confidence_set, tuple(R_z), tuple(R_g), tuple(R), np.array(mus),
                       np.array(Qs), np.array(prob))


# ------------------------------------------------------------------ delay MDF
@dataclass(frozen=True, eq=False)
class DelayMDFTable:
    """``MDF_d`` of every fault for d = 1..D, and the steady MDF it tends to.

    ``sets`` is ``"steady"`` (the steady ``R`` at every step: stationary start) or
    ``"time-varying"`` (``R_{onset+d}``).  ``records[label]`` is the list of
    :class:`~fdsim.analysis.mdf.FaultMDF` for d = 1..D (``mdf`` infinite where the fault
    does not move the residual yet, e.g. an actuator fault at d = 1).
    """

    onset: int
    delays: int
    sets: str
    steady: dict
    records: dict

    def mdf(self, label: str) -> np.ndarray:
        """``MDF_d`` of fault ``label`` for d = 1..``delays``, array of shape (delays,)."""
        return np.array([r.mdf for r in self.records[label]])

    def to_frame(self) -> pd.DataFrame:
        """The table as a DataFrame: one row per fault and delay ``d``, with the steady MDF,
        the ratio to it and the fault direction ``lambda_j``."""
        rows = []
        for label, recs in self.records.items():
            steady = self.steady[label]
            for d, r in enumerate(recs, start=1):
                rows.append({
                    "fault": label, "kind": r.kind, "index": r.index, "d": d, "step": self.onset + d,
                    "sets": self.sets, "mdf_d": r.mdf, "method": r.method, "steady_mdf": steady,
                    "ratio": r.mdf / steady if np.isfinite(steady) and steady > 0 else np.nan,
                    **{f"lambda_{j + 1}": v for j, v in enumerate(r.direction)},
                })
        return pd.DataFrame(rows)


def delay_mdf(analysis, delays: int, *, onset: int = 10, sets: HealthySets | None = None,
              max_facets: int = tol.MAX_FACETS, method: str = "facets") -> DelayMDFTable:
    """``MDF_d`` for d = 1..``delays`` of every fault of ``analysis.model``.

    With ``sets=None`` the healthy set of every step is the steady ``R`` of
    ``analysis`` (a stationary start); otherwise ``R_{onset+d}`` of ``sets``, which
    must reach step ``onset + delays``.  ``method`` is that of
    :func:`fdsim.analysis.mdf.compute_mdf`: ``"facets"`` (default; the zonotope-norm LP
    where the facets are too many), ``"lp"`` or ``"auto"`` (both, cross-checked).
    """
    if delays < 1:
        raise SimulationError(f"delays must be >= 1, got {delays}")
    if onset < 0:
        raise SimulationError(f"onset must be >= 0, got {onset}")
    model = analysis.model
    if sets is not None and sets.steps < onset + delays:
        raise SimulationError(f"the time-varying sets reach step {sets.steps}, the delays need step {onset + delays}")
    steady_facets = None
    if sets is None:
        steady_facets, _ = difference_facets(analysis.R, max_facets)
    step_facets: dict[int, tuple] = {}
    records, steady = {}, {}
    for kind in FAULT_KINDS:
        for i in range(1, model.n_faults[kind] + 1):
            lam = delay_directions(model, kind, i, delays)
            recs = []
            for d in range(1, delays + 1):
                if sets is None:
                    R, fac = analysis.R, steady_facets
                else:
                    k = onset + d
                    R = sets.at(k)
                    if k not in step_facets:
                        step_facets[k] = difference_facets(R, max_facets)[0]
                    fac = step_facets[k]
                recs.append(compute_mdf(R, lam[d - 1], kind, i, facets=fac, method=method))
            label = recs[0].label
            records[label] = recs
            steady[label] = analysis.fault(kind, i).mdf
    return DelayMDFTable(onset, delays, "steady" if sets is None else "time-varying", steady, records)


# ----------------------------------------------------------- per-step detector
@dataclass(frozen=True, eq=False)
class PerStepSetDetector:
    """Alarm when ``r_k`` is not in ``R_k``, the healthy set of step ``k``
    (no isolation).  The simulation engine calls :meth:`inside_at` with the
    0-based step index; steps past the last set raise."""

    name: str
    oracles: tuple[MembershipOracle, ...]
    time_varying = True

    @classmethod
    def from_sets(cls, name: str, sets) -> "PerStepSetDetector":
        """``sets``: a :class:`HealthySets` or a sequence of zonotopes (step 1 first)."""
        seq = sets.R if isinstance(sets, HealthySets) else tuple(sets)
        return cls(name, tuple(MembershipOracle(R) for R in seq))

    @property
    def labels(self) -> tuple[str, ...]:
        """Decision labels: ``healthy``, ``unknown`` and ``ambiguous`` (no isolation)."""
        return ("healthy", "unknown", "ambiguous")

    @property
    def can_isolate(self) -> bool:
        """Always ``False``: this detector only detects."""
        return False

    @property
    def steps(self) -> int:
        """Number of steps with a healthy set."""
        return len(self.oracles)

    def inside_at(self, k: int, r: np.ndarray) -> np.ndarray:
        """Membership of the columns of ``r`` (n_y, n) in the healthy set of step ``k``
        (0-based); bool array (n,)."""
        if k >= len(self.oracles):
            raise SimulationError(f"{self.name}: no healthy set for step {k + 1} (sets reach step {self.steps})")
        return self.oracles[k].contains(r)

    def inside(self, r: np.ndarray) -> np.ndarray:  # pragma: no cover - the engine uses inside_at
        """Not available: the sets depend on the step (use :meth:`inside_at`)."""
        raise SimulationError(f"{self.name} is a per-step detector: its sets depend on the step")

    def decide(self, r: np.ndarray, inside: np.ndarray) -> np.ndarray:
        """Label per run: 0 (healthy) inside the set, 1 (unknown) outside; int64 (n,)."""
        return np.where(inside, 0, 1).astype(np.int64)


def per_step_hybrid(detectors, analysis, initial: InitialLaw, steps: int) -> list:
    """``detectors`` with the one named ``hybrid`` replaced by the per-step detector
    of the sets ``R_1..R_steps`` from ``initial`` (the other methods unchanged)."""
    sets = healthy_sets(analysis.model, initial, steps, analysis.alpha, analysis.confidence_set)
    return [PerStepSetDetector.from_sets("hybrid", sets) if d.name == "hybrid" else d for d in detectors]


def scenario_delay_mdf(sc, analysis, delays: int) -> DelayMDFTable:
    """``MDF_d`` of a scenario, d = 1..``delays``, with the sets its start calls for:
    the steady ``R`` for ``simulation.init = "stationary"``, the time-varying ``R_k``
    from ``e_1 = 0`` (``"zero"``) or from ``[initial]`` (``"given"``) otherwise."""
    onset = sc.simulation.onset
    init = sc.simulation.init
    if init == "stationary":
        return delay_mdf(analysis, delays, onset=onset)
    initial = sc.initial if init == "given" else zero_initial(analysis.model)
    sets = healthy_sets(analysis.model, initial, onset + delays, analysis.alpha, analysis.confidence_set)
    return delay_mdf(analysis, delays, onset=onset, sets=sets)


def mdf_within(system, delays: int, *, alpha: float | None = None, confidence_set: str | None = None,
               onset: int | None = None, init: str | None = None) -> DelayMDFTable:
    """The MDF within ``d`` steps, ``d = 1..delays``, of every fault of ``system``
    (``fdsim mdf --delays``): the smallest fault detected with probability
    ``>= 1 - alpha`` at step ``onset + d``.

    ``system`` is a :class:`fdsim.System` or a scenario; ``alpha``,
    ``confidence_set``, ``onset`` and ``init`` override its settings (a system:
    0.05, ``paper``, 10, ``stationary``).

    Examples
    --------
    >>> import fdsim
    >>> t = fdsim.mdf_within(fdsim.load_scenario("vehicle").system, 5)
    >>> t.delays, int(t.to_frame()["d"].max())
    (5, 5)
    """

    delays = as_int(delays, "delays", low=1, high=10**5)
    sc = with_analysis(as_scenario(system), alpha, confidence_set)
    if onset is not None or init is not None:
        sc = dataclasses.replace(sc, config=config_from_kwargs(sc.config, onset=onset, init=init))
    if sc.config.init == "given" and sc.initial is None:
        raise ScenarioError(f"{FIELDS['init'][1]} = \"given\" needs an initial law ([initial]), got none")
    return scenario_delay_mdf(sc, analyse_scenario(sc), delays)
