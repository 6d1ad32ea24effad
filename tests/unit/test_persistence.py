"""The m-of-n alarm rule: by hand, its radius-free form against the rule itself, the engine
against a loop, a closed-form window quantile, the mission sets and bad input."""
from __future__ import annotations

import itertools
import json

import numpy as np
import pytest
from scipy import optimize, stats

import fdsim
from fdsim.cli import main
from fdsim.errors import ScenarioError
from fdsim.model.config import config_from_kwargs
from fdsim.model.persistence import Persistence
from fdsim.simulation.detectors import SetDetector
from fdsim.simulation.engine import make_plan, simulate_block
from fdsim.simulation.mission import horizon_radius, window_exit_rate

#: A white residual (as in test_mission): r_g,k i.i.d. N(0, 2).
WHITE = dict(A=[[0.0]], C=[[1.0]], L=[[0.0]], G=[[1.0]], P=[[1.0]], E_z=[[1.0]], F_z=[[1.0]], W_z=0.01,
             V_z=0.01, E_g=[[1.0]], F_g=[[1.0]], Q_w=[[1.0]], Q_v=[[1.0]])


def loop_alarms(exits: np.ndarray, m: int, n: int) -> np.ndarray:
    """At least ``m`` exits among the last ``n`` steps (fewer at the start), run by run."""
    T, N = exits.shape
    return np.array([[exits[max(0, k - n + 1): k + 1, r].sum() >= m for r in range(N)] for k in range(T)])


def test_two_of_three_by_hand():
    rule = Persistence.of("2/3")
    e = np.array([1, 0, 1, 0, 0, 1, 1, 0, 0, 0], bool)[:, None]
    assert rule.alarms(e)[:, 0].tolist() == [False, False, True, False, False, False, True, True, False, False]
    # Two consecutive: only the pair at steps 6, 7.
    assert Persistence.of(2).alarms(e)[:, 0].tolist() == [False] * 6 + [True] + [False] * 3
    s = np.array([[1.0], [5.0], [2.0], [4.0], [6.0]])
    # Stretches of 3: (1,5,2) (5,2,4) (2,4,6); their second largest: 2, 4, 4.
    assert rule.window_statistic(s)[0] == 4.0
    assert Persistence.of("3/3").window_statistic(s)[0] == 2.0
    assert Persistence.of("2/9").window_statistic(s)[0] == 5.0        # the window shorter than n
    assert Persistence.of("6/9").window_statistic(s)[0] == -np.inf    # fewer steps than m: never


@pytest.mark.parametrize("m, n", [(1, 1), (2, 2), (3, 3), (2, 3), (3, 5), (1, 4), (4, 6), (2, 30)])
def test_window_statistic_is_the_radius_free_form_of_the_rule(m, n):
    rng = np.random.default_rng(m * 100 + n)
    s = rng.random((23, 300))
    rule = Persistence(m, n)
    stat = rule.window_statistic(s)
    for rho in np.quantile(s, [0.3, 0.6, 0.8, 0.9, 0.97]):
        alarm = rule.alarms(s > rho)
        assert np.array_equal(alarm, loop_alarms(s > rho, m, n))
        assert np.array_equal(alarm.any(axis=0), stat > rho)


@pytest.mark.parametrize("m, n", [(2, 2), (3, 3), (2, 3), (3, 5), (4, 6)])
def test_window_statistic_in_column_chunks_is_the_same(m, n, monkeypatch):
    # The statistic of many runs is taken WINDOW_COLUMNS runs at a time (its memory);
    # with 7 per pass, 300 runs cross 42 chunk edges and give the same values.
    import fdsim.model.persistence as pm

    rng = np.random.default_rng(m * 10 + n)
    s = rng.random((23, 300))
    rule = Persistence(m, n)
    whole = rule.window_statistic(s)
    monkeypatch.setattr(pm, "WINDOW_COLUMNS", 7)
    chunked = rule.window_statistic(s)
    assert chunked.shape == (300,) and np.array_equal(chunked, whole)
    for rho in np.quantile(s, [0.5, 0.9]):
        assert np.array_equal(loop_alarms(s > rho, m, n).any(axis=0), chunked > rho)


def test_engine_alarms_are_the_rule_on_the_recorded_exits():
    sc = fdsim.load_scenario("vehicle")
    an = fdsim.analyse(sc)
    small = fdsim.analyse(sc, gaussian_scale=0.3)           # frequent exits
    dets = [SetDetector.from_sets("m1", small.R, small.faults),
            SetDetector.from_sets("2of3", small.R, small.faults, persistence="2/3"),
            SetDetector.from_sets("3of5", small.R, small.faults, persistence=Persistence(3, 5))]
    plan = make_plan(an.model, an, steps=40, onset=0, disturbance="uniform")
    counts, rec = simulate_block(plan, dets, np.random.SeedSequence(12), 400, record=True, isolate=False)
    out = np.array([~dets[0].inside(rec["r"][k]) for k in range(40)])
    for name, (m, n) in (("2of3", (2, 3)), ("3of5", (3, 5))):
        want = loop_alarms(out, m, n)
        first = np.where(want.any(axis=0), want.argmax(axis=0), 40)
        assert np.array_equal(counts[name].alarms, want.sum(axis=1)), name
        assert np.array_equal(counts[name].first_alarm, np.bincount(first, minlength=41)), name
    assert counts["m1"].alarms.sum() > counts["2of3"].alarms.sum() > 0


def no_alarm_iid(q: float, T: int, m: int, n: int) -> float:
    """``P(no m-of-n alarm in T i.i.d. steps of exit probability q)``: a chain on the last ``n - 1`` exits."""
    p = {(): 1.0}
    for _ in range(T):
        nxt: dict = {}
        for hist, w in p.items():
            for e, pe in ((1, q), (0, 1.0 - q)):
                if sum(hist) + e >= m:
                    continue
                h = (hist + (e,))[-(n - 1):] if n > 1 else ()
                nxt[h] = nxt.get(h, 0.0) + w * pe
        p = nxt
    return sum(p.values())


@pytest.mark.parametrize("m, n, T", [(2, 3, 6), (2, 4, 8)])
def test_white_residual_has_the_closed_form_m_of_n_quantile(m, n, T):
    # i.i.d. steps: the 1 - beta quantile of the m-of-n window statistic solves an exact chain.
    beta = 0.2
    an = fdsim.analyse(fdsim.System(**WHITE))
    exact = optimize.brentq(lambda r: no_alarm_iid(2 * stats.norm.sf(r), T, m, n) - (1 - beta), 0.01, 6.0)
    h = horizon_radius(an.model, an.gaussian, T, beta, f"{m}/{n}", samples=40000, seed=5)
    assert abs(h.radius - exact) < 0.02, (h.radius, exact)
    assert h.radius <= h.radius_ci_high < exact + 0.04
    # A window one step shorter (n - 1) or one more exit (m + 1) would give another quantile.
    for mm, nn in ((m, n - 1), (m + 1, n)):
        other = optimize.brentq(lambda r: no_alarm_iid(2 * stats.norm.sf(r), T, mm, nn) - (1 - beta), 0.01, 6.0)
        assert abs(h.radius - other) > 0.05
    # The fresh Gaussian check of the set (the detectors' own rule) agrees with the chain.
    k, N = window_exit_rate(an.model, an.gaussian, T, exact, f"{m}/{n}", samples=40000, seed=[8, m, n])
    lo, hi = stats.beta.ppf([0.0005, 0.9995], [k, k + 1], [N - k + 1, N - k])
    assert lo <= beta <= hi


def test_mission_m_of_n_sets_sit_between_consecutive_and_every_exit():
    an = fdsim.analyse(fdsim.load_scenario("manipulator"))
    mi = fdsim.mission(an.model, T=60, beta=0.05, persistence=[2, "2/3", Persistence(3, 5)], analysis=an,
                       samples=6000)
    assert [p.name for p in mi.persistence] == ["persistence_2", "persistence_2of3", "persistence_3of5"]
    # Pathwise on one sample: two in a row are two of three, so the 2-of-3 statistic is the larger.
    r = {k: mi.radii[k].radius_ci_high for k in mi.radii}
    assert r["persistence_2"] <= r["persistence_2of3"] < r["horizon"]
    rows = mi.to_frame()
    assert {"mdf_persistence_2of3", "mdf_persistence_3of5"} <= set(rows.columns)
    assert (rows["mdf_persistence_2of3"] < rows["mdf"]).all()
    g = mi.guarantee("persistence_2of3")
    a = mi.sets["persistence_2of3"].alpha
    assert (g["persistence"], g["persistence_n"], g["rule"], g["delay_floor"]) == (2, 3, "2/3", 1)
    assert np.isclose(g["detection_within_m"], 1 - 2 * a) and np.isclose(g["detection_within_n"], 1 - 1.5 * a)
    doc = mi.document()["persistence"]
    assert [(d["m"], d["n"]) for d in doc] == [(2, 2), (2, 3), (3, 5)]


def test_m_of_n_mission_holds_detects_and_costs_delay():
    sc = fdsim.load_scenario("vehicle")
    an = fdsim.analyse(sc)
    mi = fdsim.mission(an.model, T=30, beta=0.05, persistence="2/3", analysis=an, samples=8000)
    cfg = config_from_kwargs(runs=600, horizon=30, beta=0.05, seed=4, disturbances=("worst",), power_runs=800)
    from fdsim.study.mission import run_mission

    out = run_mission(sc, an, cfg, mi=mi, faults=True)
    rows = {r["set"]: r for r in out.rows}
    assert rows["persistence_2of3"]["verdict"] != "violated"
    assert (rows["persistence_2of3"]["persistence"], rows["persistence_2of3"]["persistence_n"]) == (2, 3)
    assert rows["per_step"]["verdict"] == "violated"           # negative control: no window guarantee
    by = {(r["set"], r["fault"]): r for r in out.detection}
    a = float(mi.sets["persistence_2of3"].alpha)
    for f in ("f1", "f2", "s1", "s2"):
        p, h = by[("persistence_2of3", f)], by[("horizon", f)]
        assert np.isclose(p["bound"], 1.5 * a)                  # min(m alpha, n alpha / (n - m + 1))
        assert p["verdict"] in ("holds", None) and p["detected_in_window"] == 1.0
        assert p["median_delay"] >= p["delay_floor"] == 1
        assert p["mean_delay"] > h["mean_delay"] + 0.5


def test_m_of_n_detection_bound_fails_below_the_mdf():
    import dataclasses

    from fdsim.study.mission import run_mission

    sc = fdsim.load_scenario("vehicle")
    an = fdsim.analyse(sc)
    mi = fdsim.mission(an.model, T=30, beta=0.05, persistence="2/3", analysis=an, samples=4000)
    s = mi.sets["persistence_2of3"]
    half = dataclasses.replace(s, faults=tuple(dataclasses.replace(f, mdf=0.5 * f.mdf) for f in s.faults))
    cfg = config_from_kwargs(runs=1, horizon=30, beta=0.05, seed=3, disturbances=("uniform",), power_runs=600)
    det = run_mission(sc, an, cfg, mi=dataclasses.replace(mi, sets={"persistence_2of3": half}), faults=True).detection
    assert any(r["verdict"] == "violated" for r in det)


@pytest.mark.parametrize("value, message", [
    ("3/2", r"^persistence must be m/n with 1 <= m <= n \(an alarm after m of the last n exits\), got 3/2$"),
    ("0/3", r"^persistence must be m/n with 1 <= m <= n \(an alarm after m of the last n exits\), got 0/3$"),
    ("2/x", r"^persistence must be m or m/n \(an alarm after m of the last n exits\), got '2/x'$"),
    ("2/11", r"^persistence must be m/n with n <= 10 \(the horizon\), got 2/11$"),
])
def test_bad_m_of_n_is_refused(value, message):
    with pytest.raises(ScenarioError, match=message):
        fdsim.mission(fdsim.System(**WHITE), T=10, persistence=value, samples=100)


def test_m_of_n_from_the_config_and_the_cli(tmp_path, capsys):
    cfg = config_from_kwargs(horizon=10, persistence="2/3")
    assert cfg.persistence == Persistence(2, 3)
    with pytest.raises(ScenarioError, match=r"^persistence must be m/n with n <= horizon \(10\), got 2/12$"):
        config_from_kwargs(horizon=10, persistence=Persistence(2, 12))
    assert main(["mdf", "vehicle", "--horizon", "10", "--persistence", "2/11", "--out", str(tmp_path)]) == 2
    assert capsys.readouterr().err.strip() == "fdsim: error: --persistence must be m/n with n <= --horizon (10), got 2/11"
    assert main(["mdf", "vehicle", "--json", "--horizon", "30", "--persistence", "2/3", "--out", str(tmp_path)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert [(p["m"], p["n"], p["set"]) for p in doc["horizon"]["persistence"]] == [(2, 3, "persistence_2of3")]
    assert all(r["mdf_persistence_2of3"] < r["mdf"] for r in doc["faults"])


def test_rule_names_are_unique_per_rule():
    names = {Persistence(m, n).name for m, n in itertools.product(range(1, 5), repeat=2) if m <= n}
    assert len(names) == 10


def test_detect_and_monitor_apply_the_rule_to_a_recorded_log(tmp_path, capsys):
    sc = fdsim.load_scenario("vehicle")
    # A fault at half its MDF: exits come and go, so the rule matters.
    log = fdsim.simulate_log(sc, steps=400, fault="s1", magnitude=0.6, fault_onset=50, seed=4)
    plain = fdsim.detect(sc, log)
    res = fdsim.detect(sc, log, persistence="2/3")
    d = res.detections
    exits = (~d["inside"].to_numpy()) & (d["k"].to_numpy() > res.summary["burn_in"])
    assert np.array_equal(plain.detections["alarm"].to_numpy(), exits)
    want = loop_alarms(exits[:, None], 2, 3)[:, 0]
    assert np.array_equal(d["alarm"].to_numpy(), want)
    # The first alarm needs a second exit; an alarm stays raised while 2 of the last 3 steps exited.
    assert res.summary["first_alarm"] > plain.summary["first_alarm"] and res.summary["persistence"] == "2/3"
    assert want.sum() != exits.sum() and (want & ~exits).any()
    assert (d["candidates"].to_numpy()[want] != "").all() and (d["candidates"].to_numpy()[~want] == "").all()
    # The streaming monitor, and a monitor that hands over to a batch run midway: the same alarms.
    mon = fdsim.Monitor(sc, persistence="2/3")
    y = log[["y1", "y2"]].to_numpy()
    u = log[["u1"]].to_numpy()
    stream = [mon.update(y[i], u[i])["alarm"] for i in range(len(log))]
    assert stream == want.tolist()
    half = fdsim.Monitor(sc, persistence="2/3")
    first = [half.update(y[i], u[i])["alarm"] for i in range(137)]
    rest = half.run(log.iloc[137:].reset_index(drop=True).drop(columns="k"))
    assert first + rest["alarm"].tolist() == want.tolist()
    with pytest.raises(ScenarioError, match=r"^persistence must be m or m/n"):
        fdsim.Monitor(sc, persistence="two")
    path = tmp_path / "log.csv"
    log.to_csv(path, index=False)
    assert main(["detect", "vehicle", str(path), "--persistence", "0/2", "--out", str(tmp_path)]) == 2
    assert capsys.readouterr().err.strip() == ("fdsim: error: --persistence must be m/n with 1 <= m <= n (an alarm "
                                               "after m of the last n exits), got 0/2")
    assert not (tmp_path / "vehicle" / "detect").exists()
