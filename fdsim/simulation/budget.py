"""Memory needed by a simulation, checked before it starts.

A run whose arrays would not fit is refused with the numbers, instead of dying
with a ``MemoryError`` (or being killed) part-way.  The estimate counts the
result tallies (they grow with the horizon ``K``, not with the number of runs:
block seeds are made one at a time) and the working arrays of the blocks in
flight.
"""
from __future__ import annotations

import os

from fdsim.errors import SimulationError

#: Refuse when the estimate exceeds this fraction of the memory available.
MEMORY_FRACTION = 0.8


def available_memory() -> int | None:
    """Bytes of memory available to a new allocation (``MemAvailable`` on Linux),
    or ``None`` when unknown."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def run_memory(*, steps: int, onset: int, n_x: int, n_y: int, p_draws: int, n_labels: int, n_vertices: int,
               n_detectors: int, runs: int, jobs: int, block_runs: int) -> int:
    """Estimated peak bytes of one configuration.

    Tallies: per detector ``alarms`` (K), ``first_alarm`` (K + 1), the two
    post-onset histograms (K - onset + 1 each), the decisions and the vertex
    counts, int64, once per block in flight plus the totals, and about 100
    bytes per step and detector for the per-step table built from them.
    Working arrays per block: the state and draws twice (float64), residuals,
    and per detector three pairs of boolean masks and a few float rows.
    """
    tallies = 8 * (steps + (steps + 1) + 2 * (steps - onset + 1) + n_labels + 2 * n_vertices)
    blocks_in_flight = min(jobs, -(-runs // block_runs)) if runs > 0 else 1
    n = min(runs, block_runs)
    rows = n_x + 1 + p_draws
    work = n * (8 * (2 * rows + 4 * n_y + 2 * n_x) + n_detectors * (6 + 8 * (n_y + 4)))
    table = 100 * steps
    return int(n_detectors * (tallies * (blocks_in_flight + 1) + table) + blocks_in_flight * work)


def check_run_memory(need: int, *, steps: int, runs: int, jobs: int, available: int | None = None) -> None:
    """Raise :class:`SimulationError` when ``need`` bytes would not fit."""
    avail = available_memory() if available is None else available
    if avail is None or need <= MEMORY_FRACTION * avail:
        return
    raise SimulationError(
        f"the run would need about {need / 1e9:.3g} GB of memory ({steps} steps, {runs} runs, {jobs} jobs), "
        f"more than the {MEMORY_FRACTION * avail / 1e9:.3g} GB that can be used ({avail / 1e9:.3g} GB available); "
        f"use fewer --steps or --jobs")
