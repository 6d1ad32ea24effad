"""The mission-level sets: closed forms, the vectorised path against loops, and bad input."""
from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from scipy import stats

import fdsim
from fdsim.cli import main
from fdsim.errors import ScenarioError
from fdsim.model.config import config_from_kwargs
from fdsim.simulation.engine import make_plan, simulate_block
from fdsim.simulation.detectors import SetDetector
from fdsim.simulation.mission import (
    bonferroni_radius,
    horizon_radius,
    order_statistic_bound,
    window_statistic,
    window_worst_tables,
)
from fdsim.stats import arl0_censored

#: A white residual: A = 0 and L = 0, so e_{k+1} = E_g w_k and r_g,k = w_{k-1} + v_k, i.i.d. N(0, 2).
WHITE = dict(A=[[0.0]], C=[[1.0]], L=[[0.0]], G=[[1.0]], P=[[1.0]], E_z=[[1.0]], F_z=[[1.0]], W_z=0.01,
             V_z=0.01, E_g=[[1.0]], F_g=[[1.0]], Q_w=[[1.0]], Q_v=[[1.0]])


def white_quantile(T: int, beta: float) -> float:
    """``P(max_k |u_k| <= rho) = (2 Phi(rho) - 1)^T`` for i.i.d. standard normals: the exact ``rho_T``."""
    return float(stats.norm.ppf(0.5 * (1.0 + (1.0 - beta) ** (1.0 / T))))


def test_window_statistic_by_hand():
    s = np.array([[1.0], [5.0], [2.0], [4.0], [6.0]])
    assert window_statistic(s, 1)[0] == 6.0                  # the maximum, at the last step
    assert window_statistic(s, 2)[0] == 4.0                  # runs (1,5) (5,2) (2,4) (4,6): mins 1 2 2 4
    assert window_statistic(s, 3)[0] == 2.0                  # (1,5,2) (5,2,4) (2,4,6): 1 2 2
    assert window_statistic(s, 5)[0] == 1.0


def test_window_statistic_matches_a_loop():
    rng = np.random.default_rng(3)
    s = rng.random((17, 40))
    for m in (1, 2, 3, 17):
        loop = [max(min(s[j + i, r] for i in range(m)) for j in range(17 - m + 1)) for r in range(40)]
        assert np.array_equal(window_statistic(s, m), loop)


def test_order_statistic_is_the_binomial_bound():
    x = np.arange(1.0, 1001.0)                               # X_(j) = j
    est, hi, j = order_statistic_bound(x, 0.95, 0.95)
    assert est == 950.0 and hi == float(j)
    assert stats.binom.cdf(j - 1, 1000, 0.95) >= 0.95 > stats.binom.cdf(j - 2, 1000, 0.95)


def test_binomial_quantile_is_scipys_binomial_quantile():
    # The least k with P(X <= k) >= q, on a grid of sizes, rates and levels: the
    # defining property on the exact distribution function, and scipy.stats'
    # value wherever P(X <= k - 1) is not within rounding of q (the one exact
    # tie, Bin(999, 1/2) at q = 1/2, may land on either side).
    from scipy.special import bdtr

    from fdsim.stats import binomial_quantile

    checked = 0
    for n in (1, 3, 40, 999, 1000, 20000, 10**6):
        for p in (0.0, 1e-6, 0.05, 0.5, 0.95, 0.999, 1.0):
            for q in (1e-9, 0.05, 0.5, 0.95, 0.999, 1 - 1e-9):
                k = binomial_quantile(q, n, p)
                assert 0 <= k <= n and bdtr(k, n, p) >= q
                assert k == 0 or bdtr(k - 1, n, p) < q
                if k == 0 or abs(bdtr(k - 1, n, p) - q) > 1e-12:
                    assert k == stats.binom.ppf(q, n, p), (n, p, q)
                    checked += 1
    assert checked >= 290
    for bad in ((0.0, 10, 0.5), (1.0, 10, 0.5), (0.5, 10, 1.5), (0.5, -1, 0.5)):
        with pytest.raises(ValueError, match="binomial quantile needs"):
            binomial_quantile(*bad)


@pytest.mark.parametrize("T", [1, 2, 5])
def test_white_residual_has_the_closed_form_window_quantile(T):
    # Exact for i.i.d. steps; a window maximum over one step fewer would give the T - 1 value.
    an = fdsim.analyse(fdsim.System(**WHITE))
    h = horizon_radius(an.model, an.gaussian, T, 0.2, samples=40000, seed=5)
    exact = white_quantile(T, 0.2)
    assert abs(h.radius - exact) < 0.02
    assert h.radius <= h.radius_ci_high < exact + 0.04
    if T > 1:
        assert abs(h.radius - white_quantile(T - 1, 0.2)) > 0.06
    # The Bonferroni radius is at least the exact one, and equal at T = 1.
    assert bonferroni_radius(T, 0.2, 1) >= exact - 1e-12
    if T == 1:
        assert math.isclose(bonferroni_radius(1, 0.2, 1), exact, rel_tol=1e-12)


def test_mission_sets_share_the_shape_and_differ_by_the_radius():
    mi = fdsim.mission(fdsim.System(**WHITE), T=4, beta=0.1, persistence=2, samples=4000)
    base = mi.sets["per_step"]
    for name, an in mi.sets.items():
        assert an.R_z is base.R_z
        # R_g = <mu, rho S^T Lambda^1/2>: the generators scale with the radius.
        np.testing.assert_allclose(an.R_g.generators / mi.radius(name), base.R_g.generators / base.confidence.radius)
    rows = mi.to_frame()
    assert {"mdf", "mdf_bonferroni", "mdf_per_step", "mdf_persistence_2"} <= set(rows.columns)
    # One output: R = [c - h_z - rho sigma, c + h_z + rho sigma], so f* = 2 (h_z + rho sigma) / |lambda|.
    h_z = float(np.abs(base.R_z.generators).sum())
    sigma = math.sqrt(float(base.gaussian.Q[0, 0]))
    col = {"per_step": "mdf_per_step", "bonferroni": "mdf_bonferroni", "horizon": "mdf",
           "persistence_2": "mdf_persistence_2"}
    for i, f in enumerate(base.faults):
        for name, c in col.items():
            want = 2.0 * (h_z + mi.radius(name) * sigma) / abs(float(f.direction[0]))
            assert math.isclose(rows.at[i, c], want, rel_tol=1e-9), (name, f.label)
    assert mi.radius("horizon") <= mi.bonferroni_radius


def test_persistence_in_the_engine_matches_the_recorded_residuals():
    sc = fdsim.load_scenario("vehicle")
    an = fdsim.analyse(sc)
    # A shrunk set, so that exits are frequent and runs of them happen.
    small = fdsim.analyse(sc, gaussian_scale=0.3)
    dets = [SetDetector.from_sets("m1", small.R, small.faults),
            SetDetector.from_sets("m3", small.R, small.faults, persistence=3)]
    plan = make_plan(an.model, an, steps=40, onset=0, disturbance="uniform")
    counts, rec = simulate_block(plan, dets, np.random.SeedSequence(11), 500, record=True, isolate=False)
    out = np.array([~dets[0].inside(rec["r"][k]) for k in range(40)])          # (K, n)
    streak = np.zeros(500, int)
    first = np.full(500, 40)
    alarms = np.zeros(40, int)
    for k in range(40):
        streak = np.where(out[k], streak + 1, 0)
        alarms[k] = int((streak >= 3).sum())
        first = np.where((streak >= 3) & (first == 40), k, first)
    assert np.array_equal(counts["m3"].alarms, alarms)
    assert np.array_equal(counts["m3"].first_alarm, np.bincount(first, minlength=41))
    assert np.array_equal(counts["m1"].alarms, out.sum(axis=1))
    assert counts["m3"].alarms.sum() < counts["m1"].alarms.sum()


def test_window_adversary_reduces_to_the_end_target_and_pushes_every_step():
    sc = fdsim.load_scenario("vehicle")
    an = fdsim.analyse(sc)
    d = np.array([[1.0], [0.3]]) / np.hypot(1.0, 0.3)
    plan = make_plan(an.model, an, steps=12, onset=0, disturbance="worst", worst_directions=d)
    signs, init = window_worst_tables(an.model, an, 12, 12, d)
    assert np.array_equal(signs[:11], plan.worst_signs[:11]) and np.allclose(init, plan.worst_init)
    # Period 1: every step is a target; the measurement error points along d (F_z H_v), the
    # process input at step k aims at r_{k+1} (lag 0: the signs of d^T C H_W).
    signs1, _ = window_worst_tables(an.model, an, 12, 1, d)
    m = an.model
    n_w = m.W_z.n_generators
    want_v = np.where((m.F_z @ m.V_z.generators).T @ d >= 0, 1, -1)
    want_w = np.where((m.C @ an.mrpi.H_W[:, :n_w]).T @ d >= 0, 1, -1)
    for k in range(12):
        assert np.array_equal(signs1[k, n_w:], want_v)
        if k < 11:
            assert np.array_equal(signs1[k, :n_w], want_w)


def test_arl0_censoring_by_hand():
    a = arl0_censored([0, 0, 0, 100], level=0.99)            # T = 3, no alarm in 100 windows
    assert a.arl0 == math.inf and a.ci_high == math.inf and a.censored == 100
    assert math.isclose(a.ci_low, 300 / (stats.chi2.ppf(0.995, 2) / 2))
    b = arl0_censored([5, 0, 95], level=0.9)                 # 5 alarms in 5 + 190 steps
    assert math.isclose(b.arl0, 195 / 5) and b.ci_low < b.arl0 < b.ci_high


# ------------------------------------------------------------------ bad input
@pytest.mark.parametrize("kw, message", [
    ({"horizon": 0}, r"^horizon must be an integer >= 1, got 0$"),
    ({"horizon": 2.5}, r"^horizon must be an integer, got 2.5$"),
    ({"horizon": "10"}, r"^horizon must be an integer, got '10'$"),
    ({"horizon": 10, "beta": 0.0}, r"^beta must be in \(0, 1\), got 0"),
    ({"horizon": 10, "beta": 1.0}, r"^beta must be in \(0, 1\), got 1"),
    ({"horizon": 10, "persistence": 0}, r"^persistence must be an integer >= 1, got 0$"),
    ({"horizon": 10, "persistence": 11}, r"^persistence must be an integer <= horizon \(10\), got 11$"),
    ({"beta": 0.1}, r"^beta needs horizon"),
])
def test_bad_mission_settings_from_python(kw, message):
    with pytest.raises(ScenarioError, match=message):
        config_from_kwargs(**kw)


def test_bad_mission_settings_from_mission():
    s = fdsim.System(**WHITE)
    with pytest.raises(ScenarioError, match=r"^T must be an integer >= 1, got 0$"):
        fdsim.mission(s, T=0)
    with pytest.raises(ScenarioError, match=r"^beta must be in \(0, 1\), got 1.5$"):
        fdsim.mission(s, T=5, beta=1.5)
    with pytest.raises(ScenarioError, match=r"^persistence must be an integer <= 5, got 6$"):
        fdsim.mission(s, T=5, persistence=6)


def test_bad_mission_settings_from_a_scenario_file(tmp_path):
    text = open("scenarios/vehicle.toml", encoding="utf-8").read()
    for line, message in (("horizon = -3", r"^simulation.horizon must be an integer >= 1, got -3$"),
                          ("horizon = 10\nbeta = 2", r"^simulation.beta must be in \(0, 1\), got 2"),
                          ("horizon = 10\npersistence = 20",
                           r"^simulation.persistence must be an integer <= simulation.horizon \(10\), got 20$")):
        p = tmp_path / "v.toml"
        p.write_text(text.replace("[simulation]\n", f"[simulation]\n{line}\n"), encoding="utf-8")
        with pytest.raises(ScenarioError, match=message):
            fdsim.load_scenario(p)


@pytest.mark.parametrize("argv, message", [
    (["run", "vehicle", "--horizon", "0"], "--horizon must be an integer >= 1, got 0"),
    (["run", "vehicle", "--horizon", "ten"], "--horizon must be an integer, got 'ten'"),
    (["run", "vehicle", "--horizon", "10", "--beta", "1"], "--beta must be in (0, 1), got 1"),
    (["mdf", "vehicle", "--horizon", "10", "--persistence", "0"], "--persistence must be an integer >= 1, got 0"),
    (["mdf", "vehicle", "--horizon", "10", "--persistence", "11"],
     "--persistence must be an integer <= --horizon (10), got 11"),
])
def test_bad_mission_options_exit_2_with_one_line(argv, message, tmp_path, capsys):
    assert main([*argv, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.strip().splitlines() == [f"fdsim: error: {message}"] and "Traceback" not in err
    assert not (tmp_path / "vehicle").exists()


def test_bad_mission_option_in_a_process_has_no_traceback(tmp_path):
    p = subprocess.run([sys.executable, "-m", "fdsim", "run", "vehicle", "--horizon", "-1", "--out", str(tmp_path)],
                       capture_output=True, text=True)
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert p.stderr.strip() == "fdsim: error: --horizon must be an integer >= 1, got -1"


def test_mdf_json_has_the_horizon_block_and_the_rows_of_every_set(tmp_path, capsys):
    import json

    assert main(["mdf", "vehicle", "--json", "--out", str(tmp_path)]) == 0
    today = {r["fault"]: r["mdf"] for r in json.loads(capsys.readouterr().out)["faults"]}
    assert main(["mdf", "vehicle", "--json", "--horizon", "40", "--beta", "0.1", "--persistence", "3",
                 "--out", str(tmp_path)]) == 0
    doc = json.loads(capsys.readouterr().out)
    h = doc["horizon"]
    assert {"T", "beta", "radius", "radius_ci_high", "bonferroni_radius", "per_step_any_alarm_bound"} <= set(h)
    assert (h["T"], h["beta"]) == (40, 0.1)
    # The exact box at alpha = beta / T, by its formula (rank 2).
    assert math.isclose(h["bonferroni_radius"], stats.norm.ppf(0.5 * (1 + (1 - 0.1 / 40) ** 0.5)), rel_tol=1e-12)
    assert h["radius"] <= h["radius_ci_high"] and h["set_radius"] == min(h["radius_ci_high"], h["bonferroni_radius"])
    assert 0 < h["per_step_any_alarm_bound"] < 1
    for r in doc["faults"]:
        assert r["mdf_per_step"] == today[r["fault"]]
        assert r["mdf_persistence_3"] < r["mdf"] <= r["mdf_bonferroni"]
        assert r["mdf_facets"] == r["mdf"]                      # the row describes the horizon set
    assert (tmp_path / "vehicle" / "mdf_mission.csv").is_file()
