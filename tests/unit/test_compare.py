"""Comparison methods: the bounded-only set-based detector and the chi-square tests.

Layers: closed forms and exact identities first (zero Gaussian part, zero
bounded part, filterpy against the DARE), then paired-draw properties of the
engine, then seeded statistical checks with explicit binomial bounds, then the
command line and bad input.
"""
from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import linalg, stats

from fdsim import cli
from fdsim.methods import compare as cp
from fdsim.methods import paired as pp
from fdsim.analysis.core import analyse
from fdsim.errors import FdsimError, ScenarioError
from fdsim.model.linear import make_model
from fdsim.simulation.engine import FaultInjection, make_plan, run, simulate_block
from fdsim.stats import Verdict, clopper_pearson
from fdsim.study.core import DETECTOR_BUILDERS, config_seed, hybrid_detector, options_from_scenario
from fdsim.sets.zonotope import Zonotope

VEH = str(Path(__file__).resolve().parents[2] / "scenarios" / "vehicle.toml")


def _binomial_ok(k: int, n: int, p: float, z: float = 3.89) -> bool:
    """``|k - n p| <= z sqrt(n p (1 - p))`` (z = 3.89: two-sided 1e-4)."""
    return abs(k - n * p) <= z * math.sqrt(n * p * (1 - p))


def _gaussian_only(make_random_model, seed=3, **kw):
    rng = np.random.default_rng(seed)
    return make_random_model(rng, 3, 2, W_z=Zonotope.point(np.zeros(3)), V_z=Zonotope.point(np.zeros(2)), **kw)


def _bounded_only(make_random_model, seed=4, **kw):
    rng = np.random.default_rng(seed)
    return make_random_model(rng, 3, 2, Q_w=np.zeros((3, 3)), Q_v=np.zeros((2, 2)), **kw)


# ------------------------------------------------------------ exact layers
@pytest.mark.parametrize("means", [False, True])
def test_zero_gaussian_part_bounded_equals_hybrid(make_random_model, means):
    """With Q_w = Q_v = 0 the boxes are points: R_b = R and the MDFs coincide."""
    m = _bounded_only(make_random_model, means=means, centres=means)
    hy = analyse(m, 0.05)
    bo = cp.bounded_only_analysis(m, 0.05, kappa=3.0)
    np.testing.assert_allclose(bo.R.center, hy.R.center, atol=1e-12)
    D = np.random.default_rng(0).standard_normal((64, 2))
    np.testing.assert_allclose(bo.R.support(D), hy.R.support(D), rtol=1e-10, atol=1e-14)
    for fh, fb in zip(hy.faults, bo.faults):
        assert fh.label == fb.label
        assert fb.mdf == pytest.approx(fh.mdf, rel=1e-10)
    # Same decisions on the same residuals.
    plan = make_plan(m, hy, steps=20, fault=FaultInjection("actuator", 1, hy.faults[0].mdf))
    dh = hybrid_detector(hy)
    db = cp.bounded_detector(bo)
    res = run(plan, [dh, db], 2000, 11, jobs=1)
    np.testing.assert_array_equal(res["hybrid"].alarms, res["bounded"].alarms)
    np.testing.assert_array_equal(res["hybrid"].first_isolation, res["bounded"].first_isolation)


def test_bounded_sets_scale_with_kappa(make_random_model):
    """Zero bounded part and zero means: R_b is linear in kappa, so are the MDFs;
    the augmented inputs are exactly [W_z x box(kappa sigma_w)]."""
    m = _gaussian_only(make_random_model)
    a3 = cp.bounded_only_analysis(m, 0.05, kappa=3.0)
    a6 = cp.bounded_only_analysis(m, 0.05, kappa=6.0)
    for f3, f6 in zip(a3.faults, a6.faults):
        assert f6.mdf == pytest.approx(2 * f3.mdf, rel=1e-9)
    np.testing.assert_allclose(a3.W_g_box.generators, 3 * np.diag(np.sqrt(np.diag(m.Q_w))))
    aug = a3.model
    assert aug.E_z.shape == (3, 3 + 3) and aug.W_z.n_generators == 3
    assert np.all(aug.Q_w == 0) and np.all(aug.Q_v == 0)
    assert a3.R_g.n_generators == 0 and a3.source_model is m


def test_bounded_analysis_is_cached(vehicle):
    a = cp.cached_bounded_analysis(vehicle, 3.0)
    assert cp.cached_bounded_analysis(vehicle, 3) is a
    assert cp.cached_bounded_analysis(vehicle, 2.0) is not a
    assert a.kappa == 3.0 and a.source_model is vehicle.model


def test_registered_builders_give_the_comparison_detectors(vehicle, vehicle_analysis):
    """Only the stateless methods are registered for the study; each builder
    gives the detector of this module for the scenario and the options."""
    assert set(DETECTOR_BUILDERS) == {"bounded", "chi2", "chi2-gauss-only"}
    opts = options_from_scenario(vehicle, power=False, kappa=2.0, disturbances=("vertex",),
                                 methods=("hybrid", "bounded", "chi2"))
    bo = DETECTOR_BUILDERS["bounded"](vehicle, vehicle_analysis, opts)
    assert bo.name == "bounded"
    R_b = cp.cached_bounded_analysis(vehicle, 2.0).R
    half = np.abs(R_b.generators).sum(axis=1)[:, None]
    r = R_b.center[:, None] + np.random.default_rng(2).uniform(-1.5, 1.5, (2, 4000)) * half
    np.testing.assert_array_equal(bo.inside(r), R_b.contains(r.T))
    assert 0.1 < bo.inside(r).mean() < 0.9
    for name, bounded in (("chi2", "vertex"), ("chi2-gauss-only", None)):
        d = DETECTOR_BUILDERS[name](vehicle, vehicle_analysis, opts)
        mo = cp.residual_moments(vehicle.model, None, bounded)
        assert isinstance(d, cp.Chi2Detector) and d.name == name
        np.testing.assert_allclose(d.S, mo.S, rtol=1e-12)
        np.testing.assert_allclose(d.mean, mo.mean, rtol=1e-12, atol=1e-15)
        assert d.threshold == pytest.approx(stats.chi2.ppf(1 - vehicle.alpha, 2), rel=1e-12)


def test_kalman_gain_filterpy_equals_dare(vehicle, make_random_model):
    for m in (vehicle.model, _gaussian_only(make_random_model, seed=7)):
        for bounded in (None, "uniform"):
            K_dare = cp.kalman_gain_dare(m, bounded)
            K_fp = cp.kalman_gain_filterpy(m, bounded)
            assert np.max(np.abs(K_fp - K_dare)) <= 1e-8 * max(1.0, np.max(np.abs(K_dare)))
            # The DARE itself: P = A P A^T - A P C^T (C P C^T + R)^-1 C P A^T + Q.
            Q, R = cp.kalman_covariances(m, bounded)
            P = linalg.solve_discrete_are(m.A.T, m.C.T, Q, R)
            np.testing.assert_allclose(K_dare, m.A @ P @ m.C.T @ np.linalg.inv(m.C @ P @ m.C.T + R), rtol=1e-12)
            assert np.max(np.abs(np.linalg.eigvals(m.A - K_dare @ m.C))) < 1


def test_residual_moments_agree_with_theorem_4_1(make_random_model):
    """Scenario gain, bounded part ignored: (mu, Q) of (10); moment-matched: the
    mean moves to mu + centre(R_z) (the bounded centre)."""
    rng = np.random.default_rng(12)
    m = make_random_model(rng, 3, 2, centres=True, means=True)
    an = analyse(m, 0.05)
    g = cp.residual_moments(m, None, None)
    np.testing.assert_allclose(g.mean, an.gaussian.mu, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(g.S, an.gaussian.Q, rtol=1e-12, atol=1e-15)
    u = cp.residual_moments(m, None, "uniform")
    np.testing.assert_allclose(u.mean, an.gaussian.mu + an.R_z.center, rtol=1e-10, atol=1e-14)
    v = cp.residual_moments(m, None, "vertex")
    np.testing.assert_allclose(v.S - g.S, 3 * (u.S - g.S), rtol=1e-10, atol=1e-15)


def test_kalman_gain_gives_smallest_innovation_covariance(vehicle):
    """The Kalman predictor minimises the stationary innovation covariance."""
    m = vehicle.model
    S_L = cp.residual_moments(m, None, None).S
    S_K = cp.residual_moments(m, cp.kalman_gain_dare(m), None).S
    assert np.all(np.linalg.eigvalsh(S_L - S_K) >= -1e-15)


# ------------------------------------------------------------ paired draws
class _Recorder:
    """Records every residual it is shown (single block, jobs=1)."""

    labels = ("healthy", "unknown", "ambiguous")
    can_isolate = False

    def __init__(self, name):
        self.name, self.seen = name, []

    def inside(self, r):
        self.seen.append(np.array(r))
        return np.ones(r.shape[1], dtype=bool)

    def decide(self, r, inside):
        return np.zeros(r.shape[1], dtype=np.int64)


def test_same_seed_same_noise_for_every_method(vehicle, vehicle_analysis):
    sc, an = vehicle, vehicle_analysis
    opts = options_from_scenario(sc, runs=1500, steps=30, power=False, methods=("hybrid", "bounded", "chi2"))
    dets = pp.comparison_detectors(sc, an, opts)
    assert [d.name for d in dets] == ["hybrid", "bounded", "chi2", "chi2-gauss-only", "chi2-kalman",
                                      "chi2-kalman-gauss-only"]
    plan = make_plan(sc.model, an, steps=30, fault=FaultInjection("sensor", 1, an.faults[2].mdf))
    seed = config_seed(sc.simulation.seed, "paired-test")
    a, b = _Recorder("a"), _Recorder("b")
    pr = pp.run_paired(plan, [a, *dets, b], 1500, seed, jobs=1)
    assert len(a.seen) == 30
    for ra, rb in zip(a.seen, b.seen):
        np.testing.assert_array_equal(ra, rb)
    # ... and they are the residuals the engine draws for this seed.
    _, rec = simulate_block(plan, [], np.random.SeedSequence(seed).spawn(1)[0], 1500, record=True)
    np.testing.assert_array_equal(np.stack(a.seen), rec["r"])
    # Adding methods changes no method's counts: each alone gives the same tallies.
    for d in dets[:3]:
        alone = run(plan, [d], 1500, seed, jobs=2)[d.name]
        np.testing.assert_array_equal(alone.alarms, pr.counts[d.name].alarms)
        np.testing.assert_array_equal(alone.first_detection, pr.counts[d.name].first_detection)
    # Per-run delays agree with the histogram of first detections.
    h = pr.detection_delay["hybrid"]
    c = pr.counts["hybrid"]
    assert np.count_nonzero(np.isinf(h)) == c.first_detection[-1]
    assert np.bincount(h[np.isfinite(h)].astype(int) - 1, minlength=c.first_detection.size - 1).tolist() == \
        c.first_detection[:-1].tolist()
    # ... and the per-run isolation delays with the histogram of first isolations (the engine
    # labels only the runs still waiting for theirs; the probe records those).
    g = pr.isolation_delay["hybrid"]
    assert np.count_nonzero(np.isfinite(g)) > 10 and np.count_nonzero(np.isinf(g)) == c.first_isolation[-1]
    assert np.bincount(g[np.isfinite(g)].astype(int) - 1, minlength=c.first_isolation.size - 1).tolist() == \
        c.first_isolation[:-1].tolist()


def test_isolation_tally_equals_labelling_every_run_at_every_step(vehicle, vehicle_analysis):
    # The engine labels, at each faulty step, only the runs outside R that are not yet
    # isolated; a detector without decide_rows is labelled whole at every step.  Same counts.
    an = vehicle_analysis

    class Whole:
        def __init__(self, d):
            self.d, self.name, self.labels, self.can_isolate = d, d.name, d.labels, d.can_isolate

        def inside(self, r):
            return self.d.inside(r)

        def decide(self, r, inside):
            return self.d.decide(r, inside)

    det = hybrid_detector(an)
    for f in an.faults:
        plan = make_plan(vehicle.model, an, steps=30, fault=FaultInjection(f.kind, f.index, 1.2 * f.mdf))
        fast, whole = run(plan, [det], 3000, 4, jobs=1)["hybrid"], run(plan, [Whole(det)], 3000, 4, jobs=1)["hybrid"]
        assert fast.first_isolation[:-1].sum() > 0
        np.testing.assert_array_equal(fast.first_isolation, whole.first_isolation)
        np.testing.assert_array_equal(fast.final_decision, whole.final_decision)


def test_run_paired_does_not_depend_on_jobs(vehicle, vehicle_analysis):
    sc, an = vehicle, vehicle_analysis
    opts = options_from_scenario(sc, runs=10, power=False, methods=("hybrid", "chi2"))
    dets = pp.comparison_detectors(sc, an, opts)
    plan = make_plan(sc.model, an, steps=15, fault=FaultInjection("actuator", 1, an.faults[0].mdf))
    p1 = pp.run_paired(plan, dets, 9000, 5, jobs=1)
    p2 = pp.run_paired(plan, dets, 9000, 5, jobs=2)
    for d in dets:
        np.testing.assert_array_equal(p1.detection_delay[d.name], p2.detection_delay[d.name])
        np.testing.assert_array_equal(p1.counts[d.name].alarms, p2.counts[d.name].alarms)


def test_kalman_variant_needs_per_block_state(vehicle):
    d = cp.chi2_detector(vehicle.model, 0.05, "chi2-kalman")
    with pytest.raises(cp.ComparisonError, match="keeps a filter state per run; evaluate it with"):
        d.inside(np.zeros((2, 3)))


# ------------------------------------------------------- seeded statistics
def _healthy_alarms(model, det, runs, seed, steps=40, disturbance="uniform"):
    an = analyse(model, 0.05)
    plan = make_plan(model, an, steps=steps, disturbance=disturbance)
    return pp.run_paired(plan, [det], runs, seed, jobs=2).counts[det.name].alarms[-1]


@pytest.mark.parametrize("variant", ["chi2", "chi2-kalman-gauss-only"])
def test_chi2_false_alarm_equals_alpha_under_gaussian_noise(make_random_model, variant):
    """Zero bounded part, stationary start: the per-step alarm count at K is
    Binomial(N, alpha) exactly, so it lies within 3.89 binomial sd of N alpha."""
    m = _gaussian_only(make_random_model, means=True)
    alpha, runs = 0.05, 8000
    det = cp.chi2_detector(m, alpha, variant, "uniform")
    k = int(_healthy_alarms(m, det, runs, 101))
    assert _binomial_ok(k, runs, alpha), (k, runs * alpha)


def test_chi2_negative_control_wrong_covariance(make_random_model):
    """S scaled by 0.5: the statistic doubles and the rate becomes
    P(chi2_2 > q / 2), far from alpha; the binomial check must see it."""
    m = _gaussian_only(make_random_model, means=True)
    alpha, runs = 0.05, 8000
    good = cp.chi2_detector(m, alpha, "chi2-gauss-only")
    bad = cp.Chi2Detector.from_moments("chi2-bad", good.mean, 0.5 * good.S, alpha)
    k = int(_healthy_alarms(m, bad, runs, 101))
    expected = stats.chi2.sf(good.threshold / 2, 2)
    assert not _binomial_ok(k, runs, alpha)
    assert _binomial_ok(k, runs, expected)


@pytest.mark.parametrize("disturbance", ["uniform", "vertex"])
def test_residual_moments_match_simulation(make_random_model, disturbance):
    """The moment-matched S is the covariance of the simulated hybrid residual;
    ignoring the bounded part is visibly wrong (negative control)."""
    rng = np.random.default_rng(9)
    m = make_random_model(rng, 3, 2, w_radius=0.1, v_radius=1.5, centres=True, means=True)
    an = analyse(m, 0.05)
    plan = make_plan(m, an, steps=25, disturbance=disturbance)
    _, rec = simulate_block(plan, [], np.random.SeedSequence(17), 8000, record=True)
    r = rec["r"][-1]
    mo = cp.residual_moments(m, None, disturbance)
    emp = np.cov(r)
    err = np.linalg.norm(emp - mo.S) / np.linalg.norm(mo.S)
    assert err < 0.06, err
    np.testing.assert_allclose(r.mean(axis=1), mo.mean, atol=4 * np.sqrt(np.diag(mo.S) / 8000).max())
    g = cp.residual_moments(m, None, None)
    assert np.linalg.norm(emp - g.S) / np.linalg.norm(g.S) > 0.2
    # v_k enters e_{k+1} and r_k: cov(r_{k+1}, r_k) = C (A_K P C^T - K Sigma_v).
    r0 = rec["r"][-2]
    lag1 = (r - r.mean(axis=1, keepdims=True)) @ (r0 - r0.mean(axis=1, keepdims=True)).T / (r.shape[1] - 1)
    pred = m.C @ mo.lag1_cross
    no_cross = m.C @ m.A_cl @ mo.P @ m.C.T          # the cross term forgotten (negative control)
    scale = np.linalg.norm(pred)
    assert np.linalg.norm(lag1 - pred) < 0.08 * scale
    assert np.linalg.norm(lag1 - no_cross) > 0.25 * scale


def test_kalman_refilter_gives_the_kalman_innovation(make_random_model):
    """The innovation re-filtered from the scenario residual has the stationary
    covariance of the Kalman predictor's innovation (not that of L's residual)."""
    m = _gaussian_only(make_random_model, seed=5)
    det = cp.chi2_detector(m, 0.05, "chi2-kalman-gauss-only")
    an = analyse(m, 0.05)
    plan = make_plan(m, an, steps=40)
    _, rec = simulate_block(plan, [], np.random.SeedSequence(3), 8000, record=True)
    blk = det.fresh()
    for k in range(40):
        r = rec["r"][k]
        innov = r - det.C @ blk.d if blk.d is not None else r
        blk.inside(r)
    S_K = det.test.S
    S_L = cp.residual_moments(m, None, None).S
    emp = np.cov(innov)
    assert np.linalg.norm(emp - S_K) / np.linalg.norm(S_K) < 0.06
    assert np.linalg.norm(S_L - S_K) / np.linalg.norm(S_K) > 0.1


def test_bounded_only_has_no_guarantee(vehicle, vehicle_analysis):
    """With a small kappa the boxes are too small and the bounded-only method's
    false-alarm rate exceeds alpha: the Monte Carlo shows the actual rate."""
    bo = cp.bounded_only_analysis(vehicle.model, vehicle.alpha, kappa=0.5, mrpi_rtol=vehicle.mrpi_rtol)
    det = cp.bounded_detector(bo)
    plan = make_plan(vehicle.model, vehicle_analysis, steps=30)
    c = pp.run_paired(plan, [det], 4000, 8, jobs=2).counts["bounded"]
    lo, _ = clopper_pearson(int(c.alarms[-1]), c.runs, 0.99)
    assert lo > vehicle.alpha


# ------------------------------------------------------ comparison table
def test_comparison_table_and_claim(vehicle, vehicle_analysis):
    sc, an = vehicle, vehicle_analysis
    # The at-MDF isolation rule (isolation = "at-mdf"); the swept rule is the next test.
    opts = options_from_scenario(sc, runs=1500, steps=40, power=False, disturbances=("uniform",),
                                 methods=("hybrid", "bounded", "chi2"), isolation="at-mdf")
    res = pp.run_comparison(sc, an, opts)
    t = res.table
    assert set(pp.COLUMNS) == set(t.columns)
    assert set(t["magnitude_basis"]) == {"hybrid_mdf", "bounded_mdf"}
    assert len(t) == 4 * 2 * 6
    bo = res.bounded
    for f in an.faults:
        rows = t[t["fault"] == f.label]
        hyb = rows[rows["magnitude_basis"] == "hybrid_mdf"]
        assert np.allclose(hyb["magnitude"], f.mdf)
        assert rows[rows["method"] == "bounded"]["mdf"].iloc[0] == pytest.approx(bo.fault(f.kind, f.index).mdf)
        assert rows[rows["method"].str.startswith("chi2")]["mdf"].isna().all()
        assert rows[rows["method"].str.startswith("chi2")]["mean_isolation_delay"].isna().all()
        assert rows[rows["method"] == "hybrid"]["hybrid_earlier_fraction"].isna().all()
    # One healthy run per method: the same false-alarm rate on every row of a method.
    assert (t.groupby("method")["steady_false_alarm_rate"].nunique() == 1).all()
    claim = pp.paper_claim(t, an, bo)
    assert claim.mdf.verdict is Verdict.HOLDS
    assert all(m.ratio < 1 and m.verdict is Verdict.HOLDS for m in claim.mdf.checks)
    # Detection, paired run by run (seed of the scenario, 1500 runs, K = 40):
    # faster at the hybrid MDFs and for the actuator faults at the bounded MDFs;
    # no difference for the sensor faults at the bounded MDFs, where both methods
    # detect at the first faulty step in every run.
    det = {(d.fault, d.magnitude_basis): d for d in claim.detection.checks}
    assert len(det) == 8
    faster = {(f, "hybrid_mdf") for f in ("f1", "f2", "s1", "s2")} | {("f1", "bounded_mdf"), ("f2", "bounded_mdf")}
    for key, d in det.items():
        if key in faster:
            assert d.verdict is Verdict.HOLDS and d.later == 0 and d.earlier > 0, (key, d)
        else:
            assert d.no_difference and d.verdict is Verdict.INCONCLUSIVE and d.test is None, (key, d)
            assert d.hybrid_mean == d.bounded_mean == 1.0
    assert claim.detection.verdict is Verdict.HOLDS
    # Isolation: at the bounded MDF of s2 the fault lies beyond the hybrid faulty
    # sets (never isolated), while bounded-only isolates it in some runs.
    iso = {(d.fault, d.magnitude_basis): d for d in claim.isolation.checks}
    slow = iso[("s2", "bounded_mdf")]
    assert slow.verdict is Verdict.VIOLATED and slow.earlier == 0 and slow.later > 0
    assert claim.isolation.verdict is Verdict.VIOLATED
    assert claim.verdict is Verdict.VIOLATED
    # The paired columns are counts / runs: the checks recover them exactly.
    for (f, basis), d in det.items():
        row = t[(t["fault"] == f) & (t["magnitude_basis"] == basis) & (t["method"] == "bounded")].iloc[0]
        assert d.earlier == round(row["hybrid_earlier_fraction"] * 1500)
        assert d.level == pytest.approx(1 - 0.01 / 8)
    # One slower configuration does not sink the other parts: the text gives one line per part.
    text = claim.statement
    assert "MDF smaller: holds (smaller for 4 of 4 faults" in text
    assert ("detection faster: holds (faster in 6, slower in 0, no difference in 2, undecided in 0 of 8 paired "
            "configurations)") in text
    assert "isolation faster: violated" in text and "slower at s2 at the bounded MDF" in text
    assert "does NOT hold" not in text


def test_swept_isolation_at_the_bounded_mdf(vehicle, vehicle_analysis):
    """Under the swept rule a fault of the bounded-only MDF's size stays in the hybrid's
    swept sets: s2 there is no longer isolated later by the hybrid (at-MDF rule: the
    previous test), and the explanation of the at-MDF rule is not given."""
    opts = options_from_scenario(vehicle, runs=1500, steps=40, power=False, disturbances=("uniform",),
                                 methods=("hybrid", "bounded"))
    assert opts.isolation == "swept"
    res = pp.run_comparison(vehicle, vehicle_analysis, opts)
    iso = {(d.fault, d.magnitude_basis): d for d in res.claim.isolation.checks}
    s2 = iso[("s2", "bounded_mdf")]
    assert s2.verdict is Verdict.HOLDS and s2.earlier > s2.later, s2
    assert "beyond the hybrid faulty sets" not in res.claim.statement


def test_chi2_false_alarm_exceeds_alpha_under_the_worst_case(vehicle, vehicle_analysis):
    """The adversary keeps the bounded residual at a vertex of R_z: the residual
    is no longer the moment-matched Gaussian and the chi-square rate is above
    alpha (lower Clopper-Pearson bound > alpha), while the hybrid detector, on
    the same runs, stays below it (Theorem 5.2)."""
    sc, an = vehicle, vehicle_analysis
    chi2 = cp.chi2_detector(sc.model, sc.alpha, "chi2", "worst")
    plan = make_plan(sc.model, an, steps=sc.simulation.steps, disturbance="worst")
    counts = pp.run_paired(plan, [hybrid_detector(an), chi2], 4000, 8, jobs=2).counts
    lo, _ = clopper_pearson(int(counts["chi2"].alarms[-1]), counts["chi2"].runs, 0.99)
    assert lo > sc.alpha, (counts["chi2"].alarms[-1], lo)
    _, hi = clopper_pearson(int(counts["hybrid"].alarms[-1]), counts["hybrid"].runs, 0.99)
    assert hi <= sc.alpha, (counts["hybrid"].alarms[-1], hi)




# --------------------------------------------------------------- bad input
@pytest.mark.parametrize("kappa, shown", [(0, "0"), (-1.5, "-1.5"), (float("nan"), "nan"), (float("inf"), "inf"),
                                          ("three", "'three'")])
def test_bad_kappa(vehicle, kappa, shown):
    msg = re.escape(f"kappa must be a finite number > 0, got {shown}")
    with pytest.raises(cp.ComparisonError, match=msg):
        cp.bounded_only_analysis(vehicle.model, 0.05, kappa=kappa)
    if not isinstance(kappa, str):               # the study configuration: the scenario file's wording
        with pytest.raises(ScenarioError, match=r"^kappa must be (in \(0, inf\]|finite), got "):
            options_from_scenario(vehicle, kappa=kappa)
    assert issubclass(cp.ComparisonError, FdsimError) and issubclass(cp.ComparisonError, ValueError)


def test_unknown_method(vehicle, vehicle_analysis):
    with pytest.raises(ScenarioError, match="methods must be one of hybrid, bounded, chi2, chi2-gauss-only, got 'chi3'"):
        options_from_scenario(vehicle, methods=("hybrid", "chi3"))
    with pytest.raises(cp.ComparisonError, match="unknown method 'chi3'; expected one of chi2, chi2-gauss-only"):
        cp.chi2_detector(vehicle.model, 0.05, "chi3")
    with pytest.raises(cp.ComparisonError, match="disturbance must be one of uniform, vertex, worst, got 'gauss'"):
        cp.chi2_detector(vehicle.model, 0.05, "chi2", "gauss")


def _no_noise_on_y2(**kw):
    """y2 = 0 x: the second output carries no noise at all."""
    base = dict(A=np.diag([0.5, 0.3]), C=[[1.0, 0.0], [0.0, 0.0]], L=[[0.2, 0.0], [0.0, 0.0]],
                E_z=np.eye(2), F_z=[[0.5], [0.0]], W_z=Zonotope.box([0.01, 0.01]), V_z=Zonotope.box([0.01]),
                E_g=np.eye(2), F_g=[[1.0], [0.0]], Q_w=0.01 * np.eye(2), Q_v=[[0.01]])
    base.update(kw)
    return make_model(**base)


def test_singular_residual_covariance_names_the_output():
    m = _no_noise_on_y2()
    with pytest.raises(cp.ComparisonError, match=r"chi-square test 'chi2': the residual covariance is singular: "
                                                  r"output y2 has no noise"):
        cp.chi2_detector(m, 0.05, "chi2")
    with pytest.raises(cp.ComparisonError, match="measurement noise covariance is singular: output y2 has no"):
        cp.kalman_gain_dare(m)


def test_singular_residual_covariance_names_the_combination():
    m = _no_noise_on_y2(C=[[1.0, 0.0], [1.0, 0.0]], L=[[0.1, 0.1], [0.0, 0.0]], F_z=[[0.5], [0.5]],
                        F_g=[[1.0], [1.0]])
    with pytest.raises(cp.ComparisonError, match=r"singular \(rank 1 of 2\): the output combination "
                                                  r"0\.707 y1 - 0\.707 y2 has no noise"):
        cp.chi2_detector(m, 0.05, "chi2-gauss-only")


# ---------------------------------------------------------------- the CLI
def _run(capsys, *args):
    rc = cli.main(list(args))
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def test_cli_run_with_comparison(tmp_path, capsys):
    rc, out, err = _run(capsys, "run", VEH, "--runs", "2000", "--methods", "hybrid,bounded,chi2", "--no-power",
                        "--json", "--out", str(tmp_path))
    assert rc == 0, err
    doc = json.loads(out)
    fa = doc["false_alarm"]
    assert {e["method"] for e in fa} == {"hybrid", "bounded", "chi2"}
    assert {(e["method"], e["guaranteed"]) for e in fa} == {("hybrid", True), ("bounded", False), ("chi2", False)}
    path = tmp_path / "vehicle" / "comparison.csv"
    table = pd.read_csv(path)
    assert set(table["method"]) >= {"hybrid", "bounded", "chi2"}
    assert len(doc["comparison"]) == len(table)
    claim = doc["paper_claim"]
    assert set(claim["parts"]) == {"mdf", "detection", "isolation"}
    assert {p["verdict"] for p in claim["parts"].values()} <= {"holds", "violated", "inconclusive"}
    assert claim["verdict"] in {"holds", "violated", "inconclusive"} and "statement" in claim
    assert len(claim["parts"]["detection"]["checks"]) == 8
    assert doc["kappa"] == 3.0
    # The comparison's healthy run is the study's: same seed key, same rates.
    for e in fa:
        if e["disturbance"] == "uniform":
            rate = table[table["method"] == e["method"]]["steady_false_alarm_rate"].iloc[0]
            assert rate == pytest.approx(e["rate"], abs=1e-12)


def test_cli_text_output_and_kappa(tmp_path, capsys):
    rc, out, err = _run(capsys, "run", VEH, "--runs", "500", "--steps", "25", "--methods", "hybrid,bounded",
                        "--disturbance", "uniform", "--no-power", "--kappa", "2", "--verbose", "--out", str(tmp_path))
    assert rc == 0, err
    assert "Comparison (Fig. 8 style; disturbance uniform, kappa = 2" in out
    assert "Paper claim (Section 6.2) on vehicle, part by part" in out
    assert "MDF smaller: " in out and "detection faster: " in out and "isolation faster: " in out
    assert (tmp_path / "vehicle" / "comparison.csv").is_file()


@pytest.mark.parametrize("args, message", [
    (["--kappa", "0"], "fdsim: error: --kappa must be in (0, inf], got 0"),
    (["--kappa", "nan"], "fdsim: error: --kappa must be finite, got nan"),
    (["--kappa", "-2"], "fdsim: error: --kappa must be in (0, inf], got -2"),
    (["--kappa", "big"], "fdsim: error: --kappa must be a number, got 'big'"),
    (["--methods", "hybrid,foo"], "fdsim: error: --methods must be one of hybrid, bounded, chi2, chi2-gauss-only, got 'foo'"),
])
def test_cli_bad_input_one_line(tmp_path, capsys, args, message):
    rc, out, err = _run(capsys, "run", VEH, "--runs", "100", "--no-power", "--out", str(tmp_path), *args)
    assert rc == 2
    assert err.strip() == message
    assert not (tmp_path / "vehicle").exists()


@pytest.mark.parametrize("kappa", [0.5, 3.0])
def test_the_bounded_set_alone_is_the_analysis_set(manipulator, kappa):
    """The threshold sweep takes R_b at every kappa of its grid without the MDFs
    (cp.bounded_only_set): the very set the full bounded-only analysis finds, and not
    the set of another kappa."""
    sc = manipulator
    an = cp.bounded_only_analysis(sc.model, sc.alpha, kappa, sc.mrpi_rtol, sc.confidence_set, sc.mdf_method)
    alone = cp.bounded_only_set(sc.model, sc.alpha, kappa, sc.mrpi_rtol, sc.confidence_set)
    assert np.array_equal(alone.center, an.R.center) and np.array_equal(alone.generators, an.R.generators)
    other = cp.bounded_only_set(sc.model, sc.alpha, 2 * kappa, sc.mrpi_rtol, sc.confidence_set)
    assert not np.array_equal(other.generators, an.R.generators)
