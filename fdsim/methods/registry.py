"""The detectors a study can run, by method name.

``hybrid`` is the method of the paper (the healthy set R and the faulty sets of
:func:`fdsim.analysis.analyse`); the comparison methods of Section 6.2 come
from :mod:`fdsim.methods.compare`.  The table is explicit: nothing registers
itself by being imported.
"""
from __future__ import annotations

from dataclasses import replace

from fdsim.errors import SimulationError
from fdsim.methods.compare import stateless_builders
from fdsim.simulation.detectors import SetDetector

#: Builders of the stateless comparison detectors by method name; each takes
#: ``(scenario, analysis, options)`` and returns a detector.
DETECTOR_BUILDERS: dict = stateless_builders()


def hybrid_detector(analysis, healthy_set=None, isolation: str = "swept") -> SetDetector:
    """The paper's set-based detector: healthy set R (Theorem 5.2) and one
    faulty set per fault (Theorem 5.3), isolating by the rule ``isolation``
    (:data:`fdsim.choices.ISOLATIONS`)."""
    return SetDetector.from_sets("hybrid", analysis.R, analysis.faults, healthy_set, isolation)


def build_detectors(sc, analysis, opts, healthy_set=None, disturbance: str | None = None) -> list:
    """The detectors of ``opts.methods``, in order, for judging under the
    disturbance model ``disturbance`` (default ``opts.disturbances[0]``): a
    chi-square test is moment-matched to that model
    (:data:`fdsim.methods.compare.CHI2_MATCHED_MODEL`)."""
    if disturbance is not None:
        opts = replace(opts, disturbances=(disturbance,))
    dets = []
    for m in opts.methods:
        if m == "hybrid":
            dets.append(hybrid_detector(analysis, healthy_set, opts.isolation))
        elif m in DETECTOR_BUILDERS:
            dets.append(DETECTOR_BUILDERS[m](sc, analysis, opts))
        else:
            raise SimulationError(f"unknown method {m!r}; expected one of hybrid, {', '.join(DETECTOR_BUILDERS)}")
    return dets
