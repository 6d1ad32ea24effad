"""What the figures of ``fdsim reproduce`` cost to render (a benchmark, not a test).

Runs a small ``fdsim reproduce`` of one scenario (default the manipulator, 2000
runs) and keeps every figure it draws, as the figure workers receive it
(pickled).  Then, in this process and after one warm-up pass, renders each of
them ``--repeat`` times by :func:`fdsim.report.figures.save_figure` (one layout,
the 300-dpi PNG and the PDF with embedded fonts) and prints the median seconds
per figure and their sum: the CPU time the figure workers spend per scenario,
whatever the number of runs.

    python benchmarks/bench_figures.py [--scenario manipulator] [--runs 2000] [--repeat 3]
"""
from __future__ import annotations

import argparse
import pickle
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fdsim.report import figures  # noqa: E402


def collect(scenario: str, runs: int, work: Path) -> dict[str, bytes]:
    """Every figure of a reproduction of ``scenario``, pickled, by name."""
    from fdsim.report.reproduce import reproduce

    kept: dict[str, bytes] = {}
    save = figures.FigureWriter.save

    def keep(self, fig, out_dir, name, formats=("png", "pdf"), caption=None):
        kept[name] = pickle.dumps(fig)
        return save(self, fig, out_dir, name, formats, caption)

    figures.FigureWriter.save = keep
    try:
        reproduce(scenario, work / "reproduce", runs=runs, power_runs=max(1, runs // 4), progress=False)
    finally:
        figures.FigureWriter.save = save
    return kept


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="manipulator")
    ap.add_argument("--runs", type=int, default=2000)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        kept = collect(a.scenario, a.runs, work)
        out = work / "figures"
        for name, data in kept.items():                    # warm: fonts, caches, first imports
            figures.save_figure(pickle.loads(data), out, name)
        times = {name: [] for name in kept}
        for _ in range(a.repeat):
            for name, data in kept.items():
                fig = pickle.loads(data)
                t0 = time.perf_counter()
                figures.save_figure(fig, out, name)
                times[name].append(time.perf_counter() - t0)
    print(f"{len(kept)} figures of {a.scenario}, PNG at {figures.DPI} dpi and PDF, median of {a.repeat}:")
    for name, t in times.items():
        print(f"  {name:<24} {statistics.median(t):5.2f} s")
    total = sum(statistics.median(t) for t in times.values())
    print(f"  {'all':<24} {total:5.2f} s ({total / len(kept):.2f} s per figure)")


if __name__ == "__main__":
    main()
