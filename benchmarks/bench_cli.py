"""Wall time of the commands a user runs most (a benchmark, not a test).

Prints the median over ``--repeat`` runs (each a fresh interpreter, as the
user starts it) of

* ``fdsim --version``, ``fdsim --help``, ``fdsim run --help``;
* a one-line bad-input error (a scenario file with an unknown table);
* ``fdsim mdf vehicle`` (the analysis and ``mdf.csv``);

and, with ``--reproduce``, one ``fdsim reproduce`` into a fresh folder: its
wall time, its user + system CPU time over the wall time (how well it uses
the cores) and its peak resident memory: that of its largest process, read
from the child's ``rusage``, and (on Linux) that of the whole process tree,
the command and its figure workers together, sampled every 0.2 s.  With
``--cold`` it runs with an empty numba cache of its own, so that every kernel
is compiled, as on a fresh clone.
The commands run in the order given, repeated in turns (version, help, ...,
version, help, ...), so that a load on the machine weighs on all alike.

    python benchmarks/bench_cli.py                 # start-up only, 5 repeats
    python benchmarks/bench_cli.py --reproduce     # and one reproduce
    python benchmarks/bench_cli.py --reproduce --cold
    python benchmarks/bench_cli.py --json
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: Targets of the start-up (seconds, median).
TARGETS = {"--version": 0.25, "--help": 0.25, "run --help": 0.25, "bad input": 0.4, "mdf vehicle": 0.6}


def _timed(argv: list[str], cwd: Path, tree: dict | None = None,
           env: dict | None = None) -> tuple[float, int, float, float]:
    """Wall seconds, exit status, user + system CPU seconds and peak RSS (MB, the largest
    process) of one child; with ``tree``, ``tree["peak_mb"]`` is set to the peak of the
    child and all its descendants together."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.Popen(argv, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env or _env())
    if tree is not None:
        done = threading.Event()
        sampler = threading.Thread(target=_sample_tree, args=(p.pid, done, tree), daemon=True)
        sampler.start()
    p.communicate()
    wall = time.perf_counter() - t0
    if tree is not None:
        done.set()
        sampler.join()
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, p.returncode, cpu, after.ru_maxrss / 1024.0


def _rss_kb(pid: int) -> int:
    try:
        with open(f"/proc/{pid}/status", encoding="ascii") as f:
            return next((int(line.split()[1]) for line in f if line.startswith("VmRSS:")), 0)
    except OSError:
        return 0


def _descendants(pid: int) -> list[int]:
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        try:
            with open(f"/proc/{p}/task/{p}/children", encoding="ascii") as f:
                kids = [int(x) for x in f.read().split()]
        except OSError:
            kids = []
        out += kids
        todo += kids
    return out


def _sample_tree(pid: int, done: threading.Event, tree: dict) -> None:
    """The peak of the summed resident memory of ``pid`` and its descendants (Linux ``/proc``)."""
    if not os.path.exists(f"/proc/{pid}"):
        tree["peak_mb"] = None
        return
    peak = 0
    while not done.wait(0.2):
        peak = max(peak, sum(_rss_kb(p) for p in (pid, *_descendants(pid))))
    tree["peak_mb"] = peak / 1024.0 if peak else None


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    env.setdefault("MPLBACKEND", "Agg")
    return env


def startup(repeat: int, work: Path) -> dict:
    """The median wall time of each start-up command over ``repeat`` turns."""
    bad = work / "bad.toml"
    bad.write_text("[model]\nA = 1\n", encoding="utf-8")
    fd = [sys.executable, "-m", "fdsim"]
    commands = {
        "--version": fd + ["--version"],
        "--help": fd + ["--help"],
        "run --help": fd + ["run", "--help"],
        "bad input": fd + ["mdf", str(bad)],
        "mdf vehicle": fd + ["mdf", "vehicle", "--out", str(work / "out")],
    }
    expected = {"bad input": 2}
    times: dict[str, list[float]] = {k: [] for k in commands}
    _timed(fd + ["--version"], work)                     # warm the file cache once
    for _ in range(repeat):
        for name, argv in commands.items():
            wall, code, _, _ = _timed(argv, work)
            if code != expected.get(name, 0):
                raise SystemExit(f"{name}: exit status {code}, expected {expected.get(name, 0)}")
            times[name].append(wall)
    return {name: {"median_s": statistics.median(t), "min_s": min(t), "max_s": max(t),
                   "target_s": TARGETS[name], "runs": len(t)} for name, t in times.items()}


def reproduce(work: Path, extra: list[str], cold: bool = False) -> dict:
    """One ``fdsim reproduce`` into a fresh folder under ``work``: wall, CPU/wall and peak RSS.
    ``cold``: with an empty numba cache of its own (``NUMBA_CACHE_DIR``), so that every
    compiled kernel is compiled again, as on a fresh clone."""
    out = work / "reproduce"
    tree: dict = {}
    env = _env()
    if cold:
        env["NUMBA_CACHE_DIR"] = str(work / "numba-cache")
    wall, code, cpu, rss = _timed([sys.executable, "-m", "fdsim", "reproduce", "--out", str(out), *extra], work,
                                  tree, env)
    if code not in (0, 3):
        raise SystemExit(f"fdsim reproduce: exit status {code}")
    return {"wall_s": wall, "cpu_s": cpu, "cpu_over_wall": cpu / wall, "peak_rss_mb": rss,
            "tree_peak_rss_mb": tree.get("peak_mb"),
            "targets": {"wall_s": 45.0, "cpu_over_wall": 1.6, "peak_rss_mb": 350.0}, "options": extra,
            "numba_cache": "cold" if cold else "as found"}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5, help="turns of the start-up commands (default 5)")
    ap.add_argument("--reproduce", action="store_true", help="also time one fdsim reproduce")
    ap.add_argument("--reproduce-args", default="", help="extra options of fdsim reproduce, e.g. '--runs 2000'")
    ap.add_argument("--cold", action="store_true",
                    help="reproduce with an empty numba cache of its own (every kernel compiled, as on a fresh clone)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        res = {"cores": os.cpu_count(), "startup": startup(args.repeat, work)}
        if args.reproduce:
            res["reproduce"] = reproduce(work, args.reproduce_args.split(), args.cold)
    if args.json:
        print(json.dumps(res, indent=2))
        return 0
    print(f"start-up, median of {args.repeat} fresh interpreters ({res['cores']} cores):")
    for name, r in res["startup"].items():
        flag = "ok" if r["median_s"] <= r["target_s"] else "over"
        print(f"  fdsim {name:<12} {r['median_s']:6.3f} s  (min {r['min_s']:.3f}, max {r['max_s']:.3f}; "
              f"target <= {r['target_s']:.2f} s: {flag})")
    if "reproduce" in res:
        r = res["reproduce"]
        print(f"fdsim reproduce {' '.join(r['options'])} (numba cache {r['numba_cache']}): {r['wall_s']:.1f} s wall, (user + sys) / wall = "
              f"{r['cpu_over_wall']:.2f}, peak RSS {r['peak_rss_mb']:.0f} MB (its largest process), "
              + (f"{r['tree_peak_rss_mb']:.0f} MB (with its figure workers) " if r["tree_peak_rss_mb"] else "")
              + "(targets: <= 45 s, >= 1.6, <= 350 MB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
