"""Residual evaluation methods: the paper's hybrid set detector and the
comparison methods of Section 6.2 (bounded-only sets, chi-square tests), with
the paired comparison runs."""
