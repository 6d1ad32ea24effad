"""The set-based analysis of Sections 4-5: sets R_z, R_g, R and every MDF."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pandas loads on use (start-up time)
    import pandas as pd

from fdsim import tolerances as tol
from fdsim.analysis.calibration import calibrated_confidence
from fdsim.analysis.gaussian import (
    CONFIDENCE_SETS,
    ConfidenceZonotope,
    GaussianSteadyState,
    box_confidence,
    confidence_zonotope,
    steady_state,
)
from fdsim.analysis.mdf import FAULT_KINDS, FaultMDF, compute_mdf, difference_facets, fault_direction
from fdsim.errors import ScenarioError, step
from fdsim.model.checks import as_choice, as_float, as_int
from fdsim.model.config import check_alpha
from fdsim.model.config import FIELDS
from fdsim.sets.invariant import MRPIResult, mrpi_outer
from fdsim.sets.zonotope import Zonotope


@dataclass(frozen=True, eq=False)
class Analysis:
    """Everything the detector needs, with the accuracy of each step.

    ``R_z`` (8), ``R_g`` (Theorem 5.1), ``R = R_z ⊕ R_g`` (18a) and the MDF of
    every actuator and sensor fault (Theorem 5.3).  :attr:`mdf` is the table of
    MDFs, one row per fault.

    Examples
    --------
    >>> import fdsim
    >>> an = fdsim.analyse(fdsim.load_scenario("vehicle"))
    >>> an                                                  # doctest: +ELLIPSIS
    Analysis(alpha=0.05, confidence_set='paper', n_y=2, R with ... generators, MDF f1=..., f2=..., s1=..., s2=...)
    >>> an.mdf[["fault", "kind", "index"]].values.tolist()
    [['f1', 'actuator', 1], ['f2', 'actuator', 2], ['s1', 'sensor', 1], ['s2', 'sensor', 2]]
    """

    model: object
    alpha: float
    confidence_set: str
    mrpi: MRPIResult
    gaussian: GaussianSteadyState
    confidence: ConfidenceZonotope
    R_z: Zonotope
    R_g: Zonotope
    R: Zonotope
    faults: tuple[FaultMDF, ...]
    facet_count: int
    facets_used: bool

    def fault(self, kind: str, index: int) -> FaultMDF:
        """The :class:`FaultMDF` of the ``kind`` fault ``index``; raises ``KeyError`` if absent."""
        for f in self.faults:
            if f.kind == kind and f.index == index:
                return f
        raise KeyError(f"no {kind} fault {index}")

    @property
    def mdf(self) -> "pd.DataFrame":
        """The MDF of every fault, one row each (the columns of ``mdf.csv``'s
        first part: see ``docs/outputs.md``)."""
        return self.to_frame()

    def __repr__(self) -> str:
        mdfs = ", ".join(f"{f.label}={f.mdf:.4g}" for f in self.faults)
        return (f"Analysis(alpha={self.alpha:g}, confidence_set={self.confidence_set!r}, n_y={self.R.dim}, "
                f"R with {self.R.n_generators} generators, MDF {mdfs})")

    def to_frame(self) -> "pd.DataFrame":
        """The MDF table as a DataFrame (see :attr:`mdf`)."""
        import pandas as pd  # deferred: fdsim mdf needs no pandas (start-up time)

        rows = []
        for f in self.faults:
            rows.append({
                "fault": f.label, "kind": f.kind, "index": f.index, "mdf": f.mdf, "method": f.method,
                "mdf_facets": f.mdf_facets, "mdf_lp": f.mdf_lp, "rel_diff": f.agreement,
                **{f"lambda_{j + 1}": v for j, v in enumerate(f.direction)},
            })
        return pd.DataFrame(rows)


def bounded_disturbance_set(model) -> Zonotope:
    """``E_z W_z ⊕ (-L F_z) V_z``, the input set of (6a)."""
    return model.E_z @ model.W_z + (-(model.L @ model.F_z)) @ model.V_z


def residual_bounded_set(model, mrpi: MRPIResult) -> Zonotope:
    """(8): ``R_z = C E_z ⊕ F_z V_z``."""
    return model.C @ mrpi.set + model.F_z @ model.V_z


def analyse_scenario(sc, **kw) -> "Analysis":
    """:func:`analyse` with the analysis settings of a scenario."""
    kw.setdefault("mrpi_max_terms", sc.mrpi_max_terms)
    with step(f"the analysis of {sc.name}"):
        return analyse(sc.model, sc.alpha, sc.confidence_set, sc.mrpi_rtol, sc.mdf_method, **kw)


def _check_finite(value, what: str) -> None:
    """A derived quantity that overflowed names what to change, rather than
    propagating NaN or infinity into a silently wrong MDF."""
    if not np.all(np.isfinite(value)):
        raise ScenarioError(
            f"{what} is not finite: the model's numbers are out of the range double precision can carry "
            f"through the analysis; rescale the units (plant, observer, bounded and gaussian matrices)")


def analyse(
    model,
    alpha: float | None = None,
    confidence_set: str | None = None,
    mrpi_rtol: float | None = None,
    mdf_method: str | None = None,
    max_facets: int | None = None,
    gaussian_scale: float = 1.0,
    mrpi_max_terms: int | None = None,
) -> Analysis:
    """The set-based analysis of a system: ``R_z``, ``R_g``, ``R`` and every MDF.

    Parameters
    ----------
    model : System, Model or Scenario
        The system; a scenario supplies the defaults of the other arguments
        from its ``[analysis]`` table.
    alpha : float
        False-alarm bound of the Gaussian confidence set (0.05).
    confidence_set : str
        ``"paper"`` (the construction of Theorem 5.1) or another name of
        :data:`fdsim.analysis.gaussian.CONFIDENCE_SETS`.
    mrpi_rtol : float
        Relative Hausdorff accuracy of the mRPI outer approximation (6a).
    mdf_method : str
        ``"auto"``, ``"facets"`` or ``"lp"`` (Theorem 5.3 by facet enumeration
        or by the zonotope-norm LP; ``auto`` computes both when the facet count
        allows).
    max_facets : int
        The facet count above which only the LP is used.
    gaussian_scale : float
        Multiplies the generators of ``R_g``; it exists for negative controls
        (a deliberately shrunk healthy set), not for use.
    mrpi_max_terms : int
        The most powers of ``A - L C`` the mRPI sum may take (the scenario
        setting ``analysis.mrpi_max_terms``).

    Returns
    -------
    Analysis

    Examples
    --------
    >>> import fdsim
    >>> sc = fdsim.load_scenario("vehicle")
    >>> an = fdsim.analyse(sc.system, alpha=0.05, confidence_set="paper")
    >>> an.mdf.loc[0, "fault"], bool(an.mdf.loc[0, "mdf"] > 0)
    ('f1', True)
    """
    sc = model if getattr(model, "simulation", None) is not None and hasattr(model, "model") else None
    if sc is not None:
        model = sc.system               # the model with the scenario's name and units
        alpha = sc.alpha if alpha is None else alpha
        confidence_set = sc.confidence_set if confidence_set is None else confidence_set
        mrpi_rtol = sc.mrpi_rtol if mrpi_rtol is None else mrpi_rtol
        mdf_method = sc.mdf_method if mdf_method is None else mdf_method
        mrpi_max_terms = sc.mrpi_max_terms if mrpi_max_terms is None else mrpi_max_terms
    alpha = 0.05 if alpha is None else alpha
    confidence_set = "paper" if confidence_set is None else confidence_set
    mrpi_rtol = tol.MRPI_RTOL if mrpi_rtol is None else mrpi_rtol
    mdf_method = "auto" if mdf_method is None else mdf_method
    mrpi_max_terms = tol.MRPI_MAX_TERMS if mrpi_max_terms is None else mrpi_max_terms
    if not hasattr(model, "A_cl"):
        raise ScenarioError(f"model must be a fdsim.System, a Model or a Scenario (fdsim.load_scenario(name) reads "
                            f"one), got {type(model).__name__} {model!r}"[:300])
    alpha = check_alpha(alpha, "alpha")
    confidence_set = as_choice(confidence_set, "confidence_set", CONFIDENCE_SETS)
    mdf_method = as_choice(mdf_method, "mdf_method", ("auto", "facets", "lp"))
    mrpi_rtol = as_float(mrpi_rtol, "mrpi_rtol", low=0, high=1, low_open=True, high_open=True)
    mrpi_max_terms = as_int(mrpi_max_terms, "mrpi_max_terms", low=1, high=10**7)
    if max_facets is not None:
        max_facets = as_int(max_facets, "max_facets", low=1)
    gaussian_scale = as_float(gaussian_scale, "gaussian_scale", low=0)
    mrpi, gss, conf, R_z, R_g, R = healthy_sets(model, alpha, confidence_set, mrpi_rtol, mrpi_max_terms,
                                                gaussian_scale)
    faults, count, used = fault_mdfs(model, R, mdf_method, max_facets)
    return Analysis(model, alpha, confidence_set, mrpi, gss, conf, R_z, R_g, R, faults, count, used)


def healthy_sets(model, alpha: float, confidence_set: str, mrpi_rtol: float, mrpi_max_terms: int,
                 gaussian_scale: float = 1.0):
    """The sets of :func:`analyse` without the MDFs, from checked arguments:
    ``(mrpi, steady state, confidence set, R_z, R_g, R)``, (6a) (7) (10) Theorem 5.1 (9)."""
    with np.errstate(over="ignore", invalid="ignore"):
        W = bounded_disturbance_set(model)
        _check_finite(W.generators, "the bounded disturbance set E_z W_z + (-L F_z) V_z")
        mrpi = mrpi_outer(model.A_cl, W, rtol=mrpi_rtol, max_terms=mrpi_max_terms)
        _check_finite(mrpi.set.generators, "the mRPI set of the bounded error")
        R_z = residual_bounded_set(model, mrpi)
        gss = steady_state(model)
        _check_finite(gss.Q, "the stationary residual covariance Q of (10)")
        _check_finite(gss.mu, "the stationary residual mean of (10)")
        if confidence_set == "calibrated":
            conf = calibrated_confidence(R_z, gss.mu, gss.Q, alpha)
        else:
            conf = confidence_zonotope(gss.mu, gss.Q, alpha, confidence_set)
        _check_finite(conf.set.generators, f"the confidence set R_g for analysis.alpha = {alpha:g}")
        R_g = Zonotope(conf.set.center, gaussian_scale * conf.set.generators)
        R = (R_z + R_g).compact()
        _check_finite(R.generators, "the healthy residual set R")
    return mrpi, gss, conf, R_z, R_g, R


def fault_mdfs(model, R: Zonotope, mdf_method: str = "auto", max_facets: int | None = None):
    """Theorem 5.3 for every actuator and sensor fault against the healthy set ``R``:
    ``(faults, facet_count, facets_used)``."""
    facets, count = (None, 0) if mdf_method == "lp" else difference_facets(R, max_facets)
    faults = []
    for kind in FAULT_KINDS:
        for i in range(1, model.n_faults[kind] + 1):
            d = fault_direction(model, kind, i)
            faults.append(compute_mdf(R, d, kind, i, facets=facets, method=mdf_method))
    return tuple(faults), count, facets is not None


def with_radius(analysis: Analysis, radius: float, method: str, alpha: float | None = None,
                mdf_method: str = "facets") -> Analysis:
    """The same analysis with the Gaussian box of whitened half-width ``radius``:
    ``R_g = <mu, radius S^T Lambda^{1/2}>`` (the shape of Theorem 5.1, (A.16)),
    ``R = R_z ⊕ R_g`` (18a) and every MDF against it (Theorem 5.3).  ``method``
    names the radius (``"horizon"``, ``"bonferroni"``, ...); ``alpha`` is the
    per-step exit probability of the box, ``1 - (2 Phi(radius) - 1)^r``, unless given.
    ``mdf_method``: ``facets`` by default, the exact facet enumeration of Theorem 5.3
    without the LP cross-check of :func:`analyse` (the radius sweeps of the mission and
    comparison studies call this dozens of times); the LP where the facets are too many."""
    g = analysis.gaussian
    conf = box_confidence(g.mu, g.Q, float(radius), method, analysis.alpha)
    a = 1.0 - conf.probability if alpha is None else alpha
    R = (analysis.R_z + conf.set).compact()
    faults, count, used = fault_mdfs(analysis.model, R, mdf_method)
    return dataclasses.replace(analysis, alpha=float(a), confidence_set=method, confidence=conf, R_g=conf.set,
                               R=R, faults=faults, facet_count=count, facets_used=used)


def simulation_analysis(analysis, truth, rtol: float | None = None):
    """The analysis the simulator draws from: the nominal one, or under a truth a
    copy whose mRPI set, Gaussian steady state and ``R_z`` are those of the true
    model (the stationary start and the worst-case adversary live in the true
    sets), while ``R``, the faulty sets and the MDFs stay nominal."""
    if truth is None:
        return analysis

    tm = truth.model
    rtol = analysis.mrpi.rtol if rtol is None else rtol
    mrpi = mrpi_outer(tm.A_cl, bounded_disturbance_set(tm), rtol=rtol)
    return dataclasses.replace(analysis, model=tm, mrpi=mrpi, gaussian=steady_state(tm), R_z=residual_bounded_set(tm, mrpi))


def with_analysis(sc, alpha, confidence_set):
    """``sc`` with ``alpha`` and ``confidence_set`` (when given), checked as in a scenario file."""

    changes = {}
    if alpha is not None:
        changes["alpha"] = FIELDS["alpha"][0](alpha, "alpha")
    if confidence_set is not None:
        changes["confidence_set"] = FIELDS["confidence_set"][0](confidence_set, "confidence_set")
    return dataclasses.replace(sc, **changes) if changes else sc
