"""`--runs auto`: rounds of doubling size until every verdict is decided, the
stopping point recomputed from the rounds' own seeds, the same files whatever
`--jobs`, and the exit status of `fdsim run`."""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

import fdsim

from fdsim import cli
from fdsim.analysis.core import analyse_scenario
from fdsim.errors import ScenarioError
from fdsim.methods.registry import hybrid_detector
from fdsim.model.scenario import load_scenario
from fdsim.simulation.engine import config_seed, make_plan, run
from fdsim.stats import Verdict, check_rate
from fdsim.study.core import false_alarm_check, options_from_scenario, run_study
from fdsim.analysis.core import simulation_analysis
from fdsim.model.truth import merge_truth

#: The exact-probability box with negligible bounded noise: P(r_K in R) = 1 - alpha
#: up to 1e-9, so no number of runs decides the false-alarm verdict.
EXACT_BOX = """
name = "exactbox"
[plant]
A = [[0.5, 0.1], [0.0, 0.3]]
C = [[1, 0], [0, 1]]
[observer]
L = [[0.0, 0.0], [0.0, 0.0]]
[bounded]
E_z = [[1.0], [0.0]]
F_z = [[1.0], [0.0]]
W_z = { radius = 1e-9 }
V_z = { radius = 1e-9 }
[gaussian]
E_g = [[1, 0], [0, 1]]
F_g = [[1, 0], [0, 1]]
Q_w = [[0.01, 0], [0, 0.01]]
Q_v = [[0.01, 0.004], [0.004, 0.01]]
[analysis]
alpha = 0.05
confidence_set = "exact-box"
[simulation]
runs = "auto"
max_runs = 40000
steps = 30
seed = 1
onset = 10
disturbance = ["uniform"]
[comparison]
methods = ["hybrid"]
"""


@pytest.fixture(scope="module")
def exact_box(tmp_path_factory):
    path = tmp_path_factory.mktemp("sc") / "exactbox.toml"
    path.write_text(EXACT_BOX, encoding="utf-8")
    return path


def _run(capsys, *args):
    rc = cli.main([str(a) for a in args])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def test_scenario_runs_auto(exact_box):
    sc = load_scenario(exact_box)
    assert sc.simulation.runs == 1000 and sc.simulation.max_runs == 40000
    opts = options_from_scenario(sc)
    assert opts.looks.totals == (1000, 2000, 4000, 8000, 16000, 32000, 40000)
    # An explicit number of runs means that many (as `fdsim run --runs 500`).
    fixed = options_from_scenario(sc, runs=500)
    assert fixed.max_runs is None and fixed.looks.totals == (500,)
    assert options_from_scenario(sc, runs=500, max_runs=4000).looks.totals == (500, 1000, 2000, 4000)


@pytest.mark.parametrize("sim, message", [
    ('runs = "sometimes"', 'simulation.runs must be an integer or "auto", got \'sometimes\''),
    ("runs = 500\nmax_runs = 4000", 'simulation.max_runs needs simulation.runs = "auto", got simulation.runs = 500'),
    ('runs = "auto"\nmax_runs = 0', "simulation.max_runs must be an integer >= 1, got 0"),
])
def test_scenario_runs_errors(tmp_path, sim, message):
    text = EXACT_BOX.replace('runs = "auto"\nmax_runs = 40000', sim)
    p = tmp_path / "bad.toml"
    p.write_text(text, encoding="utf-8")
    with pytest.raises(ScenarioError) as exc:
        load_scenario(p)
    assert message in str(exc.value)


def test_auto_stops_at_the_first_decided_look(exact_box):
    """A true rate a little below alpha (the sensor noise at 0.8 x the design) is
    decided after a few rounds.  The stopping point is recomputed here from the
    rounds' own seeds: undecided at every earlier look, decided at the last."""
    sc = load_scenario(exact_box)
    an = analyse_scenario(sc)
    truth = merge_truth(None, ["Q_v_scale=0.8"], sc.model)
    opts = options_from_scenario(sc, methods=("hybrid",), power=False, truth=truth, jobs=1)
    res = run_study(sc, an, opts)
    row = res.false_alarm.iloc[0]
    looks = opts.looks
    taken = int(row["looks"])
    assert 1 < taken < looks.count, row.to_dict()              # neither the first look nor the cap
    assert int(row["runs"]) == looks.totals[taken - 1]
    assert row["level"] == pytest.approx(1 - 0.01 / looks.count)
    plan = make_plan(truth.model, simulation_analysis(an, truth), steps=opts.steps, onset=opts.onset,
                     disturbance="uniform", init=opts.init)
    det = hybrid_detector(an)
    alarms, done = 0, 0
    for j in range(taken):
        seed = config_seed(opts.seed, "healthy", "uniform") + ([j] if j else [])
        c = run(plan, [det], looks.totals[j] - done, seed, 1, first_run=done)["hybrid"]
        alarms += int(c.alarms[-1])
        done = looks.totals[j]
        chk = check_rate(alarms, done, sc.alpha, looks.look_level)
        if j < taken - 1:
            assert chk.verdict is Verdict.INCONCLUSIVE, (j, chk)
    assert chk.verdict is Verdict.HOLDS and row["verdict"] == "holds"
    assert int(row["alarms"]) == alarms and row["ci_high"] == pytest.approx(chk.ci_high)


def test_auto_reaches_the_cap_and_is_the_same_whatever_the_jobs(exact_box, tmp_path, capsys):
    """At a true rate equal to alpha the verdict stays inconclusive up to the cap:
    exit status 0, or 3 with --strict; the files are byte-identical for 1 and 2
    workers (the 32000-run round spans two blocks)."""
    a, b = tmp_path / "a", tmp_path / "b"
    rc1, out1, err1 = _run(capsys, "run", exact_box, "--jobs", "1", "--strict", "--out", a, "--json")
    rc2, out2, err2 = _run(capsys, "run", exact_box, "--jobs", "2", "--out", b, "--json")
    assert (rc1, rc2) == (3, 0), (err1, err2)
    for name in ("per_step.csv", "false_alarm.csv", "confusion.csv", "summary.json"):
        assert (a / "exactbox" / name).read_bytes() == (b / "exactbox" / name).read_bytes(), name
    fa = pd.read_csv(a / "exactbox" / "false_alarm.csv")
    assert list(fa["runs"]) == [40000] and list(fa["looks"]) == [7] and list(fa["verdict"]) == ["inconclusive"]
    assert fa["ci_low"].iloc[0] <= 0.05 <= fa["ci_high"].iloc[0]
    doc = json.loads(out1)
    assert doc["sampling"]["looks"] == [1000, 2000, 4000, 8000, 16000, 32000, 40000]
    assert doc["sampling"]["look_level"] == pytest.approx(1 - 0.01 / 7)
    assert doc["verdict_counts"] == {"holds": 0, "violated": 0, "inconclusive": 1}


def test_max_runs_caps_auto(exact_box, tmp_path, capsys):
    rc, out, err = _run(capsys, "run", exact_box, "--runs", "auto", "--max-runs", "3000", "--out", tmp_path)
    assert rc == 0, err
    fa = pd.read_csv(tmp_path / "exactbox" / "false_alarm.csv")
    assert list(fa["runs"]) == [3000] and list(fa["looks"]) == [3]
    assert "looks at 1000, 2000, 3000 runs" in out


# ------------------------------------------------------------ exit status, CLI
VEH = "scenarios/vehicle.toml"


def test_fifty_runs_are_inconclusive_not_violated(tmp_path, capsys):
    """The case of the issue: 50 runs cannot show anything."""
    args = ["run", VEH, "--runs", "50", "--methods", "hybrid", "--no-power", "--disturbance", "uniform",
            "--out", tmp_path]
    rc, out, err = _run(capsys, *args)
    assert rc == 0, err
    assert "VIOLATED" not in out and "inconclusive (~104 runs)" in out
    fa = pd.read_csv(tmp_path / "vehicle" / "false_alarm.csv")
    det = pd.read_csv(tmp_path / "vehicle" / "detection.csv")
    assert list(fa["verdict"]) == ["inconclusive"] and (det["verdict"] == "inconclusive").all()
    assert list(fa["runs_to_decide"]) == [104]
    rc, out, err = _run(capsys, *args, "--strict")
    assert rc == 3


def test_help_documents_the_exit_status(capsys):
    with pytest.raises(SystemExit):
        cli.main(["run", "--help"])
    out = capsys.readouterr().out
    assert "exit status:" in out and "--strict" in out and "--runs" in out and "auto" in out
    for code in ("0 ", "1 ", "3 "):
        assert f"\n  {code}" in out


@pytest.mark.parametrize("args, message", [
    (["--runs", "100", "--max-runs", "5000"], "--max-runs needs --runs auto, got --runs 100"),
    (["--max-runs", "5000"], "--max-runs needs --runs auto"),
    (["--runs", "auto", "--max-runs", "0"], "--max-runs must be an integer >= 1, got 0"),
    (["--runs", "often"], '--runs must be an integer or "auto", got \'often\''),
])
def test_run_size_errors(tmp_path, capsys, args, message):
    rc, out, err = _run(capsys, "run", VEH, *args, "--out", tmp_path)
    assert rc == 2 and message in err and "Traceback" not in err


def test_worst_case_samples_until_every_target_vertex_is_used(tmp_path):
    """Under the adversary the guarantee is for every vertex of R_z: with 1262
    target vertices a plain first round (1000 runs) already holds but leaves
    vertices untried.  The elimination's screening round reaches every vertex,
    and its interval for the largest vertex rate (Bonferroni over 20 vertex
    groups and the rounds) stays undecided up to a cap of 20000 runs, which the
    notes say (the rounds halve down from every group's share of the cap to the
    enlarged screening round, so they end on the cap; with 40000 it holds)."""
    rng = np.random.default_rng(0)
    text = (EXACT_BOX.replace("E_z = [[1.0], [0.0]]", f"E_z = {rng.standard_normal((2, 30)).round(3).tolist()}")
            .replace("W_z = { radius = 1e-9 }", "W_z = { radius = 0.001 }")
            .replace('disturbance = ["uniform"]', 'disturbance = ["worst"]')
            .replace('confidence_set = "exact-box"', 'confidence_set = "paper"'))
    p = tmp_path / "many.toml"
    p.write_text(text, encoding="utf-8")
    sc = load_scenario(p)
    an = analyse_scenario(sc)
    opts = options_from_scenario(sc, power=False, jobs=1, max_runs=20000)
    plan = make_plan(sc.model, an, steps=opts.steps, onset=opts.onset, disturbance="worst", init=opts.init)
    assert 1000 < plan.n_vertices <= 2000
    first = run(plan, [hybrid_detector(an)], 1000, config_seed(opts.seed, "healthy", "worst"), 1)["hybrid"]
    assert false_alarm_check(first, plan, sc.alpha, opts.looks.look_level)["verdict"] is Verdict.HOLDS
    assert np.any(first.vertex_runs == 0)
    res = run_study(sc, an, opts)
    row = res.false_alarm.iloc[0]
    wv = res.worst_vertices[0]
    assert wv["vertices_covered"] == plan.n_vertices and wv["groups"] == 20 and row["looks"] >= 2
    assert row["verdict"] == "inconclusive" and row["ci_low"] <= 0.05 < row["ci_high"]
    # It stopped at the cap: nothing dropped, every run of the 20000 spent.
    assert len(wv["survivors"]) == 20 and row["runs"] == 20_000
    assert row["runs_to_decide"] > 20_000 and any("would decide it" in n for n in res.notes)


def test_texts_and_figures_state_the_per_look_level():
    # Under --runs auto every interval is at the per-look level; the texts and the
    # coverage figure say so instead of the nominal level.
    from types import SimpleNamespace as NS

    import matplotlib
    matplotlib.use("Agg")
    import pandas as pd
    from matplotlib import pyplot as plt

    from fdsim.report.figures import plot_healthy_coverage
    from fdsim.report.terminal import render_run_summary
    from fdsim.stats import Looks

    lk = Looks.doubling(1000, 128000, 0.99)
    o = NS(runs=1000, steps=50, seed=1, init="zero", mode="error", level=0.99, looks=lk)
    txt = render_run_summary(scenario="s", opts=o, alpha=0.05, verdicts=pd.DataFrame(
        columns=["check", "method", "disturbance", "fault", "rate", "ci_low", "ci_high", "level", "bound",
                 "verdict"]), out_dir="out", seconds=1.0)
    assert "99.875% Clopper-Pearson per look (99% over 8 looks)" in txt
    per_step = pd.DataFrame({"method": "hybrid", "fault": "none", "disturbance": "uniform", "k": [1, 2],
                             "rate": 0.01, "ci_low": 0.0, "ci_high": 0.02, "level": lk.look_level})
    fig, ax = plt.subplots()
    plot_healthy_coverage(per_step, 0.05, ax)
    assert ax.get_title(loc="left") == "healthy runs (99.875% Clopper-Pearson band)"
    plt.close(fig)


# ------------------------------------------------------------ a cap too low, and a time budget
def _near_alpha(**kw):
    # Sensor noise of twice the variance on the manipulator: the rate sits near alpha.
    return fdsim.validate(fdsim.load_scenario("manipulator"), runs="auto", disturbances=("uniform",),
                          methods=("hybrid",), truth={"Q_v_scale": 2}, power=False, progress=False, **kw)


def test_a_cap_too_low_to_decide_is_said_at_the_first_look():
    res = _near_alpha(max_runs=4000)
    assert res.false_alarm.iloc[0]["verdict"] == "inconclusive"
    note = [n for n in res.notes if "would decide it, more than the cap of 4000" in n]
    assert len(note) == 1 and "--estimator is" in note[0] and "--max-runs auto" in note[0]
    # Negative control: a decided configuration gets no such note.
    ok = fdsim.validate(fdsim.load_scenario("vehicle"), runs="auto", max_runs=4000, disturbances=("uniform",),
                        methods=("hybrid",), power=False, progress=False)
    assert ok.false_alarm.iloc[0]["verdict"] == "holds" and not any("cap of" in n for n in ok.notes)


def test_max_runs_auto_samples_while_the_budget_lasts():
    res = _near_alpha(max_runs="auto", budget=1.0)
    row = res.false_alarm.iloc[0]
    assert res.config.max_runs == 2**30 and res.config.budget == 1.0
    assert any("the time budget of 1 s stopped the sampling" in n for n in res.notes)
    assert 1000 <= row["runs"] < 2**30
    lk = res.config.looks
    assert row["level"] == pytest.approx(lk.look_level) and lk.count == 22     # spent over every possible look


@pytest.mark.parametrize("argv, message", [
    (["--budget", "soon"], "--budget must be a time such as 60s, 2m or 1h, got 'soon'"),
    (["--budget", "0"], "--budget must be in (0, inf], got 0"),
    (["--max-runs", "lots"], "--max-runs must be an integer, got 'lots'"),
])
def test_bad_budget_options_are_one_line(tmp_path, capsys, argv, message):
    from fdsim.cli.main import main

    rc = main(["run", "vehicle", "--runs", "auto", *argv, "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and message in err[0]
