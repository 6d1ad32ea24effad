"""A fair chi-square baseline: the test is moment-matched to each bounded
disturbance model it is judged under (``uniform``: coefficient variance 1/3,
``vertex``: 1; ``worst``: the test of the nominal random model ``uniform``)."""
from __future__ import annotations

import numpy as np
import pytest

from fdsim.analysis import analyse
from fdsim.choices import DISTURBANCES
from fdsim.methods import compare as cp
from fdsim.methods.paired import run_paired
from fdsim.methods.registry import build_detectors
from fdsim.model.scenario import load_scenario
from fdsim.simulation.engine import config_seed, make_plan, run
from fdsim.stats import Verdict, check_rate
from fdsim.study.core import options_from_scenario, run_study

RUNS = 20_000


@pytest.fixture(scope="module")
def veh(vehicle, vehicle_analysis):
    return vehicle, vehicle_analysis


def _renamed(det, name):
    return cp.Chi2Detector(name, det.mean, det.S, det.W, det.threshold, det.alpha, det.moments)


@pytest.mark.parametrize("dist, matched, variance", [("uniform", "uniform", 1 / 3), ("vertex", "vertex", 1.0),
                                                     ("worst", "uniform", 1 / 3)])
def test_matched_moments_per_model(veh, dist, matched, variance):
    """The covariance is the Lyapunov solution with the bounded generators at
    the matched variance, computed here from scratch."""
    sc, _ = veh
    assert set(cp.CHI2_MATCHED_MODEL) == set(DISTURBANCES)
    m = sc.model
    d = cp.chi2_detector(m, sc.alpha, "chi2", dist)
    assert d.moments.bounded == matched == cp.CHI2_MATCHED_MODEL[dist]
    Hw, Hv = m.E_z @ m.W_z.generators, m.F_z @ m.V_z.generators
    Sw = m.E_g @ m.Q_w @ m.E_g.T + variance * Hw @ Hw.T
    Sv = m.F_g @ m.Q_v @ m.F_g.T + variance * Hv @ Hv.T
    G = Sw + m.L @ Sv @ m.L.T
    P = np.zeros_like(G)
    for _ in range(400):                                    # fixed point of P = A_cl P A_cl^T + G
        P = m.A_cl @ P @ m.A_cl.T + G
    np.testing.assert_allclose(d.S, m.C @ P @ m.C.T + Sv, rtol=1e-10)
    # The Gaussian-only variant does not depend on the model.
    g = cp.chi2_detector(m, sc.alpha, "chi2-gauss-only", dist)
    assert g.moments.bounded is None


def test_vertex_matched_rate_is_alpha(veh):
    """Under ``vertex`` the matched test's false-alarm rate is consistent with
    alpha (the 99% interval contains 0.05, both ways); the test matched to the
    uniform variance, on the same runs, is above alpha (negative control: the
    lower end of its interval exceeds 0.05)."""
    sc, an = veh
    matched = cp.chi2_detector(sc.model, sc.alpha, "chi2", "vertex")
    unmatched = _renamed(cp.chi2_detector(sc.model, sc.alpha, "chi2", "uniform"), "chi2-uniform-variance")
    plan = make_plan(sc.model, an, steps=sc.simulation.steps, disturbance="vertex")
    c = run_paired(plan, [matched, unmatched], RUNS, config_seed(sc.simulation.seed, "healthy", "vertex")).counts
    ok = check_rate(c["chi2"].alarms[-1], RUNS, sc.alpha, 0.99)
    bad = check_rate(c["chi2-uniform-variance"].alarms[-1], RUNS, sc.alpha, 0.99)
    assert ok.ci_low <= sc.alpha <= ok.ci_high, ok
    assert bad.ci_low > sc.alpha and bad.verdict is Verdict.VIOLATED, bad


def test_uniform_matched_rate_is_alpha_and_worst_exceeds_it(veh):
    """Under ``uniform`` the matched rate is consistent with alpha (the vertex
    variance, too large, gives a rate below it); under ``worst`` the test is
    the uniform-matched one and its rate is far above alpha: the genuine excess
    against the adversary."""
    sc, an = veh
    u = cp.chi2_detector(sc.model, sc.alpha, "chi2", "uniform")
    v = _renamed(cp.chi2_detector(sc.model, sc.alpha, "chi2", "vertex"), "chi2-vertex-variance")
    plan = make_plan(sc.model, an, steps=sc.simulation.steps, disturbance="uniform")
    c = run_paired(plan, [u, v], RUNS, config_seed(sc.simulation.seed, "healthy", "uniform")).counts
    ok = check_rate(c["chi2"].alarms[-1], RUNS, sc.alpha, 0.99)
    low = check_rate(c["chi2-vertex-variance"].alarms[-1], RUNS, sc.alpha, 0.99)
    assert ok.ci_low <= sc.alpha <= ok.ci_high, ok
    assert low.ci_high < sc.alpha, low
    w = cp.chi2_detector(sc.model, sc.alpha, "chi2", "worst")
    np.testing.assert_array_equal(w.S, u.S)
    plan_w = make_plan(sc.model, an, steps=sc.simulation.steps, disturbance="worst")
    cw = run_paired(plan_w, [w], RUNS // 4, config_seed(sc.simulation.seed, "healthy", "worst")).counts["chi2"]
    assert check_rate(cw.alarms[-1], cw.runs, sc.alpha, 0.99).ci_low > 2 * sc.alpha


def test_study_judges_each_model_with_its_matched_test(veh):
    """run_study's chi-square rows come from the test matched to each model:
    the counts equal a direct run of that test on the study's seed, and differ
    from the uniform-matched test's under ``vertex``."""
    sc, an = veh
    opts = options_from_scenario(sc, runs=3000, steps=30, power=False, disturbances=("uniform", "vertex"),
                                 methods=("hybrid", "chi2"))
    fa = run_study(sc, an, opts).false_alarm.set_index(["method", "disturbance"])
    for dist in ("uniform", "vertex"):
        plan = make_plan(sc.model, an, steps=30, disturbance=dist)
        seed = config_seed(opts.seed, "healthy", dist)
        direct = run(plan, build_detectors(sc, an, opts, disturbance=dist), opts.runs, seed, opts.jobs)
        assert fa.loc[("chi2", dist), "rate"] == direct["chi2"].alarms[-1] / opts.runs
        if dist == "vertex":
            other = run(plan, build_detectors(sc, an, opts, disturbance="uniform"), opts.runs, seed, opts.jobs)
            assert other["chi2"].alarms[-1] != direct["chi2"].alarms[-1]
