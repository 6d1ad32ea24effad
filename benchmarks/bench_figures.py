"""What the figures of ``fdsim reproduce`` cost to render (a benchmark, not a test).

Runs a small ``fdsim reproduce`` of one scenario (default the manipulator, 2000
runs) and keeps every figure it draws, as the figure workers receive it
(pickled).  Then, in this process and after one warm-up pass, renders each of
them ``--repeat`` times by :func:`fdsim.report.figures.save_figure` (one layout,
the 300-dpi PNG and the PDF with embedded fonts) and prints the median seconds
per figure and their sum: the CPU time the figure workers spend per scenario,
whatever the number of runs.

``--compare`` renders every pass twice, in turns whose order alternates: as
``save_figure`` does, and with matplotlib's own text handling
(:func:`fdsim.report.text_cost.lean_text` replaced by a context that does
nothing).  Each pass starts with an empty parse cache, as a fresh figure worker
does; the PNG files of both must be the same bytes.  It also prints the mathtext
parses of a pass against the requests, and the bytes of the PDF files.

    python benchmarks/bench_figures.py [--scenario manipulator] [--runs 2000] [--repeat 3] [--compare]
"""
from __future__ import annotations

import argparse
import contextlib
import pickle
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from matplotlib import mathtext  # noqa: E402

from fdsim.report import figure_files, figures, text_cost  # noqa: E402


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
    ap.add_argument("--compare", action="store_true",
                    help="also render with matplotlib's own text handling, in alternating turns")
    a = ap.parse_args(argv)
    modes = ["lean", "own"] if a.compare else ["lean"]
    lean = figure_files.lean_text
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        kept = collect(a.scenario, a.runs, work)
        for name, data in kept.items():                    # warm: fonts, caches, first imports
            figures.save_figure(pickle.loads(data), work / "warm", name)
        times = {m: {name: [] for name in kept} for m in modes}
        cpu = {m: [] for m in modes}                       # CPU seconds of each whole pass
        # Mathtext requests and parses of a pass: fdsim's shared cache, or matplotlib's own
        # (an lru_cache, which lean_text replaces only while it is open).
        own_parse = mathtext.MathTextParser._parse_cached
        parses: dict = {}
        try:
            for rep in range(a.repeat):
                for mode in (modes if rep % 2 == 0 else modes[::-1]):
                    figure_files.lean_text = lean if mode == "lean" else contextlib.nullcontext
                    parse_cache = text_cost._shared_parse if mode == "lean" else own_parse
                    parse_cache.cache_clear()
                    c0 = time.process_time()
                    for name, data in kept.items():
                        fig = pickle.loads(data)
                        t0 = time.perf_counter()
                        figures.save_figure(fig, work / mode, name)
                        times[mode][name].append(time.perf_counter() - t0)
                    cpu[mode].append(time.process_time() - c0)
                    info = parse_cache.cache_info()
                    parses[mode] = (info.hits + info.misses, info.misses)
        finally:
            figure_files.lean_text = lean
        pdf_bytes = {m: sum((work / m / f"{n}.pdf").stat().st_size for n in kept) for m in modes}
        if a.compare:
            same = all((work / "lean" / f"{n}.png").read_bytes() == (work / "own" / f"{n}.png").read_bytes()
                       for n in kept)
    print(f"{len(kept)} figures of {a.scenario}, PNG at {figures.DPI} dpi and PDF, median of {a.repeat}"
          + (" (save_figure | matplotlib's own text handling):" if a.compare else ":"))
    med = {m: {n: statistics.median(t) for n, t in times[m].items()} for m in modes}
    for name in kept:
        print(f"  {name:<24} " + " | ".join(f"{med[m][name]:5.2f} s" for m in modes))
    total = {m: sum(med[m].values()) for m in modes}
    print(f"  {'all':<24} " + " | ".join(f"{total[m]:5.2f} s" for m in modes)
          + f" ({total['lean'] / len(kept):.2f} s per figure)")
    cpu_med = {m: statistics.median(cpu[m]) for m in modes}
    print(f"  {'CPU seconds of a pass':<24} " + " | ".join(f"{cpu_med[m]:5.2f} s" for m in modes))
    print(f"  {'mathtext parses':<24} " + " | ".join(f"{parses[m][1]} of {parses[m][0]} requests" for m in modes))
    print(f"  {'PDF files, bytes':<24} " + " | ".join(f"{pdf_bytes[m]}" for m in modes))
    if a.compare:
        print(f"ratio save_figure / matplotlib's own: {total['lean'] / total['own']:.2f} (wall), "
              f"{cpu_med['lean'] / cpu_med['own']:.2f} (CPU); PNG files the same bytes: {same}")


if __name__ == "__main__":
    main()
