"""The named choices of a study, defined once.  The scenario loader and the
command line validate against these; the engine dispatches on them."""

#: Bounded-disturbance models of the engine (see :mod:`fdsim.simulation.engine`).
DISTURBANCES = ("uniform", "vertex", "worst")
#: Initial error: drawn from the stationary law, zero, or from a given law ([initial], fdsim.analysis.transient).
INITS = ("stationary", "zero", "given")
#: Error dynamics (4)-(5) alone, or the plant (1) with the observer (2).
MODES = ("error", "plant")
#: Residual evaluation methods that a scenario can ask for.
METHODS = ("hybrid", "bounded", "chi2")
