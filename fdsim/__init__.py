"""fdsim: minimal detectable faults under hybrid Gaussian and bounded uncertainty.

The data flow, one module each:

scenario file -> :mod:`fdsim.scenario` -> :class:`fdsim.model.Model`
-> sets and MDF (:mod:`fdsim.sets.zonotope`, :mod:`fdsim.sets.invariant`,
:mod:`fdsim.analysis.gaussian`, :mod:`fdsim.analysis.mdf`, :mod:`fdsim.analysis.core`)
-> simulation (:mod:`fdsim.simulation.engine`, :mod:`fdsim.simulation.detectors`)
-> statistics (:mod:`fdsim.stats`, :mod:`fdsim.study`)
-> report and figures (:mod:`fdsim.report.figures`, :mod:`fdsim.report.markdown`).
"""
import importlib

__version__ = "0.1.0"

#: Public names and the modules that define them, imported on first use so that
#: ``import fdsim`` (and the command line's start) loads no numerical module.
_LAZY = {
    "Analysis": "fdsim.analysis.core", "analyse": "fdsim.analysis.core",
    "FdsimError": "fdsim.errors", "ScenarioError": "fdsim.errors", "SimulationError": "fdsim.errors",
    "StabilityError": "fdsim.errors",
    "Scenario": "fdsim.scenario", "load_scenario": "fdsim.scenario",
    "Zonotope": "fdsim.sets.zonotope",
}
__all__ = [*_LAZY, "__version__"]


def __getattr__(name):
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'fdsim' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
