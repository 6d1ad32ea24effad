"""The alarm rule of a detector: an alarm once ``m`` of the last ``n`` residuals left ``R``.

``n = m`` is ``m`` consecutive exits; ``m = n = 1`` is the detector of Theorem 5.2
(an alarm at every exit).  One function decides the alarms,
:meth:`AlarmState.update` (a count of the exits in a ring buffer of the last ``n``
steps, per run); the simulation engine's tallies, the Gaussian check of a mission
set (:func:`fdsim.simulation.mission.window_exit_rate`), :meth:`Persistence.alarms`
and the detector on recorded data (:func:`fdsim.detect`, :class:`fdsim.Monitor`, through
:meth:`AlarmState.feed`) all call it.  :meth:`Persistence.window_statistic` is its radius-free form, for the
quantile of a mission set: the smallest radius at which a window of ``T`` steps
raises no alarm, ``max_k`` of the ``m``-th largest exit statistic among the ``n``
steps ending at ``k``.

Soundness over a window (the Gaussian-only argument of
:mod:`fdsim.simulation.mission`): ``r_k`` leaves ``R = R_z ⊕ R_g`` only if
``r_g,k`` leaves ``R_g``, so every ``n``-step stretch holds at most as many exits
of ``R`` as of ``R_g``, and ``P(alarm in the window) <= P(Gaussian alarm in the window)``.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from fdsim.errors import ScenarioError
from fdsim.model.checks import as_int

__all__ = ["Persistence", "AlarmState", "MAX_PERSISTENCE_WINDOW"]

#: The longest stretch ``n`` of an ``m``-of-``n`` rule (its ring buffer holds ``n`` steps per run).
MAX_PERSISTENCE_WINDOW = 1000
#: Runs per pass of :meth:`Persistence.window_statistic` (its temporaries are steps x this).
WINDOW_COLUMNS = 4096

_TEXT = re.compile(r"^\s*(\d+)\s*(?:/\s*(\d+)\s*)?$")


@dataclass(frozen=True)
class Persistence:
    """An alarm once at least ``m`` of the last ``n`` steps were exits (``1 <= m <= n``).

    Examples
    --------
    >>> Persistence.of("2/3").name, Persistence.of(2).name, str(Persistence.of("2/3"))
    ('persistence_2of3', 'persistence_2', '2/3')
    >>> Persistence.of("2/3").alarms(np.array([[1], [0], [1], [0]], bool))[:, 0].tolist()
    [False, False, True, False]
    """

    m: int = 1
    n: int = 1

    @classmethod
    def of(cls, value, name: str = "persistence", horizon: int | None = None) -> "Persistence":
        """A rule from ``m`` (``m`` consecutive), ``"m/n"``, ``(m, n)`` or a :class:`Persistence`;
        ``n`` at most ``horizon`` when given."""
        if isinstance(value, Persistence):
            m, n, text = value.m, value.n, str(value)
        elif isinstance(value, str):
            got = _TEXT.match(value)
            if got is None:
                raise ScenarioError(f"{name} must be m or m/n (an alarm after m of the last n exits), "
                                    f"got {value!r}"[:300])
            if got.group(2) is None:
                return cls.of(int(got.group(1)), name, horizon)
            m, n, text = int(got.group(1)), int(got.group(2)), value.strip()
        elif isinstance(value, (tuple, list)) and len(value) == 2:
            m, n = as_int(value[0], f"{name} m", low=1), as_int(value[1], f"{name} n", low=1)
            text = f"{m}/{n}"
        else:
            m = as_int(value, name, low=1, high=MAX_PERSISTENCE_WINDOW if horizon is None else horizon)
            return cls(m, m)
        if not 1 <= m <= n:
            raise ScenarioError(f"{name} must be m/n with 1 <= m <= n (an alarm after m of the last n exits), "
                                f"got {text}")
        top = MAX_PERSISTENCE_WINDOW if horizon is None else min(horizon, MAX_PERSISTENCE_WINDOW)
        if n > top:
            what = f"<= {MAX_PERSISTENCE_WINDOW}" if horizon is None or horizon > MAX_PERSISTENCE_WINDOW else \
                f"<= {horizon} (the horizon)"
            raise ScenarioError(f"{name} must be m/n with n {what}, got {text}")
        return cls(m, n)

    @property
    def consecutive(self) -> bool:
        """``m`` consecutive exits (``n = m``)."""
        return self.n == self.m

    @property
    def name(self) -> str:
        """The set's name in a mission: ``persistence_<m>`` or ``persistence_<m>of<n>``."""
        return f"persistence_{self.m}" if self.consecutive else f"persistence_{self.m}of{self.n}"

    @property
    def delay_floor(self) -> int:
        """Steps from the first exit to the earliest possible alarm: ``m - 1``."""
        return self.m - 1

    def __str__(self) -> str:
        return str(self.m) if self.consecutive else f"{self.m}/{self.n}"

    def start(self, runs: int) -> "AlarmState":
        """The state of ``runs`` detectors that have seen no step yet."""
        return AlarmState(self, runs)

    def alarms(self, exits: np.ndarray) -> np.ndarray:
        """The alarm of every step of ``exits`` (steps along axis 0, runs along axis 1)."""
        exits = np.asarray(exits, dtype=bool)
        st = self.start(exits.shape[1])
        return np.array([st.update(e) for e in exits]).reshape(exits.shape)

    def window_statistic(self, s: np.ndarray) -> np.ndarray:
        """The smallest radius at which ``alarms(s > radius)`` has no alarm, per run:
        ``max_k`` of the ``m``-th largest of ``s`` over the ``n`` steps ending at ``k``
        (steps along axis 0; ``-inf`` when the window has fewer than ``m`` steps)."""
        s = np.asarray(s, dtype=float)
        T = s.shape[0]
        if T < self.m:
            return np.full(s.shape[1:], -np.inf)
        if self.m == 1:
            return s.max(axis=0)
        if s.ndim == 2 and s.shape[1] > WINDOW_COLUMNS:
            # Runs are independent: a few thousand at a time, so that the stretches'
            # minima of a long window (T x runs each) stay small (the same values).
            return np.concatenate([self.window_statistic(s[:, j: j + WINDOW_COLUMNS])
                                   for j in range(0, s.shape[1], WINDOW_COLUMNS)])
        w = min(self.n, T)          # the stretches ending before step w lie inside the first full one
        if self.consecutive:
            run = np.minimum(s[: T - w + 1], s[1: T - w + 2])      # w >= m >= 2
            for i in range(2, w):
                np.minimum(run, s[i: T - w + 1 + i], out=run)
            return run.max(axis=0)
        out = np.full(s.shape[1:], -np.inf)
        for j in range(T - w + 1):
            np.maximum(out, np.partition(s[j: j + w], w - self.m, axis=0)[w - self.m], out=out)
        return out


class AlarmState:
    """The alarm rule of ``runs`` detectors, one step at a time: the exits of the last
    ``n`` steps in a ring buffer and their count per run."""

    def __init__(self, rule: Persistence, runs: int):
        self.m, self.n = rule.m, rule.n
        self.buffer = np.zeros((rule.n, runs), dtype=bool)
        self.count = np.zeros(runs, dtype=np.int64)
        self.at = 0

    def feed(self, exits: np.ndarray) -> np.ndarray:
        """The alarms of one run over consecutive steps (``exits`` 1-D, in time order),
        continuing from this state (a recorded log read in chunks): :meth:`update` step by step."""
        exits = np.asarray(exits, dtype=bool)
        if self.n == 1:
            return exits.copy()
        return np.fromiter((self.update(e[None])[0] for e in exits), dtype=bool, count=exits.size)

    def update(self, exits: np.ndarray) -> np.ndarray:
        """The alarms (bool, per run) after a step whose exits of ``R`` are ``exits``."""
        if self.n == 1:
            return np.asarray(exits, dtype=bool)
        self.count -= self.buffer[self.at]
        self.buffer[self.at] = exits
        self.count += self.buffer[self.at]
        self.at = (self.at + 1) % self.n
        return self.count >= self.m
