"""The named choices of a study, defined once.  The scenario loader and the
command line validate against these; the engine dispatches on them."""

#: Bounded-disturbance models of the engine (see :mod:`fdsim.simulation.engine`).
DISTURBANCES = ("uniform", "vertex", "worst")
#: Initial error: drawn from the stationary law, zero, or from a given law ([initial], fdsim.analysis.transient).
INITS = ("stationary", "zero", "given")
#: Error dynamics (4)-(5) alone, or the plant (1) with the observer (2).
MODES = ("error", "plant")
#: Residual evaluation methods: the hybrid detector of the paper and the comparison
#: methods of :mod:`fdsim.methods` (the keys of its registry, in this order).
METHODS = ("hybrid", "bounded", "chi2", "chi2-gauss-only")
#: Estimators of a study: plain Monte Carlo, or importance sampling of the steady rates.
ESTIMATORS = ("mc", "is")

#: The confidence sets R_g, name -> what it is.  Every dispatch on the name and
#: every "unknown confidence set" message comes from this one dict.
CONFIDENCE_SETS = {
    "paper": "box around the 1 - alpha ellipsoid in the eigenbasis of Q (Theorem 5.1), radius sqrt(chi2_ny(1 - alpha))",
    "exact-box": "eigenbasis box of probability exactly 1 - alpha, radius Phi^-1((1 + (1 - alpha)^(1/r)) / 2)",
    "calibrated": "smallest eigenbasis box with min over x in R_z of P(x + r_g in R_z + R_g) >= 1 - alpha "
                  "(numerical coverage, fdsim.analysis.calibration)",
}
#: Fault kinds: columns of G (actuator) and of P (sensor).
FAULT_KINDS = ("actuator", "sensor")

#: Objectives of ``fdsim design`` (:mod:`fdsim.analysis.design`).
OBJECTIVES = ("max-ratio", "weighted-sum", "delay")

#: ``fdsim reproduce`` (:mod:`fdsim.report.reproduce`): the shipped scenarios (see :mod:`fdsim.model.shipped`).
DEFAULT_SCENARIOS = ("manipulator.toml", "vehicle.toml")
#: Runs per configuration by default: the scenario's own ``runs``, at most this.
#: Both shipped scenarios ask for 20000.
DEFAULT_RUNS = 20_000
#: Runs per point of the power curve: this fraction of the runs.
POWER_FRACTION = 4

#: Isolation rules of the set-based detectors, name -> what it is.  Every dispatch on
#: the name and every "unknown isolation rule" message comes from this one dict.
ISOLATIONS = {
    "swept": "fault i is a candidate when r_k is in R + {lambda_i f : f >= f_i*}, any magnitude from its MDF on",
    "at-mdf": "fault i is a candidate when r_k is in R + lambda_i f_i*, the faulty set (18b) at exactly its MDF",
}
