"""Simulation: the vectorised Monte Carlo engine of (1)-(5), the detectors that
evaluate its residuals, and a per-trajectory reference for the tests."""
