"""The resident memory of ``fdsim reproduce`` phase by phase (a benchmark, not a test).

Runs ``fdsim reproduce`` in this process into a fresh folder and appends to every
line of its per-phase log the resident set (``VmRSS``) and its peak so far
(``VmHWM``) from ``/proc/self/status`` (Linux), so that a peak can be placed in its
phase.  With ``--trim`` the C allocator returns the memory freed so far to the
system (``malloc_trim(0)``, glibc) before each line: how much of the resident set
is memory freed but kept.  With ``--tracemalloc`` the peak of Python's own
allocations (numpy's arrays included) is printed at the end, beside the peak resident
set (slower: every allocation is traced).  With ``--top N`` as well, every line
of the log is followed by the ``N`` allocation sites that hold the most traced
memory at that moment, each with its last frames: what a phase keeps alive.

    python benchmarks/bench_memory.py [--scenarios manipulator,vehicle] [--trim] [--tracemalloc [--top N]]
"""
from __future__ import annotations

import argparse
import ctypes
import sys
import tempfile
import tracemalloc
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import fdsim.report.reproduce as rp  # noqa: E402
from fdsim.cli.main import main as fdsim_main  # noqa: E402


def status() -> str:
    """``VmRSS`` and ``VmHWM`` of this process, in MB."""
    got = {}
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(("VmRSS", "VmHWM")):
                got[line.split(":")[0]] = int(line.split()[1]) // 1024
    return f"RSS {got.get('VmRSS')} MB, peak {got.get('VmHWM')} MB"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", default=None, help="as fdsim reproduce --scenarios (default: every shipped one)")
    ap.add_argument("--trim", action="store_true", help="malloc_trim(0) before each line of the log")
    ap.add_argument("--tracemalloc", action="store_true", help="print the peak of the traced Python allocations")
    ap.add_argument("--top", type=int, default=0,
                    help="with --tracemalloc: after each line, the N sites holding the most traced memory")
    a = ap.parse_args(argv)
    if a.top and not a.tracemalloc:
        ap.error("--top needs --tracemalloc")
    if a.tracemalloc:
        tracemalloc.start(8 if a.top else 1)
    trim = ctypes.CDLL("libc.so.6").malloc_trim if a.trim else None
    log = rp.log

    def logged(msg, t0=None):
        if trim is not None:
            trim(0)
        log(f"{msg}   [{status()}]", t0)
        if a.top:
            cur = tracemalloc.get_traced_memory()[0]
            print(f"    traced now {cur / 1e6:.0f} MB; the {a.top} largest sites:")
            for st in tracemalloc.take_snapshot().statistics("traceback")[:a.top]:
                frames = [f"{Path(fr.filename).name}:{fr.lineno}" for fr in st.traceback[-4:]]
                print(f"    {st.size / 1e6:7.1f} MB in {st.count:6d} blocks  {' < '.join(reversed(frames))}")

    rp.log = logged
    with tempfile.TemporaryDirectory() as tmp:
        args = ["reproduce", "--out", tmp] + (["--scenarios", a.scenarios] if a.scenarios else [])
        rc = fdsim_main(args)
    if a.tracemalloc:
        print(f"traced Python allocations: peak {tracemalloc.get_traced_memory()[1] / 1e6:.0f} MB; {status()}")
    return rc


if __name__ == "__main__":
    sys.exit(main())
