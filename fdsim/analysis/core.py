"""The set-based analysis of Sections 4-5: sets R_z, R_g, R and every MDF."""
from __future__ import annotations

from dataclasses import dataclass

import pandas as pd

from fdsim import tolerances as tol
from fdsim.analysis.calibration import calibrated_confidence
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
    return analyse(sc.model, sc.alpha, sc.confidence_set, sc.mrpi_rtol, sc.mdf_method, **kw)


def analyse(
    model,
    alpha: float,
    confidence_set: str = "paper",
    mrpi_rtol: float = tol.MRPI_RTOL,
    mdf_method: str = "auto",
    max_facets: int | None = None,
    gaussian_scale: float = 1.0,
) -> Analysis:
    """Run the whole analysis.

    ``gaussian_scale`` multiplies the generators of ``R_g``; it exists for
    negative controls (a deliberately shrunk healthy set), not for use.
    """
    mrpi = mrpi_outer(model.A_cl, bounded_disturbance_set(model), rtol=mrpi_rtol)
    R_z = residual_bounded_set(model, mrpi)
    gss = steady_state(model)
    if confidence_set == "calibrated":
        conf = calibrated_confidence(R_z, gss.mu, gss.Q, alpha)
    else:
        conf = confidence_zonotope(gss.mu, gss.Q, alpha, confidence_set)
    R_g = Zonotope(conf.set.center, gaussian_scale * conf.set.generators)
    R = (R_z + R_g).compact()
    facets, count = (None, 0) if mdf_method == "lp" else difference_facets(R, max_facets)
    faults = []
    for kind in FAULT_KINDS:
        for i in range(1, model.n_faults[kind] + 1):
            d = fault_direction(model, kind, i)
            faults.append(compute_mdf(R, d, kind, i, facets=facets, method=mdf_method))
    return Analysis(model, alpha, confidence_set, mrpi, gss, conf, R_z, R_g, R, tuple(faults),
                    count, facets is not None)
