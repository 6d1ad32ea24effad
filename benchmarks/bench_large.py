"""Time and peak memory of ``fdsim mdf`` on random stable systems with n states
and two outputs, for growing n.

Each size runs in its own process (``python -m fdsim mdf``); the peak resident
memory is that process's ``ru_maxrss``.  A size counts as handled when the
command exits 0 with every MDF finite and positive.

    python benchmarks/bench_large.py [--sizes 60,200,400] [--limit 300]

``--limit`` stops growing n once one size takes longer than this many seconds.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def _matrix(X) -> str:
    return "[" + ", ".join("[" + ", ".join(repr(float(v)) for v in row) + "]" for row in np.atleast_2d(X)) + "]"


def scenario(n: int, n_wz: int | None = None, seed: int | None = None) -> str:
    """A scenario file's text: random ``A = A_cl + L C`` with rho(A_cl) = 0.7, n
    states, two outputs, two actuator and two sensor faults, E_z n x n_wz
    (default n x n).  The tests of large systems use the same systems."""
    rng = np.random.default_rng(n if seed is None else seed)
    n_wz = n if n_wz is None else n_wz
    M = rng.standard_normal((n, n))
    A_cl = 0.7 * M / np.max(np.abs(np.linalg.eigvals(M)))
    C = rng.standard_normal((2, n))
    L = 0.5 * rng.standard_normal((n, 2))
    rows = [f'name = "big{n}"', "[plant]", f"A = {_matrix(A_cl + L @ C)}", f"C = {_matrix(C)}",
            f"G = {_matrix(rng.standard_normal((n, 2)))}", f"P = {_matrix(np.eye(2))}",
            "[observer]", f"L = {_matrix(L)}",
            "[bounded]", f"E_z = {_matrix(0.1 * rng.standard_normal((n, n_wz)))}", f"F_z = {_matrix(np.eye(2))}",
            "W_z = { radius = 0.01 }", "V_z = { radius = 0.01 }",
            "[gaussian]", f"E_g = {_matrix(0.1 * np.eye(n))}", f"F_g = {_matrix(np.eye(2))}",
            f"Q_w = {_matrix(0.001 * np.eye(n))}", f"Q_v = {_matrix(0.001 * np.eye(2))}",
            "[analysis]", "alpha = 0.05"]
    return "\n".join(rows) + "\n"


def measure(n: int, work: Path) -> dict:
    path = work / f"big{n}.toml"
    path.write_text(scenario(n), encoding="utf-8")
    cmd = [sys.executable, "-c",
           "import json, resource, sys, time; t = time.perf_counter(); from fdsim.cli.main import main; "
           "rc = main(sys.argv[1:]); "
           "print(json.dumps({'rc': rc, 'seconds': time.perf_counter() - t, "
           "'rss_mb': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}), file=sys.stderr)",
           "mdf", str(path), "--json", "--out", str(work / "out")]
    t0 = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=work,
                         env={**os.environ, "PYTHONPATH": str(REPO)})
    wall = time.perf_counter() - t0
    stats = json.loads(res.stderr.strip().splitlines()[-1])
    ok = res.returncode == 0 and stats["rc"] == 0
    if ok:
        doc = json.loads(res.stdout)
        ok = all(f["mdf"] is not None and f["mdf"] > 0 for f in doc["faults"])
        terms = doc["mrpi"]["terms"]
    else:
        terms = None
    return {"n": n, "ok": ok, "seconds": stats["seconds"], "wall": wall, "rss_mb": stats["rss_mb"],
            "mrpi_terms": terms, "file_mb": path.stat().st_size / 2**20,
            "error": "" if ok else res.stderr.strip().splitlines()[0]}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", default="60,200,400,600")
    p.add_argument("--limit", type=float, default=300.0)
    args = p.parse_args()
    print(f"{'n':>5} {'ok':>3} {'seconds':>8} {'wall':>7} {'peak RSS MB':>12} {'mRPI terms':>10} {'file MB':>8}")
    largest = None
    with tempfile.TemporaryDirectory() as tmp:
        for n in (int(s) for s in args.sizes.split(",")):
            r = measure(n, Path(tmp))
            print(f"{r['n']:>5} {'yes' if r['ok'] else 'no':>3} {r['seconds']:>8.1f} {r['wall']:>7.1f} "
                  f"{r['rss_mb']:>12.0f} {str(r['mrpi_terms']):>10} {r['file_mb']:>8.1f} {r['error']}", flush=True)
            if r["ok"]:
                largest = r
            if not r["ok"] or r["wall"] > args.limit:
                break
    if largest:
        print(f"largest n handled: {largest['n']} in {largest['seconds']:.1f} s (command, after start-up), "
              f"peak RSS {largest['rss_mb']:.0f} MB")


if __name__ == "__main__":
    main()
