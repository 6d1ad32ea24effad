"""fdsim: minimal detectable faults under hybrid Gaussian and bounded uncertainty.

The data flow, one module each:

scenario file -> :mod:`fdsim.scenario` -> :class:`fdsim.model.Model`
-> sets and MDF (:mod:`fdsim.sets.zonotope`, :mod:`fdsim.sets.invariant`,
:mod:`fdsim.analysis.gaussian`, :mod:`fdsim.analysis.mdf`, :mod:`fdsim.analysis.core`)
-> simulation (:mod:`fdsim.simulation.engine`, :mod:`fdsim.simulation.detectors`)
-> statistics (:mod:`fdsim.stats`, :mod:`fdsim.study`)
-> report and figures (:mod:`fdsim.report.figures`, :mod:`fdsim.report.markdown`).
"""
from fdsim.analysis.core import Analysis, analyse
from fdsim.errors import FdsimError, ScenarioError, SimulationError, StabilityError
from fdsim.scenario import Scenario, load_scenario
from fdsim.sets.zonotope import Zonotope

__version__ = "0.1.0"
__all__ = ["Analysis", "analyse", "FdsimError", "ScenarioError", "SimulationError", "StabilityError",
           "Scenario", "load_scenario", "Zonotope", "__version__"]
