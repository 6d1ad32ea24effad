"""The command line as people expect it: --version, python -m fdsim, shipped
names, --alpha/--confidence-set, --help with every default, plot --runs."""
from __future__ import annotations

import argparse
import json
import subprocess
import sys

import pandas as pd
import pytest

import fdsim
from fdsim.cli import main
from fdsim.cli.main import build_parser


def _run(capsys, *args):
    rc = main(list(args))
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def test_version_and_python_dash_m(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0 and capsys.readouterr().out.strip() == f"fdsim {fdsim.__version__}"
    proc = subprocess.run([sys.executable, "-m", "fdsim", "--version"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and proc.stdout.strip() == f"fdsim {fdsim.__version__}"


def test_mdf_by_shipped_name_with_alpha_and_confidence_set(capsys, tmp_path):
    rc, out, _ = _run(capsys, "mdf", "vehicle", "--out", str(tmp_path))
    assert rc == 0 and out.startswith("scenario vehicle: alpha = 0.05, confidence set = paper")
    base = pd.read_csv(tmp_path / "vehicle" / "mdf.csv")
    rc, out, _ = _run(capsys, "mdf", "vehicle", "--alpha", "0.01", "--confidence-set", "exact-box", "--json",
                      "--out", str(tmp_path / "b"))
    doc = json.loads(out)
    assert rc == 0 and doc["alpha"] == 0.01 and doc["confidence_set"] == "exact-box"
    an = fdsim.analyse(fdsim.load_scenario("vehicle").system, alpha=0.01, confidence_set="exact-box")
    assert [f["mdf"] for f in doc["faults"]] == pytest.approx(list(an.mdf["mdf"]), rel=1e-12)
    assert all(a != b for a, b in zip(base["mdf"], an.mdf["mdf"]))


@pytest.mark.parametrize("args, message", [
    (["mdf", "vehicle", "--alpha", "1.5"], "--alpha must be in (0, 1), got 1.5"),
    (["mdf", "vehicle", "--alpha", "x"], "--alpha must be a number, got 'x'"),
    (["mdf", "lorry"], "cannot read scenario lorry: neither a file nor a shipped scenario (manipulator, vehicle)"),
])
def test_bad_overrides_are_one_line_errors(capsys, tmp_path, args, message):
    rc, out, err = _run(capsys, *args, "--out", str(tmp_path))
    assert rc == 2 and err == f"fdsim: error: {message}\n"


def test_confidence_set_choices_come_from_the_dispatch_dict(capsys):
    from fdsim.analysis.gaussian import CONFIDENCE_SETS

    rc = main(["mdf", "vehicle", "--confidence-set", "nope"])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.splitlines()) == 1 and all(c in err for c in CONFIDENCE_SETS)


def _subparsers(parser):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return action.choices
    return {}


def test_help_shows_every_default_and_every_choice():
    top = build_parser()
    subs = _subparsers(top)
    assert {"mdf", "run", "plot", "reproduce"} <= set(subs)
    bad = []
    for name, p in subs.items():
        for a in p._actions:
            if isinstance(a, (argparse._HelpAction, argparse._StoreTrueAction)) or not a.option_strings:
                if not a.option_strings and a.dest == "scenario" and "shipped" not in (a.help or ""):
                    bad.append(f"{name} {a.dest}: no mention of the shipped names")
                continue
            text = a.help or ""
            if "default" not in text:
                bad.append(f"{name} {a.option_strings[0]}: no default")
            if a.choices and not all(str(c) in (a.metavar or "") + text for c in a.choices):
                bad.append(f"{name} {a.option_strings[0]}: choices not shown")
    assert not bad, "; ".join(bad)


def _files(folder):
    return {p.relative_to(folder): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_plot_never_replaces_a_study(capsys, tmp_path):
    rc, _, _ = _run(capsys, "run", "vehicle", "--runs", "64", "--steps", "30", "--no-power", "--methods",
                    "hybrid,bounded", "--out", str(tmp_path))
    assert rc == 0
    assert main(["mdf", "vehicle", "--out", str(tmp_path)]) == 0
    from fdsim.report.pipeline import ensure_results

    sc = fdsim.load_scenario("vehicle")
    an = fdsim.analyse(sc)
    out = tmp_path / "vehicle"
    capsys.readouterr()
    tables = ensure_results(sc, an, out, runs=64, progress=False)        # the same size: reused
    err = capsys.readouterr().err
    assert tables["summary"]["runs"] == 64 and "using the results" in err and "64 runs" in err
    before = _files(out)
    # Another size: refused, with the command that recomputes; nothing changed.
    rc, _, err = _run(capsys, "plot", "vehicle", "--runs", "96", "--out", str(tmp_path))
    assert rc == 2 and err.count("\n") == 1
    assert "holds a study of 64 runs per configuration, --runs asks for 96" in err
    assert "fdsim run vehicle --runs 96 --out" in err
    assert _files(out) == before
    # An incomplete study (summary.json gone) is refused too, not overwritten.
    (out / "summary.json").unlink()
    before = _files(out)
    rc, _, err = _run(capsys, "plot", "vehicle", "--out", str(tmp_path))
    assert rc == 2 and "incomplete study" in err and "summary.json" in err
    assert _files(out) == before
    # Its negative control (with nothing there, plot computes and writes the study) is
    # test_reproduce.py::test_plot_computes_what_is_missing_then_reads_it.


def test_bounded_power_is_on_its_own_mdf_scale():
    from fdsim.methods.compare import cached_bounded_analysis
    from fdsim.report.pipeline import own_mdf_power

    sc = fdsim.load_scenario("vehicle")
    an = fdsim.analyse(sc)
    power = pd.DataFrame([{"method": m, "disturbance": "uniform", "fault": f, "magnitude_mdf": x, "runs": 400}
                          for m in ("hybrid", "bounded") for f in ("f1", "s2") for x in (0.25, 2.0)])
    own = own_mdf_power(sc, an, power, jobs=1)
    assert set(own["method"]) == {"bounded"} and len(own) == 4
    bnd = {f.label: f.mdf for f in cached_bounded_analysis(sc, sc.comparison.kappa).faults}
    hyb = {f.label: f.mdf for f in an.faults}
    for _, r in own.iterrows():
        assert r["mdf"] == pytest.approx(bnd[r["fault"]]) and r["mdf"] > 2 * hyb[r["fault"]]
        assert r["magnitude"] == pytest.approx(r["magnitude_mdf"] * r["mdf"])
    at2 = own[own["magnitude_mdf"] == 2.0]["rate"]
    at025 = own[own["magnitude_mdf"] == 0.25]["rate"]
    assert (at2 >= 0.95).all() and (at025 < 0.5).all()       # not flat: it rises on its own scale


def test_run_summary_is_verdicts_first_within_40_lines_of_100_columns(capsys, tmp_path):
    rc, out, _ = _run(capsys, "run", "vehicle", "--runs", "200", "--steps", "30", "--methods", "hybrid,bounded,chi2",
                      "--out", str(tmp_path))
    lines = out.rstrip("\n").split("\n")
    assert rc == 0 and len(lines) <= 40 and max(map(len, lines)) <= 100
    assert lines[1].startswith("Verdicts")
    from fdsim.stats import NOT_CLAIMED, VERDICT_WORDS, finding_words

    allowed = (*VERDICT_WORDS, *finding_words(), NOT_CLAIMED, "...")
    body = [ln[2:] for ln in lines[2:] if ln.startswith("  ") and ln.strip()]
    assert all(any(b.startswith(w + " ") for w in allowed) for b in body), body
    rc, out, _ = _run(capsys, "run", "vehicle", "--runs", "200", "--steps", "30", "--methods", "hybrid,bounded,chi2",
                      "--verbose", "--out", str(tmp_path))
    assert len(out.splitlines()) > 40 and "Comparison" in out


def test_many_verdicts_are_folded_to_fit():
    from types import SimpleNamespace as NS

    from fdsim.report.terminal import render_run_summary

    rows = [{"check": "miss <= alpha at the MDF", "method": "hybrid", "disturbance": d, "fault": f"f{i}",
             "rate": 0.0, "ci_low": 0.0, "ci_high": 0.01 * i, "level": 0.99, "bound": 0.05, "verdict": "holds"}
            for d in ("uniform", "vertex", "worst") for i in range(1, 21)]
    rows[5]["verdict"] = "violated"
    o = NS(runs=100, steps=50, seed=1, init="zero", mode="error", level=0.99)
    text = render_run_summary(scenario="s", opts=o, alpha=0.05, verdicts=pd.DataFrame(rows), out_dir="o", seconds=1)
    lines = text.splitlines()
    assert len(lines) <= 40 and max(map(len, lines)) <= 100
    assert sum(ln.strip().startswith("violated") for ln in lines) == 1          # kept on its own line
    assert any("20 faults, highest ci_high 0.2 (f20)" in ln for ln in lines)     # the others folded
