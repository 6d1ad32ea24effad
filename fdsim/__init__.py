"""fdsim: minimal detectable faults under hybrid Gaussian and bounded uncertainty.

The public face (everything a script or a notebook needs)::

    import fdsim
    sc = fdsim.load_scenario("vehicle")            # a shipped name or a path
    system = sc.system                             # or fdsim.System(A=..., ...)
    an = fdsim.analyse(system, alpha=0.05)         # sets R_z, R_g, R and the MDFs
    an.mdf                                         # DataFrame, one row per fault
    res = fdsim.validate(system, runs=20000, seed=1)
    res.verdicts                                   # DataFrame, one row per verdict
    fdsim.plot.coverage(res)                       # a matplotlib Figure

The data flow, one folder each: scenario file -> :mod:`fdsim.model.scenario` ->
:class:`fdsim.System` -> sets (:mod:`fdsim.sets`) and MDF (:mod:`fdsim.analysis`)
-> simulation (:mod:`fdsim.simulation`, :mod:`fdsim.methods`) -> statistics
(:mod:`fdsim.stats`, :mod:`fdsim.study.core`, :mod:`fdsim.study.result`) -> report and
figures (:mod:`fdsim.report`, :mod:`fdsim.plot`).  The command line
(:mod:`fdsim.cli`) is a thin layer over the same functions.

Examples
--------
>>> import fdsim
>>> fdsim.load_scenario("vehicle").system.n_y
2
"""
import importlib

__version__ = "0.1.0"

#: Public names and the modules that define them, imported on first use so that
#: ``import fdsim`` (and the command line's start) loads no numerical module.
_LAZY = {
    "Analysis": "fdsim.analysis.core", "analyse": "fdsim.analysis.core",
    "FdsimError": "fdsim.errors", "ScenarioError": "fdsim.errors", "SimulationError": "fdsim.errors",
    "StabilityError": "fdsim.errors",
    "Scenario": "fdsim.model.scenario", "load_scenario": "fdsim.model.scenario",
    "SHIPPED": "fdsim.model.shipped", "shipped_scenarios": "fdsim.model.shipped",
    "System": "fdsim.model.system",
    "Validation": "fdsim.study.result", "validate": "fdsim.study.pipeline", "run": "fdsim.study.pipeline",
    "design": "fdsim.analysis.design", "DesignOptions": "fdsim.analysis.design",
    "mdf_within": "fdsim.analysis.transient",
    "isolability": "fdsim.analysis.isolability", "Isolability": "fdsim.analysis.isolability",
    "mission": "fdsim.simulation.mission", "Mission": "fdsim.simulation.mission",
    "Persistence": "fdsim.model.persistence",
    "Monitor": "fdsim.study.recorded", "detect": "fdsim.study.recorded", "simulate_log": "fdsim.study.recorded", "StudyConfig": "fdsim.model.config", "config_from_kwargs": "fdsim.model.config", "Truth": "fdsim.model.truth",
    "Zonotope": "fdsim.sets.zonotope",
}
#: Public modules, also loaded on first use (``fdsim.plot`` imports matplotlib).
_LAZY_MODULES = ("plot",)
__all__ = [*_LAZY, *_LAZY_MODULES, "__version__"]


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
    elif name in _LAZY_MODULES:
        value = importlib.import_module(f"fdsim.{name}")
    else:
        raise AttributeError(f"module 'fdsim' has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_LAZY) | set(_LAZY_MODULES))
