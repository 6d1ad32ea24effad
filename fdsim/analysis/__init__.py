"""Analysis: the stationary Gaussian law (Theorem 4.1), the confidence sets
(Theorem 5.1), the healthy residual set R (Theorem 5.2) and the MDF of every
fault (Theorem 5.3)."""
from fdsim.analysis.core import Analysis, analyse, analyse_scenario, bounded_disturbance_set, residual_bounded_set

__all__ = ["Analysis", "analyse", "analyse_scenario", "bounded_disturbance_set", "residual_bounded_set"]
