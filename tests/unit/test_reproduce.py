"""`fdsim reproduce` and `fdsim plot`: every figure file, the report and its links.

One small reproduction (512 runs, power curve 64 runs per point) of both shipped
scenarios, named as shipped, is shared by the module.
"""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

from types import SimpleNamespace  # noqa: E402

import pandas as pd  # noqa: E402
import pytest  # noqa: E402

from fdsim import cli  # noqa: E402
from fdsim.report.markdown import (METHOD_TITLES, broken_links, detection_table, false_alarm_table,  # noqa: E402
                          markdown_links, num)

from fdsim.model.scenario import load_scenario  # noqa: E402
from fdsim.report.reproduce import reproduce_config  # noqa: E402
from fdsim.study.pipeline import run  # noqa: E402

from conftest import SCENARIOS, run_set  # noqa: E402

MANIP, VEH = str(SCENARIOS / "manipulator.toml"), str(SCENARIOS / "vehicle.toml")
FIGURES = ("mdf_actuator", "mdf_sensor", "separation_actuator", "separation_sensor", "fdi",
           "coverage_hybrid", "power")


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    # Shipped names, one of them twice (reproduced once); --strict: at this size no verdict is
    # inconclusive, so the status is still 0 (tests/unit/test_cli_run.py shows the 3).
    rc = cli.main(["reproduce", "--runs", "512", "--power-runs", "64", "--scenarios", "manipulator,vehicle,vehicle",
                   "--strict", "--out", str(out)])
    assert rc == 0
    return out


def test_the_report_names_each_shipped_file_once_and_no_local_path(reproduced):
    report = (reproduced / "REPORT.md").read_text(encoding="utf-8")
    assert "--scenarios manipulator.toml,vehicle.toml`" in report
    assert report.count("\n## vehicle") == 1 and report.count("\n## manipulator") == 1
    # In the order of --scenarios, though the smaller vehicle study ran first.
    assert report.index("\n## manipulator") < report.index("\n## vehicle")
    assert str(reproduced) not in report and str(SCENARIOS) not in report


def test_every_figure_file_exists_and_is_not_empty(reproduced):
    for name in ("manipulator", "vehicle"):
        fig_dir = reproduced / name / "figures"
        for fig in FIGURES:
            png, pdf = fig_dir / f"{fig}.png", fig_dir / f"{fig}.pdf"
            assert png.read_bytes().startswith(b"\x89PNG\r\n\x1a\n") and png.stat().st_size > 10_000, png
            assert pdf.read_bytes().startswith(b"%PDF-") and pdf.stat().st_size > 5_000, pdf


def test_result_files_of_mdf_run_and_comparison(reproduced):
    for name in ("manipulator", "vehicle"):
        d = reproduced / name
        for f in ("mdf.csv", "per_step.csv", "false_alarm.csv", "detection.csv", "power.csv", "summary.json"):
            assert (d / f).stat().st_size > 0, f
        fa = pd.read_csv(d / "false_alarm.csv")
        assert set(fa["disturbance"]) == {"uniform", "vertex", "worst"}
        assert "hybrid" in set(fa["method"])


def test_a_scenario_folder_holds_the_run_files_of_its_configuration(reproduced, tmp_path):
    # One pipeline (tests/unit/test_one_pipeline.py): the study of reproduce's configuration,
    # run and written as `fdsim run` does, gives the run files of reproduce's folder, byte for
    # byte (the provenance aside); power_own_mdf.csv is the report's addition.
    sc = load_scenario(VEH)
    cfg, notes = reproduce_config(sc, runs=512, power_runs=64)
    assert len(notes) == 1 and "--runs (512" in notes[0] and cfg.compare and set(cfg.methods) == {"hybrid", "bounded", "chi2"}
    run(sc, cfg, progress=False).to_files(tmp_path)
    own = run_set(tmp_path)
    rep = run_set(reproduced / "vehicle")
    assert rep.pop("power_own_mdf.csv", None) is not None
    assert {"comparison.csv", "comparison_per_step.csv", "power.csv", "false_alarm.csv"} <= set(own)
    assert set(rep) == set(own) and rep == own


def test_report_exists_and_links_only_to_existing_files(reproduced):
    report = reproduced / "REPORT.md"
    text = report.read_text(encoding="utf-8")
    assert broken_links(report) == []
    links = markdown_links(text)
    for name in ("manipulator", "vehicle"):
        for fig in FIGURES:
            assert f"{name}/figures/{fig}.png" in links
            assert f"{name}/figures/{fig}.pdf" in links
            assert f"{name}/figures/{fig}.txt" in links             # the caption, beside the figure
            assert (reproduced / name / "figures" / f"{fig}.txt").read_text(encoding="utf-8").strip()
    # Every figure written is linked.
    written = {p.relative_to(reproduced).as_posix() for p in reproduced.glob("*/figures/*.*")}
    assert written <= set(links)


def test_link_checker_finds_broken_links(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "ok.png").write_bytes(b"x")
    report = tmp_path / "REPORT.md"
    report.write_text("![ok](a/ok.png) [gone](a/missing.pdf) ![gone too](b/x.png) [web](https://example.org/x) "
                      "[anchor](#section) [dir](a) [ok with anchor](a/ok.png#top)\n", encoding="utf-8")
    assert broken_links(report) == ["a/missing.pdf", "b/x.png", "a"]


def test_report_numbers_come_from_the_results(reproduced):
    text = (reproduced / "REPORT.md").read_text(encoding="utf-8")
    for name, seed in (("manipulator", 20240601), ("vehicle", 20240602)):
        section = text.split(f"## {name}", 1)[1]
        assert "512 Monte Carlo runs" in section and f"seed {seed}" in section and "alpha = 0.05" in section
        fa = pd.read_csv(reproduced / name / "false_alarm.csv")
        for _, r in fa.iterrows():
            assert f"| {r['disturbance']} | {num(r['rate'])} |" in section
        mdf = pd.read_csv(reproduced / name / "mdf.csv")
        for _, r in mdf.iterrows():
            assert f"| {r['fault']} | {r['kind']} | {num(r['mdf'])} |" in section
    # Table 1 beside the manipulator's MDFs, with the computed ratio range.
    mdf = pd.read_csv(reproduced / "manipulator" / "mdf.csv")
    lo, hi = mdf["ratio"].min(), mdf["ratio"].max()
    assert f"computed MDFs are {num(lo, 3)}" in text and f"to {num(hi, 3)}" in text
    assert "not reproducible from the printed data" in text
    assert "Paper claim (Section 6.2)" in text


def _table_after(section: str, heading: str) -> tuple[list[str], list[list[str]]]:
    """Header and body cells of the first Markdown table after ``heading``."""
    assert heading in section, heading
    lines = section.split(heading, 1)[1].splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith("|"))
    rows = []
    for ln in lines[start:]:
        if not ln.startswith("|"):
            break
        rows.append([c.strip() for c in ln.strip().strip("|").split("|")])
    header, sep, body = rows[0], rows[1], rows[2:]
    assert all(set(c) <= set("-:") for c in sep)
    assert body and all(len(r) == len(header) for r in body)
    return header, body


def _column(header: list[str], prefix: str) -> int:
    (i,) = [i for i, h in enumerate(header) if h.startswith(prefix)]
    return i


def _false_alarm_verdicts(section: str) -> dict:
    header, body = _table_after(section, "### False alarms")
    m, d, v = _column(header, "method"), _column(header, "disturbance"), _column(header, "rate <= alpha")
    method_of = {title: name for name, title in METHOD_TITLES.items()}
    return {(method_of.get(r[m], r[m]), r[d]): r[v] for r in body}


def _detection_verdicts(section: str) -> dict:
    header, body = _table_after(section, "### Detection")
    f, d, v = _column(header, "fault"), _column(header, "disturbance"), _column(header, "miss <= alpha")
    return {(r[f], r[d]): r[v] for r in body}


def _expected_fa(row) -> str:
    if bool(row["guaranteed"]):
        return {"holds": "**holds**", "violated": "**VIOLATED**"}.get(row["verdict"], "**inconclusive**")
    where = {"holds": "below alpha", "inconclusive": "CI contains alpha", "violated": "above alpha"}
    return f"{where[row['verdict']]} (finding)"


def _expected_miss(value) -> str:
    if pd.isna(value):
        return "-"
    return {"holds": "**holds**", "violated": "**VIOLATED**"}.get(value, "**inconclusive**")


def _rule(row) -> str:
    """The verdict rule, recomputed from the interval in the file."""
    return ("holds" if row["ci_high"] <= row["alpha"] else
            "violated" if row["ci_low"] > row["alpha"] else "inconclusive")


def test_verdict_columns(reproduced):
    """Every verdict cell of the false-alarm and detection tables is the verdict
    of false_alarm.csv / detection.csv of the same run, and those verdicts follow
    from the intervals in the same files."""
    text = (reproduced / "REPORT.md").read_text(encoding="utf-8")
    for name in ("manipulator", "vehicle"):
        section = text.split(f"\n## {name}\n", 1)[1].split("\n## ", 1)[0]
        fa = pd.read_csv(reproduced / name / "false_alarm.csv")
        cells = _false_alarm_verdicts(section)
        assert set(cells) == set(zip(fa["method"], fa["disturbance"]))
        for _, r in fa.iterrows():
            # The file's verdicts against its own numbers.
            assert bool(r["guaranteed"]) == (r["method"] == "hybrid")
            pooled = {"ci_low": r["pooled_ci_low"], "ci_high": r["pooled_ci_high"], "alpha": r["alpha"]}
            if r["headline"] == "pooled":
                assert r["verdict"] == _rule(r) == _rule(pooled) and r["rate"] == r["pooled_rate"]
            else:   # the worst vertex (the headline) decides; the pooled average is below its upper end
                assert r["disturbance"] == "worst" and r["ci_high"] >= r["pooled_ci_low"]
                assert r["verdict"] == _rule(r)
            assert cells[(r["method"], r["disturbance"])] == _expected_fa(r), (name, r.to_dict())
        det = pd.read_csv(reproduced / name / "detection.csv")
        hyb = det[det["method"] == "hybrid"]
        cells = _detection_verdicts(section)
        assert set(cells) == set(zip(hyb["fault"], hyb["disturbance"]))
        for _, r in hyb.iterrows():
            if not pd.isna(r["verdict"]):
                assert r["verdict"] == _rule(r)
            assert cells[(r["fault"], r["disturbance"])] == _expected_miss(r["verdict"]), (name, r.to_dict())
        # Only the hybrid method is judged on misses.
        assert det.loc[det["method"] != "hybrid", "verdict"].isna().all()


def test_violated_verdicts_reach_the_tables(reproduced):
    """Negative control for the comparison above, where every hybrid verdict holds:
    results with a failed guarantee print VIOLATED in exactly those cells."""
    d = reproduced / "vehicle"
    fa = pd.read_csv(d / "false_alarm.csv")
    det = pd.read_csv(d / "detection.csv")
    bad_fa = fa.index[(fa["method"] == "hybrid") & (fa["disturbance"] == "worst")]
    bad_det = det.index[(det["method"] == "hybrid") & (det["fault"] == "s1") & (det["disturbance"] == "vertex")]
    assert len(bad_fa) == 1 and len(bad_det) == 1
    fa.loc[bad_fa, "verdict"] = "violated"
    det.loc[bad_det, "verdict"] = "violated"
    und = det.index[(det["method"] == "hybrid") & (det["fault"] == "f1") & (det["disturbance"] == "uniform")]
    det.loc[und, "verdict"] = "inconclusive"
    study = SimpleNamespace(false_alarm=fa, detection=det, alpha=0.05,
                            options=SimpleNamespace(steps=60, level=0.99))
    section = "\n\n".join(["### False alarms", false_alarm_table(study), "### Detection", detection_table(study)])
    verdicts = _false_alarm_verdicts(section)
    assert [k for k, v in verdicts.items() if "VIOLATED" in v] == [("hybrid", "worst")]
    assert verdicts[("hybrid", "uniform")] == "**holds**"
    misses = _detection_verdicts(section)
    assert [k for k, v in misses.items() if "VIOLATED" in v] == [("s1", "vertex")]
    assert misses[("s1", "uniform")] == "**holds**"
    assert misses[("f1", "uniform")].startswith("**inconclusive**")


def test_plot_computes_what_is_missing_then_reads_it(tmp_path, capsys):
    rc = cli.main(["plot", VEH, "--out", str(tmp_path), "--runs", "256"])
    err = capsys.readouterr().err
    assert rc == 0, err
    assert "running the Monte Carlo study" in err
    for f in ("mdf.csv", "per_step.csv", "power.csv", "summary.json"):
        assert (tmp_path / "vehicle" / f).is_file()
    for fig in FIGURES:
        assert (tmp_path / "vehicle" / "figures" / f"{fig}.png").stat().st_size > 0
    from fdsim.cli.plot import check_mdf_file, read_study_tables
    from fdsim.analysis.core import analyse

    sc = load_scenario(VEH)
    an = analyse(sc.model, sc.alpha, sc.confidence_set, sc.mrpi_rtol, sc.mdf_method)
    check_mdf_file(tmp_path / "vehicle" / "mdf.csv", an)
    tables = read_study_tables(tmp_path / "vehicle")
    assert tables["summary"]["runs"] == 256 and len(tables["per_step"]) > 0


def test_plot_stops_on_out_of_date_results(tmp_path, capsys):
    d = tmp_path / "vehicle"
    d.mkdir()
    pd.DataFrame({"fault": ["f1", "f2", "s1", "s2"], "mdf": [1.0, 1.0, 1.0, 1.0]}).to_csv(d / "mdf.csv", index=False)
    rc = cli.main(["plot", VEH, "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and "out of date" in err and "Traceback" not in err
    assert not (d / "figures").exists()


@pytest.mark.parametrize("args, message", [
    (["reproduce", "--runs", "0"], "--runs must be an integer >= 1"),
    (["reproduce", "--scenarios", "no/such.toml"], "cannot read scenario"),
    (["reproduce", "--scale", "-1"], "--scale must be finite and >= 0"),
    (["plot", VEH, "--disturbance", "gauss"], "--disturbance must be one of"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, args, message):
    rc = cli.main([*args, "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.startswith("fdsim: error: ") and message in err and err.count("\n") == 1
    assert not (tmp_path / "REPORT.md").exists()


def test_a_small_reproduction_runs_a_small_mission_study(reproduced):
    # 512 runs per configuration: the mission figure uses at most the study's runs per
    # window and twice as many Gaussian paths (1024), not the default sizes.
    from fdsim.report.mission import MISSION_RUNS, MISSION_SAMPLES

    text = (reproduced / "REPORT.md").read_text(encoding="utf-8")
    want = f"{min(MISSION_RUNS, 512)} runs per disturbance"
    assert text.count(want) == 2, want
    assert text.count("the Gaussian bound from 1024 fresh Gaussian paths") == 2
    assert MISSION_SAMPLES > 1024                   # so the line above shows the scaling, not the default


def test_the_smallest_study_runs_first(tmp_path, monkeypatch):
    import fdsim.report.reproduce as rp
    from fdsim.errors import Interrupted

    calls = []

    def fake(sc, out_base, **kwargs):
        calls.append(sc.name)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return object()

    monkeypatch.setattr(rp, "reproduce_scenario", fake)
    with pytest.raises(Interrupted, match="completed scenarios: vehicle; REPORT.md was not written"):
        rp.reproduce("manipulator,vehicle", tmp_path / "out", progress=False)
    assert calls == ["vehicle", "manipulator"]
    assert not (tmp_path / "out" / "REPORT.md").exists()
    sizes = {n: rp.study_size(sc, rp.reproduce_config(sc)[0])
             for n, sc in ((n, load_scenario(SCENARIOS / f"{n}.toml")) for n in ("vehicle", "manipulator"))}
    # 20000 runs x 60 steps x 5 configurations x 3 models against 20000 x 300 x 7 x 3
    assert sizes == {"vehicle": 20000 * 60 * 5 * 3, "manipulator": 20000 * 300 * 7 * 3}


def test_the_conservatism_table_is_that_of_the_confidence_sets_analysed_directly(reproduced):
    # The calibrated set is analysed before the study, while the first figures render: the
    # report's table is the one of the sets analysed here.
    from fdsim.analysis.core import analyse_scenario
    from fdsim.report.discussion import confidence_options

    report = (reproduced / "REPORT.md").read_text(encoding="utf-8")
    sc = load_scenario(SCENARIOS / "manipulator.toml")
    options = confidence_options(sc, analyse_scenario(sc))
    cal = next(o for o in options if o.name == "calibrated")
    row = next(line for line in report.splitlines() if line.startswith("| `calibrated` |")
               and report.index(line) > report.index("\n## manipulator"))
    assert f"| {cal.min_coverage:.4f} |" in row and f"| {cal.probability:.4f} |" in row
