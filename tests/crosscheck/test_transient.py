"""The transient stage (fdsim.analysis.transient): delay directions against the
engine and closed forms, time-varying sets against closed forms and simulated
trajectories, the delay-MDF, and the Monte Carlo checks with negative controls."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fdsim.analysis.core import analyse
from fdsim.analysis.gaussian import steady_state
from fdsim.analysis.mdf import fault_direction
from fdsim.analysis.transient import (PerStepSetDetector, bounded_residual_sets, delay_directions, delay_mdf,
                                      healthy_sets, make_initial, zero_initial)
from fdsim.errors import ScenarioError, SimulationError
from fdsim.model.linear import make_model
from fdsim.model.scenario import load_scenario, scenario_from_dict
from fdsim.sets.zonotope import Zonotope
from fdsim.simulation.delay_check import CheckSettings, check_delay_mdf, check_per_step_false_alarm
from fdsim.simulation.detectors import SetDetector
from fdsim.simulation.engine import FaultInjection, make_plan, simulate_block

GIVEN = Path(__file__).resolve().parents[1] / "data" / "vehicle_given.toml"


def scalar_model(a=0.9, l=0.4, w=0.1, v=0.05, qw=0.0, qv=0.0, g=1.0, p=1.0):
    """x+ = a x + g f + w_z + w_g, y = x + p s + v_z + v_g; A_cl = a - l."""
    return make_model(A=[[a]], C=[[1.0]], L=[[l]], E_z=[[1.0]], F_z=[[1.0]], W_z=Zonotope.box([w]),
                      V_z=Zonotope.box([v]), E_g=[[1.0]], F_g=[[1.0]], Q_w=[[qw]], Q_v=[[qv]], G=[[g]], P=[[p]])


# ------------------------------------------------------------ fault directions
def test_delay_directions_scalar_closed_form():
    a, l, g, p = 0.9, 0.4, 1.3, 0.7
    m = scalar_model(a=a, l=l, g=g, p=p)
    c = a - l
    D = 12
    d = np.arange(1, D + 1)
    geo = (1 - c ** (d - 1)) / (1 - c)                 # sum_{j=0}^{d-2} c^j
    np.testing.assert_allclose(delay_directions(m, "actuator", 1, D)[:, 0], g * geo, rtol=1e-13)
    np.testing.assert_allclose(delay_directions(m, "sensor", 1, D)[:, 0], p - l * p * geo, rtol=1e-13)
    assert delay_directions(m, "actuator", 1, 1)[0, 0] == 0.0          # not in r yet at step onset + 1


@pytest.mark.parametrize("init", ["stationary", "given"])
@pytest.mark.parametrize("kind,index", [("actuator", 1), ("actuator", 2), ("sensor", 1), ("sensor", 2)])
def test_delay_directions_match_the_engine(vehicle, vehicle_analysis, init, kind, index):
    # Same seed, healthy and faulty: the difference of the residuals is the fault term alone.
    m = vehicle.model
    initial = make_initial(m, Zonotope.box([0.3, 0.3]), [0.1, -0.1], 0.01 * np.eye(2)) if init == "given" else None
    kw = dict(steps=25, onset=10, init=init, initial=initial)
    p0 = make_plan(m, vehicle_analysis, **kw)
    p1 = make_plan(m, vehicle_analysis, fault=FaultInjection(kind, index, 1.0), **kw)
    ss = np.random.SeedSequence(3)
    _, r0 = simulate_block(p0, [], ss, 4, record=True)
    _, r1 = simulate_block(p1, [], ss, 4, record=True)
    diff = r1["r"] - r0["r"]                                  # (K, n_y, runs)
    np.testing.assert_allclose(diff[:10], 0.0, atol=1e-15)
    lam = delay_directions(m, kind, index, 15)
    np.testing.assert_allclose(diff[10:], np.repeat(lam[:, :, None], 4, axis=2), atol=1e-13)


def test_delay_directions_tend_to_the_steady_shift(manipulator):
    m = manipulator.model
    for kind in ("actuator", "sensor"):
        for i in range(1, m.n_faults[kind] + 1):
            lam = delay_directions(m, kind, i, 1500)[-1]
            np.testing.assert_allclose(lam, fault_direction(m, kind, i), rtol=1e-9, atol=1e-12)


# --------------------------------------------------------- time-varying sets
def test_bounded_residual_sets_scalar_closed_form():
    a, l, w, v, r0, c0 = 0.9, 0.4, 0.1, 0.05, 2.0, 3.0
    m = scalar_model(a=a, l=l, w=w, v=v)
    c = a - l
    sets = bounded_residual_sets(m, Zonotope([c0], [[r0]]), 10)
    for k, Z in enumerate(sets, start=1):
        # e_z,k in c^{k-1} E_0 + sum_{i<k-1} c^i (W - l V), r_z = e_z + v
        half = abs(c) ** (k - 1) * r0 + sum(abs(c) ** i for i in range(k - 1)) * (w + l * v) + v
        lo, hi = Z.interval_hull()
        assert hi[0] - c ** (k - 1) * c0 == pytest.approx(half, rel=1e-13)
        assert Z.center[0] == pytest.approx(c ** (k - 1) * c0, rel=1e-13)


def test_gaussian_recursion_reaches_the_steady_law(vehicle):
    m = vehicle.model
    hs = healthy_sets(m, zero_initial(m), 80, vehicle.alpha)
    gss = steady_state(m)
    np.testing.assert_allclose(hs.Q[-1], gss.Q, rtol=1e-9)
    np.testing.assert_allclose(hs.mu[-1], gss.mu, atol=1e-12)
    # k = 1 from e_1 = 0: only the measurement noise.
    np.testing.assert_allclose(hs.Q[0], m.F_g @ m.Q_v @ m.F_g.T, rtol=1e-13)


def test_time_varying_sets_tend_into_the_steady_set(vehicle, vehicle_analysis):
    m = vehicle.model
    far = make_initial(m, Zonotope([5.0, -5.0], np.eye(2)), [1.0, 1.0], 0.5 * np.eye(2))
    hs = healthy_sets(m, far, 60, vehicle.alpha)
    U = np.stack([np.cos(t := np.linspace(0, 2 * np.pi, 73)), np.sin(t)], axis=1)
    h_R = vehicle_analysis.R.support(U)
    assert np.any(hs.at(1).support(U) > 2 * h_R)                     # far away at first
    assert np.all(hs.at(60).support(U) <= h_R * (1 + 1e-9))          # inside R at the end
    assert np.max(np.abs(hs.at(60).support(U) - h_R) / h_R) < 1e-3   # and close to it


def test_simulated_bounded_residuals_stay_in_their_step_sets_and_reach_the_boundary(vehicle_analysis):
    # No Gaussian noise: r_k = r_z,k must lie in R_z,k at every step; the adversary
    # reaches the support of R_z,K in its target direction (the set is tight).
    m = vehicle_analysis.model
    import dataclasses
    m0 = dataclasses.replace(m, Q_w=np.zeros((2, 2)), Q_v=np.zeros((2, 2)))
    an0 = analyse(m0, 0.05)
    init = make_initial(m0, Zonotope([1.0, -0.5], [[0.4, 0.1], [0.0, 0.3]]))
    K = 12
    sets = bounded_residual_sets(m0, init.E0, K)
    for dist in ("uniform", "vertex", "worst"):
        plan = make_plan(m0, an0, steps=K, onset=0, disturbance=dist, init="given", initial=init)
        _, rec = simulate_block(plan, [], np.random.SeedSequence(5), 400, record=True)
        for k in range(K):
            assert sets[k].contains(rec["r"][k].T, rtol=1e-9).all(), (dist, k + 1)
        if dist == "worst":
            dirs = plan.worst_directions[:, (np.arange(400) % plan.n_vertices)]
            reached = np.einsum("ij,ij->j", dirs, rec["r"][K - 1])
            np.testing.assert_allclose(reached, sets[-1].support(dirs.T), rtol=1e-10)


def test_given_initial_error_law(vehicle, vehicle_analysis):
    m = vehicle.model
    cov = np.array([[0.04, 0.01], [0.01, 0.02]])
    init = make_initial(m, Zonotope.point([0.5, -0.25]), [0.1, 0.2], cov)
    plan = make_plan(m, vehicle_analysis, steps=1, onset=0, init="given", initial=init)
    _, rec = simulate_block(plan, [], np.random.SeedSequence(11), 20000, record=True)
    e0 = rec["e0"]
    se = np.sqrt(np.diag(cov) / 20000)
    assert np.all(np.abs(e0.mean(axis=1) - [0.6, -0.05]) < 5 * se)
    np.testing.assert_allclose(np.cov(e0), cov, atol=5 * 0.04 * np.sqrt(2 / 20000))
    # The bounded part alone: inside E_0 and spread over it.
    init_b = make_initial(m, Zonotope([0.0, 0.0], [[0.3, 0.1], [0.0, 0.2]]))
    plan = make_plan(m, vehicle_analysis, steps=1, onset=0, init="given", initial=init_b)
    _, rec = simulate_block(plan, [], np.random.SeedSequence(12), 5000, record=True)
    e0 = rec["e0"]
    assert init_b.E0.contains(e0.T).all()
    assert e0[0].max() > 0.35 and e0[0].min() < -0.35          # reaches near both vertices +-(0.3 + 0.1)
    np.testing.assert_allclose(e0.mean(axis=1), 0.0, atol=0.01)   # symmetric about the centre
    # uniform coefficients: var(e_0,1) = (0.3^2 + 0.1^2) / 3
    assert e0[0].var() == pytest.approx((0.09 + 0.01) / 3, rel=0.06)


def test_make_plan_needs_the_initial_law(vehicle, vehicle_analysis):
    with pytest.raises(SimulationError, match=r'init = "given" needs the initial law'):
        make_plan(vehicle.model, vehicle_analysis, steps=20, init="given")


def test_per_step_detector_refuses_steps_past_its_sets(vehicle):
    hs = healthy_sets(vehicle.model, zero_initial(vehicle.model), 3, vehicle.alpha)
    det = PerStepSetDetector.from_sets("tv", hs)
    with pytest.raises(SimulationError, match=r"no healthy set for step 4 \(sets reach step 3\)"):
        det.inside_at(3, np.zeros((2, 1)))


# ---------------------------------------------------------------- delay MDF
def test_delay_mdf_scalar_closed_form():
    # R is an interval [mu - h, mu + h]: the MDF along lambda_d is 2 h / |lambda_d|.
    m = scalar_model(a=0.9, l=0.4, qw=0.01, qv=0.004)
    an = analyse(m, 0.05)
    lo, hi = an.R.interval_hull()
    h = (hi[0] - lo[0]) / 2
    tab = delay_mdf(an, 10)
    for kind, lab in (("actuator", "f1"), ("sensor", "s1")):
        lam = delay_directions(m, kind, 1, 10)[:, 0]
        want = np.where(lam != 0, 2 * h / np.where(lam != 0, np.abs(lam), 1), np.inf)
        np.testing.assert_allclose(tab.mdf(lab), want, rtol=1e-9)
    assert np.isinf(tab.mdf("f1")[0])


def test_delay_mdf_converges_to_the_steady_mdf(vehicle_analysis):
    tab = delay_mdf(vehicle_analysis, 40, method="auto")
    for lab, steady in tab.steady.items():
        mdf = tab.mdf(lab)
        assert mdf[-1] == pytest.approx(steady, rel=1e-6)
        assert np.all(mdf[np.isfinite(mdf)] >= steady * (1 - 1e-9))     # the vehicle's shift grows monotonically
    fr = tab.to_frame()
    assert set(fr.columns) >= {"fault", "d", "step", "sets", "mdf_d", "steady_mdf", "ratio", "lambda_1"}
    assert (fr.step == fr.d + 10).all()
    # The facet values and the LP agree (an independent computation).
    rec = [r for recs in tab.records.values() for r in recs if np.isfinite(r.mdf)]
    assert max(r.agreement for r in rec) < 1e-7


def test_steady_delay_mdf_sets_share_the_generators_of_r(vehicle_analysis):
    # Every faulty set of a steady MDF_d table is R + f lambda_d: it holds R's own
    # generator array, not a copy (the manipulator's 290-step table kept 88 MB of them).
    # (A fault undetectable within d steps has an infinite MDF_d and no set.)
    tab = delay_mdf(vehicle_analysis, 12)
    recs = [r for rs in tab.records.values() for r in rs if r.faulty_set is not None]
    assert len(recs) >= 40
    H = vehicle_analysis.R.generators
    for r in recs:
        assert np.shares_memory(r.faulty_set.generators, H)
        np.testing.assert_allclose(r.faulty_set.center, vehicle_analysis.R.center + r.mdf * r.direction,
                                   rtol=1e-12, atol=1e-15)


def test_time_varying_delay_mdf_reaches_the_steady_one():
    sc = load_scenario(GIVEN)
    an = analyse(sc.model, sc.alpha)
    hs = healthy_sets(sc.model, sc.initial, 70, sc.alpha)
    tv = delay_mdf(an, 60, sets=hs)
    for lab, steady in tv.steady.items():
        assert tv.mdf(lab)[-1] == pytest.approx(steady, rel=2e-3)
        assert tv.mdf(lab)[-1] <= steady * (1 + 1e-9)              # R_k inside the outer-approximated R


def test_delay_mdf_bad_arguments(vehicle_analysis, vehicle):
    with pytest.raises(SimulationError, match="delays must be >= 1, got 0"):
        delay_mdf(vehicle_analysis, 0)
    hs = healthy_sets(vehicle.model, zero_initial(vehicle.model), 12, vehicle.alpha)
    with pytest.raises(SimulationError, match="the time-varying sets reach step 12, the delays need step 15"):
        delay_mdf(vehicle_analysis, 5, sets=hs)


# ------------------------------------------------------------- scenario input
def _doc(**initial):
    import tomllib

    doc = tomllib.loads(GIVEN.read_text())
    if initial is not None:
        doc["initial"] = initial
    return doc


def test_scenario_initial_table_is_read():
    sc = load_scenario(GIVEN)
    assert sc.simulation.init == "given"
    np.testing.assert_allclose(sc.initial.E0.center, [1.0, 1.0])
    np.testing.assert_allclose(sc.initial.cov, 0.01 * np.eye(2))


@pytest.mark.parametrize("initial,message", [
    ({"mean": [0, 0]}, r"missing initial\.E_0"),
    ({"E_0": {"radius": 0.5}, "mean": [0, 0, 0]}, r"initial\.mean"),
    ({"E_0": {"radius": [0.5, 0.5, 0.5]}}, r"initial\.E_0\.radius"),
    ({"E_0": {"radius": 0.5}, "covariance": [[1, 0], [0, -1]]},
     r"initial\.covariance must be symmetric positive semidefinite"),
    ({"E_0": {"radius": 0.5}, "covariance": [[1, 0]]}, r"initial\.covariance must be 2x2"),
    ({"E_0": {"radius": 0.5}, "spread": 1}, r"initial"),
])
def test_scenario_initial_errors(initial, message):
    with pytest.raises(ScenarioError, match=message):
        scenario_from_dict(_doc(**initial))


def test_scenario_given_needs_initial():
    doc = _doc()
    del doc["initial"]
    with pytest.raises(ScenarioError, match=r'simulation\.init = "given" needs a table \[initial\]'):
        scenario_from_dict(doc)


# ------------------------------------------------------------ Monte Carlo
SMALL = CheckSettings(runs=4000, seed=20240611, level=0.99)


def test_delay_mdf_detected_at_its_step_under_every_model(vehicle_analysis):
    tab = delay_mdf(vehicle_analysis, 6)
    df = check_delay_mdf(vehicle_analysis, tab, [2, 5], SMALL, faults=("f1", "s1", "s2"))
    assert set(df.disturbance) == {"uniform", "vertex", "worst"}
    assert len(df) == 3 * 2 * 3
    assert (df.verdict == "holds").all(), df[df.verdict != "holds"]


def test_delay_mdf_negative_control_below_the_mdf_is_missed(vehicle_analysis):
    # At 0.8 MDF_d the adversary hides the fault: the miss rate exceeds alpha.
    tab = delay_mdf(vehicle_analysis, 3)
    df = check_delay_mdf(vehicle_analysis, tab, [2], SMALL, factor=0.8, faults=("s1", "s2"))
    worst = df[df.disturbance == "worst"]
    assert (worst.verdict == "violated").all(), worst
    assert (df[df.disturbance != "worst"].verdict == "holds").all()    # random disturbances do not find it


def test_time_varying_delay_mdf_detected_from_a_far_start():
    sc = load_scenario(GIVEN)
    an = analyse(sc.model, sc.alpha)
    hs = healthy_sets(sc.model, sc.initial, 16, sc.alpha)
    tab = delay_mdf(an, 6, sets=hs)
    df = check_delay_mdf(an, tab, [1, 3], SMALL, sets=hs, faults=("f2", "s1"))
    assert (df.verdict == "holds").all(), df[df.verdict != "holds"]
    neg = check_delay_mdf(an, tab, [3], SMALL, sets=hs, faults=("s1",), factor=0.8)
    assert (neg[neg.disturbance == "worst"].verdict == "violated").all()


def test_per_step_false_alarm_holds_from_the_first_step():
    sc = load_scenario(GIVEN)
    an = analyse(sc.model, sc.alpha)
    hs = healthy_sets(sc.model, sc.initial, 12, sc.alpha)
    df = check_per_step_false_alarm(an, hs, SMALL, worst_steps=[1, 2, 4, 12])
    assert set(df[df.disturbance == "uniform"].k) == set(range(1, 13))
    assert set(df[df.disturbance == "worst"].k) == {1, 2, 4, 12}
    assert (df.verdict == "holds").all(), df[df.verdict != "holds"]


def test_per_step_negative_controls():
    sc = load_scenario(GIVEN)
    an = analyse(sc.model, sc.alpha)
    hs = healthy_sets(sc.model, sc.initial, 6, sc.alpha)
    # The steady R from k = 1 with a far initial error: false alarms at the first steps.
    steady = SetDetector.from_sets("steady", an.R, ())
    df = check_per_step_false_alarm(an, hs, SMALL, detector=steady, worst_steps=[1])
    assert (df[df.k == 1].verdict == "violated").all()
    # Per-step sets with a shrunk Gaussian part: the adversary finds them too small.
    shrunk = healthy_sets(sc.model, sc.initial, 6, sc.alpha, gaussian_scale=0.5)
    df = check_per_step_false_alarm(an, hs, SMALL, detector=PerStepSetDetector.from_sets("shrunk", shrunk),
                                    worst_steps=[3])
    assert (df[df.disturbance == "worst"].verdict == "violated").all()


@pytest.mark.slow
@pytest.mark.parametrize("name", ["vehicle", "manipulator"])
def test_delay_mdf_large(name):
    sc = load_scenario(f"scenarios/{name}.toml")
    an = analyse(sc.model, sc.alpha, sc.confidence_set, sc.mrpi_rtol)
    tab = delay_mdf(an, 20)
    df = check_delay_mdf(an, tab, [2, 5, 10, 20], CheckSettings(runs=50_000, seed=99))
    assert (df.verdict == "holds").all(), df[df.verdict != "holds"]


@pytest.mark.slow
def test_per_step_false_alarm_large():
    sc = load_scenario(GIVEN)
    an = analyse(sc.model, sc.alpha)
    hs = healthy_sets(sc.model, sc.initial, 30, sc.alpha)
    df = check_per_step_false_alarm(an, hs, CheckSettings(runs=50_000, seed=98),
                                    worst_steps=[1, 2, 3, 4, 5, 8, 12, 20, 30])
    assert (df.verdict == "holds").all(), df[df.verdict != "holds"]


def test_cli_run_from_a_given_start_uses_per_step_sets(tmp_path):
    # fdsim run on a scenario with init = "given": the hybrid detector uses R_k and
    # holds from k = 1; the bounded-only method keeps its steady set and alarms at first.
    from fdsim.cli.main import main
    import pandas as pd

    rc = main(["run", str(GIVEN), "--runs", "1500", "--no-power", "--methods", "hybrid,bounded",
               "--disturbance", "uniform", "--out", str(tmp_path)])
    assert rc == 0
    ps = pd.read_csv(tmp_path / "vehicle_given" / "per_step.csv")
    healthy = ps[(ps.fault == "none") & (ps.k <= 10)]
    hyb = healthy[healthy.method == "hybrid"]
    assert (hyb.ci_high <= 0.05).all(), hyb
    first = healthy[(healthy.method == "bounded") & (healthy.k == 1)]
    assert float(first.rate.iloc[0]) > 0.9
