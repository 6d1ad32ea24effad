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

The data flow, one folder each: scenario file -> :mod:`fdsim.scenario` ->
:class:`fdsim.System` -> sets (:mod:`fdsim.sets`) and MDF (:mod:`fdsim.analysis`)
-> simulation (:mod:`fdsim.simulation`, :mod:`fdsim.methods`) -> statistics
(:mod:`fdsim.stats`, :mod:`fdsim.study`, :mod:`fdsim.validation`) -> report and
figures (:mod:`fdsim.report`, :mod:`fdsim.plot`).  The command line
(:mod:`fdsim.cli`) is a thin layer over the same functions.

Examples
--------
>>> import fdsim
>>> fdsim.load_scenario("vehicle").system.n_y
2
"""
from fdsim.analysis.core import Analysis, analyse
from fdsim.errors import FdsimError, ScenarioError, SimulationError, StabilityError
from fdsim.scenario import Scenario, load_scenario
from fdsim.sets.zonotope import Zonotope
from fdsim.shipped import SHIPPED, shipped_scenarios
from fdsim.system import System
from fdsim.validation import Validation, validate

__version__ = "0.1.0"
__all__ = ["Analysis", "analyse", "FdsimError", "ScenarioError", "SimulationError", "StabilityError",
           "Scenario", "load_scenario", "SHIPPED", "shipped_scenarios", "System", "Validation", "validate",
           "Zonotope", "plot", "__version__"]


def __getattr__(name: str):
    # fdsim.plot imports matplotlib: loaded on first use, not with fdsim.
    if name == "plot":
        import importlib

        return importlib.import_module("fdsim.plot")
    raise AttributeError(f"module 'fdsim' has no attribute {name!r}")
