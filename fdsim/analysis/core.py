"""The set-based analysis of Sections 4-5: sets R_z, R_g, R and every MDF."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from fdsim import tolerances as tol
from fdsim.analysis.calibration import calibrated_confidence
from fdsim.errors import ScenarioError
from fdsim.analysis.gaussian import ConfidenceZonotope, GaussianSteadyState, confidence_zonotope, steady_state
from fdsim.sets.invariant import MRPIResult, mrpi_outer
from fdsim.analysis.mdf import FAULT_KINDS, FaultMDF, compute_mdf, difference_facets, fault_direction
from fdsim.sets.zonotope import Zonotope


@dataclass(frozen=True, eq=False)
class Analysis:
    """Everything the detector needs, with the accuracy of each step.

    ``R_z`` (8), ``R_g`` (Theorem 5.1), ``R = R_z ⊕ R_g`` (18a) and the MDF of
    every actuator and sensor fault (Theorem 5.3).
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
        for f in self.faults:
            if f.kind == kind and f.index == index:
                return f
        raise KeyError(f"no {kind} fault {index}")

    def to_frame(self) -> pd.DataFrame:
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
    alpha: float,
    confidence_set: str = "paper",
    mrpi_rtol: float = tol.MRPI_RTOL,
    mdf_method: str = "auto",
    max_facets: int | None = None,
    gaussian_scale: float = 1.0,
    mrpi_max_terms: int = 20_000,
) -> Analysis:
    """Run the whole analysis.

    ``gaussian_scale`` multiplies the generators of ``R_g``; it exists for
    negative controls (a deliberately shrunk healthy set), not for use.
    ``mrpi_max_terms`` is the scenario setting ``analysis.mrpi_max_terms``.
    """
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
    facets, count = (None, 0) if mdf_method == "lp" else difference_facets(R, max_facets)
    faults = []
    for kind in FAULT_KINDS:
        for i in range(1, model.n_faults[kind] + 1):
            d = fault_direction(model, kind, i)
            faults.append(compute_mdf(R, d, kind, i, facets=facets, method=mdf_method))
    return Analysis(model, alpha, confidence_set, mrpi, gss, conf, R_z, R_g, R, tuple(faults),
                    count, facets is not None)
