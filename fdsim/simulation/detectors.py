"""Residual evaluators applied to simulated residuals.

A detector turns residuals ``r`` (``(n_y, N)``, runs along the last axis) into
``inside`` (no alarm) and, optionally, an isolation decision.  Several
detectors are applied to the same simulated residuals, so that comparisons
between methods are paired (same noise, same fault).
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from fdsim import _jit
from fdsim.choices import ISOLATIONS
from fdsim.errors import SimulationError
from fdsim.model.persistence import Persistence
from fdsim.sets.membership import MembershipOracle
from fdsim.sets.swept import SweptSetOracle


def check_isolation(value, name: str = "isolation") -> str:
    """An isolation rule among :data:`fdsim.choices.ISOLATIONS`."""
    if value not in ISOLATIONS:
        raise SimulationError(f"{name} must be one of {', '.join(ISOLATIONS)}, got {value!r}"[:300])
    return value


@dataclass(frozen=True, eq=False)
class SetDetector:
    """Alarm when ``r_k`` is not in the healthy set ``R`` (Section 5); isolation by
    the candidate faults of ``r_k``, by one of two rules (:data:`fdsim.choices.ISOLATIONS`):

    ``"swept"`` (default)
        Fault ``i`` is a candidate when ``r_k`` lies in the swept set
        ``R + {lambda_i f : f >= f_i*}``, the union of the faulty sets (18b) of
        every magnitude from the MDF on (:class:`fdsim.sets.swept.SweptSetOracle`).
        One-sided: faults are non-negative (Section 4.2), as everywhere in fdsim.
        A fault of any size above its MDF stays a candidate.
    ``"at-mdf"``
        Fault ``i`` is a candidate when ``r_k`` lies in ``R + lambda_i f_i*``, the
        faulty set (18b) at exactly the MDF; a fault of another size is in none.

    Decision labels: 0 healthy (``r`` in ``R``); ``j`` the unique candidate;
    ``F + 1`` unknown (outside ``R``, no candidate); ``F + 2`` ambiguous (several).
    """

    name: str
    oracle: MembershipOracle
    shifts: np.ndarray            # (F, n_y): lambda_i f_i*
    fault_labels: tuple[str, ...]
    swept: tuple[SweptSetOracle, ...] = ()
    isolation: str = "swept"
    #: The alarm rule: ``m`` of the last ``n`` steps outside ``R``
    #: (:class:`fdsim.model.persistence.Persistence`; the engine keeps the exits of the
    #: last ``n`` steps, :mod:`fdsim.simulation.mission`); the default: at every exit.
    persistence: Persistence = Persistence()

    def __post_init__(self) -> None:
        check_isolation(self.isolation)
        object.__setattr__(self, "persistence", Persistence.of(self.persistence))
        if self.isolation == "swept" and len(self.swept) != len(self.fault_labels):
            raise SimulationError(f"detector {self.name}: isolation \"swept\" needs one swept set per fault "
                                  f"({len(self.fault_labels)}), got {len(self.swept)} (build it with from_sets)")

    @classmethod
    def from_sets(cls, name: str, R, faults, healthy_set=None, isolation: str = "swept",
                  persistence=1) -> "SetDetector":
        """``faults``: FaultMDF records; those with a finite, positive MDF get a faulty set;
        ``persistence``: ``m`` (consecutive exits), ``"m/n"`` or a :class:`Persistence`."""
        isolation = check_isolation(isolation)
        H = R if healthy_set is None else healthy_set
        shifts, labels, swept = [], [], []
        for f in faults:
            if f.simulable:
                shifts.append(f.direction * f.mdf)
                labels.append(f.label)
                if isolation == "swept":
                    swept.append(SweptSetOracle.of(H, f.direction, f.mdf))
        oracle = MembershipOracle(H)
        return cls(name, oracle, np.array(shifts, dtype=float).reshape(-1, R.dim), tuple(labels), tuple(swept),
                   isolation, Persistence.of(persistence))

    @functools.cached_property
    def _swept_tables(self) -> tuple | None:
        """The arguments of :func:`fdsim._jit.swept_labels` after the points: the swept
        sets' directions, centres and widths and their oracles' angular tables, packed;
        ``None`` unless the rule is ``"swept"`` in the plane with angular oracles."""
        if self.isolation != "swept" or not self.swept or self.swept[0].direction.size != 2 or any(
                sw.oracle.method != "angular" for sw in self.swept):
            return None
        tables = [sw.oracle.angular_tables() for sw in self.swept]

        def col(values):
            return np.array(values, dtype=np.float64)

        def offsets(arrays):
            return np.concatenate([[0], np.cumsum([a.size for a in arrays])]).astype(np.int64)

        lam = [sw.direction for sw in self.swept]
        return (col([d[0] for d in lam]), col([d[1] for d in lam]),
                col([sw.center[0] for sw in self.swept]), col([sw.center[1] for sw in self.swept]),
                col([float(d @ d) for d in lam]), col([sw.width for sw in self.swept]),
                col([sw.f_min for sw in self.swept]), col([t[0][0] for t in tables]), col([t[0][1] for t in tables]),
                np.concatenate([t[1] for t in tables]), np.concatenate([t[2] for t in tables]),
                np.concatenate([t[3] for t in tables]), np.concatenate([t[4] for t in tables]),
                offsets([t[1] for t in tables]), offsets([t[2] for t in tables]), offsets([t[4] for t in tables]),
                np.array([t[5] for t in tables], dtype=np.int64))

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

    def candidate(self, j: int, r: np.ndarray) -> np.ndarray:
        """Whether fault ``j`` (0-based) is a candidate for each column of ``r``; bool (n,)."""
        if self.isolation == "swept":
            return self.swept[j].contains(r)
        return self.oracle.contains_shifted(r, self.shifts[j])

    def decide(self, r: np.ndarray, inside: np.ndarray) -> np.ndarray:
        """Label per run, int64 (n,): 0 inside the healthy set, ``j`` if fault ``j`` is the
        only candidate, ``F + 1`` (unknown) if none is, ``F + 2`` (ambiguous) if several.
        Only the runs outside are tested against the faulty sets (:meth:`decide_rows`)."""
        label = np.zeros(r.shape[1], dtype=np.int64)
        rows = np.flatnonzero(~np.asarray(inside, dtype=bool))
        if rows.size:
            label[rows] = self.decide_rows(r, rows)
        return label

    def decide_rows(self, r: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """The labels :meth:`decide` gives the columns ``rows`` of ``r`` when they lie
        outside the healthy set: ``j``, ``F + 1`` or ``F + 2``; int64 (len(rows),).  Each
        point is tested on its own, so a subset gets the labels it has in the whole."""
        sub = r if rows.size == r.shape[1] else np.ascontiguousarray(r[:, rows])
        F = self.shifts.shape[0]
        packed = self._swept_tables if _jit.ENABLED else None
        if packed is not None:
            # One compiled call for every fault (the same operations as the loop below).
            out = np.empty(rows.size, dtype=np.int64)
            _jit.swept_labels(sub[0], sub[1], *packed, out)
            for sw in self.swept:
                sw.oracle.count(rows.size)
            return out
        hits = np.zeros(rows.size, dtype=np.int64)
        which = np.zeros(rows.size, dtype=np.int64)
        for j in range(F):
            inj = self.candidate(j, sub)
            hits += inj
            which[inj] = j + 1
        return np.where(hits == 1, which, np.where(hits == 0, F + 1, F + 2))
