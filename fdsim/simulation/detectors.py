"""Residual evaluators applied to simulated residuals.

A detector turns residuals ``r`` (``(n_y, N)``, runs along the last axis) into
``inside`` (no alarm) and, optionally, an isolation decision.  Several
detectors are applied to the same simulated residuals, so that comparisons
between methods are paired (same noise, same fault).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fdsim.sets.membership import MembershipOracle


@dataclass(frozen=True, eq=False)
class SetDetector:
    """Alarm when ``r_k`` is not in the healthy set ``R`` (Section 5); isolation by
    membership of ``r_k`` in each faulty set ``R + lambda_i f_i*`` (18b).

    Decision labels: 0 healthy; ``j`` the unique faulty set containing ``r``;
    ``F + 1`` unknown (in none); ``F + 2`` ambiguous (in several).
    """

    name: str
    oracle: MembershipOracle
    shifts: np.ndarray            # (F, n_y)
    fault_labels: tuple[str, ...]
    #: An alarm after this many consecutive exits of ``R`` (the engine keeps the run
    #: lengths, :mod:`fdsim.simulation.mission`); 1: at every exit.
    persistence: int = 1

    @classmethod
    def from_sets(cls, name: str, R, faults, healthy_set=None, persistence: int = 1) -> "SetDetector":
        """``faults``: FaultMDF records; those with a finite, positive MDF get a faulty set."""
        shifts, labels = [], []
        for f in faults:
            if f.simulable:
                shifts.append(f.direction * f.mdf)
                labels.append(f.label)
        oracle = MembershipOracle(R if healthy_set is None else healthy_set)
        return cls(name, oracle, np.array(shifts, dtype=float).reshape(-1, R.dim), tuple(labels), int(persistence))

    @property
    def labels(self) -> tuple[str, ...]:
        """Decision labels: ``healthy``, one per fault, ``unknown`` and ``ambiguous``."""
        return ("healthy", *self.fault_labels, "unknown", "ambiguous")

    @property
    def can_isolate(self) -> bool:
        """Whether the detector has fault sets to isolate with."""
        return len(self.fault_labels) > 0

    def inside(self, r: np.ndarray) -> np.ndarray:
        """Membership of the columns of ``r`` (n_y, n) in the healthy set; bool (n,)."""
        return self.oracle.contains(r)

    def decide(self, r: np.ndarray, inside: np.ndarray) -> np.ndarray:
        """Label per run, int64 (n,): 0 inside the healthy set, ``j`` if only fault set
        ``j`` holds the residual, ``F + 1`` (unknown) if none, ``F + 2`` (ambiguous) if several."""
        n = r.shape[1]
        F = self.shifts.shape[0]
        hits = np.zeros(n, dtype=np.int64)
        which = np.zeros(n, dtype=np.int64)
        for j in range(F):
            inj = self.oracle.contains_shifted(r, self.shifts[j])
            hits += inj
            which[inj] = j + 1
        label = np.where(hits == 1, which, np.where(hits == 0, F + 1, F + 2))
        label[inside] = 0
        return label
