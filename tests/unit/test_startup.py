"""Start-up: the commands a user runs while tuning a scenario load only what
they use.  Each check runs a fresh interpreter and reads ``sys.modules`` at
exit, so a module imported on the way (by any path) is seen.  The times
themselves are measured by ``benchmarks/bench_cli.py``, not here."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from fdsim.study.io import records_csv

HEAVY = ("pandas", "matplotlib", "dask", "distributed", "numba", "scipy.stats", "scipy.optimize", "pyarrow")

#: Runs ``code`` and prints the heavy modules loaded by then (as a JSON list).
PROBE = """
import atexit, json, sys
heavy = {heavy!r}
def report():
    print("LOADED=" + json.dumps(sorted(m for m in heavy if m in sys.modules)), file=sys.__stderr__)
atexit.register(report)
{code}
"""


def loaded(code: str, tmp_path) -> list[str]:
    p = subprocess.run([sys.executable, "-c", PROBE.format(heavy=HEAVY, code=code)], capture_output=True,
                       text=True, timeout=120, cwd=tmp_path)
    line = [s for s in p.stderr.splitlines() if s.startswith("LOADED=")]
    assert line, p.stderr
    return json.loads(line[-1][len("LOADED="):])


def cli(*argv: str) -> str:
    return f"import sys\nsys.argv = ['fdsim', *{list(argv)!r}]\nfrom fdsim.cli import console\nconsole()"


def test_import_fdsim_loads_no_heavy_module(tmp_path):
    assert loaded("import fdsim", tmp_path) == []


@pytest.mark.parametrize("argv", [("--version",), ("--help",), ("run", "--help"), ("mdf", "--help"),
                                  ("reproduce", "--help"), ("plot", "--help"), ("design", "--help"),
                                  ("detect", "--help"), ("simulate", "--help")])
def test_version_and_help_load_no_heavy_module(argv, tmp_path):
    assert loaded(cli(*argv), tmp_path) == []


def test_a_bad_scenario_fails_before_any_heavy_module_loads(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[model]\nA = 1\n", encoding="utf-8")
    assert loaded(cli("mdf", str(bad)), tmp_path) == []


def test_mdf_loads_neither_pandas_nor_the_plotting_stack(tmp_path):
    # It writes mdf.csv and prints the table: the analysis needs scipy.linalg and
    # scipy.special, and its LPs go to HiGHS directly (fdsim.sets.lp); scipy.optimize
    # would take about 0.15 s more to import.
    got = loaded(cli("mdf", "vehicle", "--out", str(tmp_path / "out")), tmp_path)
    assert got == []
    assert (tmp_path / "out" / "vehicle" / "mdf.csv").is_file()


def test_detect_on_a_log_loads_no_scipy_stats(tmp_path):
    # The detector on recorded data needs pandas, numba and (for the figure)
    # matplotlib; scipy.stats would add about 20 MB to its peak memory.
    code = ("import fdsim\nsc = fdsim.load_scenario('vehicle')\n"
            "fdsim.simulate_log(sc, steps=300, seed=1).to_csv('log.csv', index=False)\n") + \
        cli("detect", "vehicle", "log.csv", "--out", "out")
    got = loaded(code, tmp_path)
    assert "scipy.stats" not in got and "pandas" in got
    assert (tmp_path / "out" / "vehicle" / "detect" / "detections.csv").is_file()


def test_a_mission_radius_loads_no_scipy_stats(tmp_path):
    # The mission's order-statistic bound needs one binomial quantile
    # (fdsim.stats.binomial_quantile); scipy.stats would add about 40 MB to the
    # peak memory of fdsim reproduce.
    code = ("import fdsim\nm = fdsim.mission(fdsim.load_scenario('vehicle'), T=20, beta=0.05, samples=400, seed=1)\n"
            "open('radius.txt', 'w').write(repr(m.radius('horizon')))\n")
    got = loaded(code, tmp_path)
    assert "scipy.stats" not in got and "pandas" in got
    # The probe reports the modules even if the code failed: the horizon radius was computed.
    assert float((tmp_path / "radius.txt").read_text()) > 0


def test_the_probe_sees_a_heavy_import(tmp_path):
    # Negative control: the probe reports what was loaded.
    assert "pandas" in loaded("import pandas", tmp_path)


RECORDS = [
    {"fault": "f1", "kind": "actuator", "index": 1, "mdf": 0.123456789012345, "method": "facets", "ok": True,
     "note": "a, b", "reference": None, "ratio": float("nan"), "big": 1.5e12, "tiny": 3e-17, "neg": -0.0,
     "inf": float("inf"), "np": np.float64(2.0) / 3, "whole": 3.0},
    {"fault": "s\"2", "kind": "sensor", "index": 2, "mdf": float("inf"), "method": "lp", "ok": False,
     "note": "line", "reference": 0.5, "ratio": 2.0, "big": 7.0, "tiny": 1.0, "neg": -1.25,
     "inf": -float("inf"), "np": np.float64(1e-300), "whole": 4.0},
]


def test_records_csv_is_what_pandas_writes():
    # The mdf.csv writer without pandas: byte-identical to the DataFrame path of write_csv.
    expected = pd.DataFrame(RECORDS).to_csv(index=False, float_format="%.10g", lineterminator="\n")
    assert records_csv(RECORDS) == expected


def test_records_csv_differs_when_a_value_does():
    # Negative control: the comparison above can fail.
    changed = [dict(RECORDS[0], mdf=0.1234567891), RECORDS[1]]
    assert records_csv(changed) != pd.DataFrame(RECORDS).to_csv(index=False, float_format="%.10g",
                                                                 lineterminator="\n")


def test_mdf_csv_reads_back_as_the_analysis(tmp_path):
    import fdsim
    from fdsim.analysis.core import analyse_scenario
    from fdsim.report.tables import mdf_frame, mdf_rows, write_mdf

    sc = fdsim.load_scenario("vehicle")
    an = analyse_scenario(sc)
    rows = write_mdf(sc, an, tmp_path)
    text = (tmp_path / "mdf.csv").read_text(encoding="utf-8")
    assert text == mdf_frame(mdf_rows(sc, an)).to_csv(index=False, float_format="%.10g", lineterminator="\n")
    back = pd.read_csv(tmp_path / "mdf.csv")
    assert np.allclose(back["mdf"], [r["mdf"] for r in rows], rtol=1e-9)


def test_a_figure_worker_loads_matplotlib_alone(tmp_path, vehicle_analysis):
    # What a worker of fdsim.report.figure_files.FigureWriter runs: its task by name,
    # on a pickled figure.  Neither pandas, scipy nor the figure code is loaded.
    import pickle

    from fdsim.report import figure_files
    from fdsim.report.figures import figure_mdf

    fig, _ = figure_mdf("vehicle", vehicle_analysis, "actuator")
    (tmp_path / "fig.pickle").write_bytes(pickle.dumps(fig))
    task = figure_files.FigureWriter._TASK
    assert (task.__module__, task.__name__) == ("fdsim.report.figure_files", "_render_pickled")
    code = ("import json, sys\nfrom fdsim.report.figure_files import _render_pickled\n"
            "_render_pickled(open('fig.pickle', 'rb').read(), 'out', 'mdf', ('png', 'pdf'))\n"
            "json.dump(sorted(m for m in sys.modules if m.startswith(('scipy', 'fdsim.'))), open('mods.json', 'w'))")
    assert loaded(code, tmp_path) == ["matplotlib"]
    assert (tmp_path / "out" / "mdf.png").stat().st_size > 10_000
    mods = json.loads((tmp_path / "mods.json").read_text())
    assert "fdsim.report.figure_files" in mods
    assert not [m for m in mods if m.startswith("scipy") or m == "fdsim.report.figures"], mods
