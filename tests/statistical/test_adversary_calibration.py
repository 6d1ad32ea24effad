"""Calibrated confidence sets and the adversaries argued from the coverage."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from fdsim.analysis import analyse
from fdsim.analysis.calibration import worst_vertex
from fdsim.analysis.gaussian import CONFIDENCE_SETS
from fdsim.model.scenario import load_scenario, scenario_from_dict
from fdsim.simulation.adversary import faulty_target
from fdsim.simulation.engine import _worst_case_tables, make_plan, run
from fdsim.stats import Verdict, check_rate
from fdsim.study.core import hybrid_detector

ALPHA = 0.05


@pytest.fixture(scope="module")
def calibrated():
    out = {}
    for name in ("vehicle", "manipulator"):
        sc = load_scenario(f"scenarios/{name}.toml")
        out[name] = (sc, analyse(sc.model, sc.alpha, "paper"), analyse(sc.model, sc.alpha, "calibrated"))
    return out


@pytest.mark.parametrize("name", ["vehicle", "manipulator"])
def test_calibrated_set_is_tight_and_every_mdf_is_15_percent_smaller(calibrated, name):
    sc, paper, cal = calibrated[name]
    conf = cal.confidence
    c = conf.calibration
    assert conf.method == "calibrated" and 0.6 < conf.scale < 0.8
    # the guarantee at the worst vertex, within the stated tolerance, and no slack left
    assert 1 - ALPHA - c.error <= c.min_coverage <= 1 - ALPHA + 1e-6
    g = cal.gaussian
    below = worst_vertex(cal.R_z, g.mu, g.Q, c.radius * (1 - 1e-4))
    assert below.coverage < 1 - ALPHA
    # the paper box leaves a wide margin at its own worst vertex
    pw = worst_vertex(paper.R_z, g.mu, g.Q, paper.confidence.radius)
    assert pw.coverage > 1 - ALPHA / 2
    for fp, fc in zip(paper.faults, cal.faults):
        assert fc.mdf <= 0.85 * fp.mdf, (fp.label, fc.mdf / fp.mdf)


def test_calibrated_is_a_scenario_choice():
    assert list(CONFIDENCE_SETS) == ["paper", "exact-box", "calibrated"]
    import tomllib
    doc = tomllib.loads(Path("scenarios/vehicle.toml").read_text(encoding="utf-8"))
    doc["analysis"]["confidence_set"] = "calibrated"
    assert scenario_from_dict(doc).confidence_set == "calibrated"
    doc["analysis"]["confidence_set"] = "calibrate"
    with pytest.raises(ValueError, match="one of paper, exact-box, calibrated, got 'calibrate'"):
        scenario_from_dict(doc)


def _false_alarms_at_worst_vertex(sc, an, direction, runs, seed):
    plan = make_plan(sc.model, an, steps=12, onset=10, disturbance="worst")
    signs, init = _worst_case_tables(sc.model, an, plan.steps, direction[:, None])
    plan = replace(plan, worst_signs=signs, worst_init=init, worst_directions=direction[:, None])
    counts = run(plan, [hybrid_detector(an)], runs, seed, jobs=1)
    c = next(iter(counts.values()))
    return int(c.alarms[-1]), c.runs


def test_calibrated_false_alarm_rate_is_alpha_at_the_worst_vertex(calibrated):
    """Seeded Monte Carlo: at the worst vertex the steady false-alarm rate of the
    calibrated set is alpha (two-sided), hence in [0.8 alpha, alpha]; the paper box's
    is far below 0.8 alpha (negative control: the check can fail)."""
    sc, paper, cal = calibrated["vehicle"]
    w = cal.confidence.calibration.worst
    k, n = _false_alarms_at_worst_vertex(sc, cal, w.direction, 60_000, 2026)
    chk = check_rate(k, n, ALPHA, 0.99)
    assert chk.verdict != Verdict.VIOLATED
    assert chk.ci_low >= 0.8 * ALPHA and chk.ci_low <= ALPHA <= chk.ci_high, chk
    g = paper.gaussian
    pw = worst_vertex(paper.R_z, g.mu, g.Q, paper.confidence.radius)
    k0, n0 = _false_alarms_at_worst_vertex(sc, paper, pw.direction, 60_000, 2026)
    assert check_rate(k0, n0, ALPHA, 0.99).ci_high < 0.8 * ALPHA


def _realised(model, an, steps, signs, init):
    """r_z,K recomputed from the tables: e_1 = init, inputs c_W + H_W xi_k for k < K,
    measurement error c_v + H_v xi_v,K at step K."""
    A, C = model.A_cl, model.C
    H_W = an.mrpi.H_W
    c_W = an.mrpi.c_W
    e = init[:, 0]
    for k in range(steps - 1):
        e = A @ e + c_W + H_W @ signs[k][:, 0]
    n_w = model.W_z.n_generators
    return C @ e + model.F_z @ (model.V_z.center + model.V_z.generators @ signs[steps - 1][n_w:, 0])


@pytest.mark.parametrize("name", ["vehicle", "manipulator"])
def test_faulty_target_is_optimal_and_realised(calibrated, name):
    sc, paper, _ = calibrated[name]
    gains = []
    for fm in paper.faults:
        t = faulty_target(sc.model, paper, fm, fm.mdf, 60)
        assert t.converged and t.gap <= 1e-6
        assert t.coverage >= t.facet_coverage * (1 - 1e-12)
        assert abs(t.weights.sum() - 1) < 1e-12 and np.all(t.weights > 0)
        gains.append(t.coverage / t.facet_coverage)
        # the engine's tables realise the chosen point
        from fdsim.simulation.engine import FaultInjection
        plan = make_plan(sc.model, paper, steps=60, disturbance="worst",
                         fault=FaultInjection(fm.kind, fm.index, fm.mdf))
        assert plan.worst_signs.dtype == np.float64 and np.all(np.abs(plan.worst_signs) <= 1 + 1e-12)
        x = _realised(sc.model, paper, 60, plan.worst_signs, plan.worst_init)
        np.testing.assert_allclose(x, t.point, rtol=0, atol=1e-9 * np.abs(paper.R_z.generators).sum())
    assert max(gains) > 1.2            # the facet-normal point is clearly not the hardest for some fault


def test_far_out_in_the_tail_the_target_is_the_facet_point_without_a_floating_point_error(manipulator,
                                                                                         manip_analysis):
    # f2 of the manipulator at 5.1 x its MDF, 14 steps: the miss probability is about
    # 1e-17 and the gradient of its log about 1e-258, whose squares underflow.  The
    # direction is still a unit vector, the gap is (near) zero, so the start is kept.
    from fdsim import isolability
    from fdsim.simulation.adversary import _start, _unit

    fm = manip_analysis.fault("actuator", 2)
    magnitude = 1.1 * isolability(None, analysis=manip_analysis, warn=False).isolation_magnitude(fm.label)
    with np.errstate(divide="raise", invalid="raise"):
        t = faulty_target(manipulator.model, manip_analysis, fm, magnitude, 14)
    assert t.converged and t.iterations == 1 and t.coverage == t.facet_coverage < 1e-12
    np.testing.assert_array_equal(t.point, _start(manipulator.model, manip_analysis, fm, magnitude, 14)[4])
    tiny = np.array([-5.3e-275, -7.4e-276])
    assert np.linalg.norm(tiny) == 0.0                     # the plain division would divide by zero
    u = _unit(tiny)
    assert np.linalg.norm(u) == pytest.approx(1.0) and np.all(np.sign(u) == np.sign(tiny))
    np.testing.assert_array_equal(_unit(np.array([3.0, -4.0])), [0.6, -0.8])
    np.testing.assert_allclose(_unit(np.array([3e200, -4e200])), [0.6, -0.8], rtol=1e-15)


@pytest.fixture(scope="module")
def tri3():
    sc = load_scenario("scenarios/tri3.toml")
    return sc, analyse(sc.model, sc.alpha)


def test_sampled_faulty_target_in_three_outputs_is_harder_and_realised(tri3):
    # n_y = 3: Frank-Wolfe on the importance-sampled coverage.  The point is kept only
    # when an independent sample finds it at least as hard as the facet-normal point.
    sc, an = tri3
    steps = sc.simulation.steps
    gains = []
    for fm in an.faults:
        if not fm.simulable:
            continue
        t = faulty_target(sc.model, an, fm, fm.mdf, steps)
        assert t.method == "sampled" and not t.converged
        assert t.coverage >= t.facet_coverage > 0 and t.coverage_error < 0.1 * t.coverage
        assert abs(t.weights.sum() - 1) < 1e-12 and np.all(t.weights > 0)
        gains.append(t.coverage / t.facet_coverage)
        from fdsim.simulation.engine import FaultInjection
        plan = make_plan(sc.model, an, steps=steps, disturbance="worst", fault=FaultInjection(fm.kind, fm.index, fm.mdf))
        x = _realised(sc.model, an, steps, plan.worst_signs, plan.worst_init)
        np.testing.assert_allclose(x, t.point, rtol=0, atol=1e-9 * np.abs(an.R_z.generators).sum())
    assert max(gains) > 2.0            # f1: about 4 times the miss probability of the facet-normal point


def test_sampled_coverage_agrees_with_the_spherical_radial_rule(tri3):
    # The sampled objective against the independent numerical coverage (fdsim.analysis.coverage),
    # with a negative control: the same samples without their likelihood ratios.
    from fdsim.simulation.adversary import _prepared, _SampledCoverage

    sc, an = tri3
    gp = _prepared(an)
    for label in ("f1", "s1"):
        fm = next(f for f in an.faults if f.label == label)
        p = faulty_target(sc.model, an, fm, fm.mdf, sc.simulation.steps).point + fm.direction * fm.mdf
        exact = gp.coverage(p)
        cov = _SampledCoverage(an, p, 20000, 7)
        v, se = cov.value(p)
        assert abs(v - float(exact.value[0])) <= 3 * se + float(exact.error[0]), (label, v, se, exact)
        cov.weights = np.ones_like(cov.weights)
        wrong, _ = cov.value(p)
        assert abs(wrong - float(exact.value[0])) > 100 * (3 * se + float(exact.error[0]))
