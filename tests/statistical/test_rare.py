"""Importance sampling of the steady false-alarm rate (fdsim.simulation.rare).

Layers: the closed forms (noise map covariance = Q, the tilted mean on the
facet, E_q[w] = 1, the weight bound on the alarm set), an exact probability
(a model whose bounded part is negligible, so P(alarm) = 1 - P(box)), agreement
with plain Monte Carlo where it is feasible, the verdict at alpha = 1e-6 and
negative controls with a shrunk R_g.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from fdsim.analysis import analyse
from fdsim.errors import SimulationError
from fdsim.sets.zonotope import Zonotope
from fdsim.simulation.detectors import SetDetector
from fdsim.simulation.engine import FaultInjection, make_plan, run
from fdsim.simulation.rare import (MIN_ESS, bernstein_interval, build_mixture, estimate_false_alarm, estimate_miss,
                                   simulate_is_block, summarise)
from fdsim.stats import Verdict, clopper_pearson

DISTS = ("uniform", "vertex", "worst")


_CACHE: dict = {}


def _setup(sc, alpha, steps, dist, scale=1.0):
    key = (sc.name, alpha, scale)
    if key not in _CACHE:
        an = analyse(sc.model, alpha, sc.confidence_set, sc.mrpi_rtol, sc.mdf_method, gaussian_scale=scale)
        _CACHE[key] = an, SetDetector.from_sets("hybrid", an.R, an.faults)
    an, det = _CACHE[key]
    return an, det, make_plan(sc.model, an, steps=steps, disturbance=dist)


@pytest.fixture(scope="module", params=["vehicle", "manipulator"])
def scenario(request, vehicle, manipulator):
    return {"vehicle": vehicle, "manipulator": manipulator}[request.param]


def test_noise_map_covariance_is_the_stationary_Q(scenario):
    """G G^T of the stacked noises (initial error and every step) equals Q of (10)."""
    an, _, plan = _setup(scenario, 1e-6, 40, "worst")
    mix = build_mixture(plan, an)
    Q = an.gaussian.Q
    assert np.allclose(mix.covariance, Q, rtol=1e-9, atol=1e-12 * np.abs(Q).max())


def test_shift_is_minimum_norm_and_puts_the_mean_on_the_facet(scenario):
    """For every component: |m| = t, and a^T G m = t sigma (the mean of a^T g sits on the facet)."""
    an, _, plan = _setup(scenario, 1e-6, 30, "uniform")
    mix = build_mixture(plan, an)
    J = mix.n_components
    m_steps = mix.step_shift[:, :, :J]                       # (K, p_g, J)
    norm2 = (m_steps ** 2).sum(axis=(0, 1)) + (mix.init_shift[:, :J] ** 2).sum(axis=0)
    assert np.allclose(np.sqrt(norm2), mix.t, rtol=1e-9)
    Gm = np.einsum("kij,kjc->ic", mix.G_steps, m_steps) + mix.G_init @ mix.init_shift[:, :J]
    assert np.allclose(np.einsum("ci,ic->c", mix.normals, Gm), mix.t * mix.sigma, rtol=1e-9)
    assert np.all(mix.step_shift[:, :, J] == 0) and np.all(mix.init_shift[:, J] == 0)


@pytest.mark.parametrize("dist, steps", [("vertex", 25), ("uniform", 25), ("uniform", 3)])
def test_recorded_runs_have_the_tilted_means_and_weights_average_to_one(vehicle, dist, steps):
    """Simulated, not computed: under component j the Gaussian part g has mean
    (t_j / sigma_j) Q a_j, untilted mean 0; the bounded part v = sum_k B_k xi_k of the
    components aimed at a facet of R has mean sum_k B_k m(beta_jk) (the tilted means of
    the draws), 1/2 each untilted; and E_q[w] = 1 (exact likelihood ratio)."""
    an, det, plan = _setup(vehicle, 1e-6, 25, dist)
    if steps < plan.steps:                                          # K = 3: every step's draws count in v
        plan = make_plan(vehicle.model, an, steps=steps, onset=steps - 1, disturbance=dist)
    mix = build_mixture(plan, an)
    assert mix.joint is not None and mix.joint.sum() > 0 and not mix.joint[mix.box].any()
    _, rec = simulate_is_block(plan, det, mix, np.random.SeedSequence(7), 60000, record=True)
    g, v, comp, w = rec["g"], rec["v"], rec["component"], np.exp(rec["log_weight"])
    Q = an.gaussian.Q
    sd = np.sqrt(np.diag(Q))
    B = mix.B_steps
    sdv = np.sqrt(np.einsum("kyl,kyl->y", B, B) / 4.0)             # a bounded draw's sd is at most 1/2
    checked = 0
    for j in range(mix.n_components + 1):
        sel = comp == j
        if sel.sum() < 300:
            assert j < mix.n_components and not mix.box[j]          # only facet components can be that rare
            continue
        checked += 1
        want = np.zeros(2) if j == mix.n_components else (mix.t[j] / mix.sigma[j]) * Q @ mix.normals[j]
        se = sd / math.sqrt(sel.sum())
        assert np.all(np.abs(g[:, sel].mean(axis=1) - want) <= 5 * se), j
        beta = mix.bounded_tilt[:, :, j]
        xi_mean = 1.0 / (1.0 + np.exp(-beta)) if dist == "vertex" else np.where(
            np.abs(beta) < 1e-9, 0.5, 1.0 / -np.expm1(-np.where(beta == 0, 1.0, beta)) - 1.0 / np.where(beta == 0, 1.0, beta))
        want_v = np.einsum("kyl,kl->y", B, xi_mean)
        assert np.all(np.abs(v[:, sel].mean(axis=1) - want_v) <= 5 * sdv / math.sqrt(sel.sum())), j
    assert checked >= mix.box.sum() + 2                              # the box, the untilted, a facet or more
    # w is bounded by 1/pi_0 = 10 and E_q[w] = 1; its standard error here is about 0.01.
    assert w.max() <= 1 / mix.defensive + 1e-12
    assert abs(w.mean() - 1.0) <= 5 * w.std() / math.sqrt(w.size)


def test_alarm_weights_respect_the_bound(scenario):
    """Every alarm run's weight is below the a-priori bound b (about 8 alpha)."""
    alpha = 1e-6
    for dist in DISTS:
        an, det, plan = _setup(scenario, alpha, 20, dist)
        mix = build_mixture(plan, an)
        assert mix.weight_bound_source == "box facets of R_g"
        assert mix.weight_bound < 10 * alpha
        _, rec = simulate_is_block(plan, det, mix, np.random.SeedSequence(3), 4000, record=True)
        assert rec["alarm"].sum() > 500          # the tilt does reach the boundary
        assert np.exp(rec["log_weight"][rec["alarm"]]).max() <= mix.weight_bound


def test_exact_probability_of_a_model_with_negligible_bounded_part(vehicle, rebuild_model):
    """With W_z, V_z of radius 1e-12, R = R_g up to 1e-12 and P(alarm) = 1 - P(box),
    known in closed form (Theorem 5.1).  The estimate must find it within its intervals
    and within 6% (the CLT half-width is about 2%)."""
    m = rebuild_model(vehicle.model, W_z=Zonotope.box([1e-12, 1e-12]), V_z=Zonotope.box([1e-12, 1e-12]))
    for alpha in (1e-4, 1e-6):
        an = analyse(m, alpha)
        exact = 1.0 - an.confidence.probability
        det = SetDetector.from_sets("hybrid", an.R, an.faults)
        plan = make_plan(m, an, steps=15, disturbance="uniform")
        est = estimate_false_alarm(plan, det, 40000, 11, analysis=an, alpha=alpha)
        assert est.ci_low <= exact <= est.ci_high
        assert est.clt_low <= exact <= est.clt_high
        assert abs(est.rate / exact - 1) < 0.06
        assert est.verdict is Verdict.HOLDS


def _plain(plan, det, runs, seed, level=0.99):
    c = run(plan, [det], runs, seed)["hybrid"]
    k = int(c.alarms[-1])
    return k, clopper_pearson(k, c.runs, level)


def _agree(sc, alpha, dist, steps, runs_mc, runs_is, seed):
    an, det, plan = _setup(sc, alpha, steps, dist)
    est = estimate_false_alarm(plan, det, runs_is, seed, analysis=an, alpha=alpha)
    k, (lo, hi) = _plain(plan, det, runs_mc, seed + 1)
    # Both intervals are at 99%: they must overlap.
    assert est.ci_low <= hi and lo <= est.ci_high, (sc.name, alpha, dist, est, k, lo, hi)
    return est, k, lo, hi


@pytest.mark.parametrize("alpha", [1e-2, 1e-3])
def test_agrees_with_plain_monte_carlo_vehicle(vehicle, alpha):
    for dist in DISTS:
        est, k, lo, hi = _agree(vehicle, alpha, dist, 20, 200_000, 20_000, 5)
        assert est.verdict is Verdict.HOLDS


def test_agrees_with_plain_monte_carlo_manipulator(manipulator):
    """Sized down: worst case at both levels (no burn-in), the random models at 1e-2."""
    _agree(manipulator, 1e-2, "worst", 15, 200_000, 20_000, 6)
    _agree(manipulator, 1e-3, "worst", 15, 300_000, 20_000, 7)
    _agree(manipulator, 1e-2, "uniform", 12, 20_000, 4_000, 8)


def test_disagreement_is_detected():
    """Negative control of the agreement check: a weight off by a factor 3 (a
    plausible bug) is caught on the worst case, where plain MC sees hundreds of alarms."""
    from fdsim.model.scenario import load_scenario

    sc = load_scenario("scenarios/vehicle.toml")
    an, det, plan = _setup(sc, 1e-2, 20, "worst")
    mix = build_mixture(plan, an)
    blk = estimate_false_alarm(plan, det, 20000, 5, analysis=an, alpha=1e-2, mixture=mix)
    k, (lo, hi) = _plain(plan, det, 200_000, 6)
    assert blk.ci_low <= hi and lo <= blk.ci_high
    wrong = dataclasses.replace(blk, rate=3 * blk.rate, ci_low=3 * blk.ci_low, ci_high=3 * blk.ci_high)
    assert not (wrong.ci_low <= hi and lo <= wrong.ci_high)


@pytest.mark.slow
@pytest.mark.parametrize("alpha", [1e-2, 1e-3])
def test_agrees_with_plain_monte_carlo_full(vehicle, manipulator, alpha):
    for sc, steps in ((vehicle, 60), (manipulator, 40)):
        for dist in DISTS:
            _agree(sc, alpha, dist, steps, 1_000_000, 50_000, 21)


def test_holds_at_one_in_a_million(scenario):
    """Sized down (the benchmark runs the scenario horizon): decided `holds` for every model."""
    for dist in DISTS:
        an, det, plan = _setup(scenario, 1e-6, 20, dist)
        est = estimate_false_alarm(plan, det, 8000, 2, analysis=an, alpha=1e-6)
        assert est.verdict is Verdict.HOLDS, (dist, est)
        assert est.ci_high < 0.5e-6


@pytest.mark.parametrize("scale,dists", [(0.5, DISTS), (0.85, ("worst",))])
def test_shrunk_healthy_set_is_violated(vehicle, scale, dists):
    """Negative control: R_g scaled by 0.5 (rate ~1e-3) and by 0.85 (worst case ~3e-6,
    three times alpha) are `violated` at alpha = 1e-6."""
    for dist in dists:
        an, det, plan = _setup(vehicle, 1e-6, 20, dist, scale=scale)
        est = estimate_false_alarm(plan, det, 20000, 4, analysis=an, alpha=1e-6)
        assert est.verdict is Verdict.VIOLATED, (scale, dist, est)


def test_shrunk_healthy_set_is_violated_manipulator(manipulator):
    an, det, plan = _setup(manipulator, 1e-6, 15, "worst", scale=0.5)
    est = estimate_false_alarm(plan, det, 4000, 4, analysis=an, alpha=1e-6)
    assert est.verdict is Verdict.VIOLATED


def test_same_numbers_whatever_the_threads(vehicle):
    an, det, plan = _setup(vehicle, 1e-5, 20, "worst")
    a = estimate_false_alarm(plan, det, 40000, 9, analysis=an, alpha=1e-5, jobs=1)
    b = estimate_false_alarm(plan, det, 40000, 9, analysis=an, alpha=1e-5, jobs=2)
    assert dataclasses.replace(a, seconds=0) == dataclasses.replace(b, seconds=0)
    c = estimate_false_alarm(plan, det, 40000, 10, analysis=an, alpha=1e-5, jobs=2)
    assert c.rate != a.rate


def test_blocks_are_summed_in_block_order(vehicle):
    """Float sums do not commute bit for bit: the summary must not depend on the
    order in which blocks complete (a cluster returns them in any order)."""
    an, det, plan = _setup(vehicle, 1e-5, 15, "worst")
    mix = build_mixture(plan, an)
    blocks = [simulate_is_block(plan, det, mix, np.random.SeedSequence([5, i]), 1000 + 37 * i, 5000 * i)
              for i in range(12)]
    ref = summarise(blocks, mix, plan, 1e-5, 0.99)
    rng = np.random.default_rng(0)
    for _ in range(5):
        assert summarise([blocks[i] for i in rng.permutation(12)], mix, plan, 1e-5, 0.99) == ref


def test_bernstein_interval_closed_form_and_coverage():
    L = math.log(2 / 0.005)
    assert bernstein_interval(0.0, 0.0, 101, 2.0, 0.99) == (0.0, pytest.approx(7 * 2.0 * L / 300, rel=1e-12))
    # Maurer and Pontil (2009), Theorem 4, scaled to [0, b]: mean +- (sqrt(2 V L / n) + 7 b L / (3 (n - 1))).
    half = math.sqrt(2 * 0.04 * L / 401) + 7 * 2.0 * L / 1200
    assert bernstein_interval(0.5, 0.04, 401, 2.0, 0.99) == (pytest.approx(0.5 - half, rel=1e-12),
                                                             pytest.approx(0.5 + half, rel=1e-12))
    # Coverage on a skewed bounded law (Bernoulli(1e-3) times b): the mean is inside in >= 99% of 400 repeats.
    rng = np.random.default_rng(1)
    n, p, b = 5000, 1e-3, 3.0
    miss = 0
    for _ in range(400):
        y = b * (rng.random(n) < p)
        lo, hi = bernstein_interval(y.mean(), y.var(ddof=1), n, b, 0.99)
        miss += not (lo <= b * p <= hi)
    assert miss <= 4


def test_few_alarm_runs_make_the_clt_verdict_inconclusive(vehicle):
    """ESS guard: with interval="clt" and fewer than MIN_ESS effective alarm runs the
    verdict is inconclusive and says why; the Bernstein verdict stays decided."""
    an, det, plan = _setup(vehicle, 1e-6, 20, "worst")
    mix = build_mixture(plan, an)
    blk = simulate_is_block(plan, det, mix, np.random.SeedSequence(1), 300)
    est = summarise([blk], mix, plan, 1e-6, 0.99, interval="clt")
    assert est.ess_alarm < MIN_ESS
    assert est.verdict is Verdict.INCONCLUSIVE and "not trusted" in est.notes[0]
    eb = summarise([blk], mix, plan, 1e-6, 0.99)
    assert eb.verdict is Verdict.HOLDS


def test_weight_above_the_bound_falls_back_to_the_defensive_bound(vehicle):
    an, det, plan = _setup(vehicle, 1e-6, 20, "worst")
    mix = build_mixture(plan, an)
    blk = simulate_is_block(plan, det, mix, np.random.SeedSequence(1), 2000)
    bad = dataclasses.replace(mix, weight_bound=blk.max_alarm_weight / 2)
    est = summarise([blk], bad, plan, 1e-6, 0.99)
    assert est.weight_bound == 1 / mix.defensive and "above the box bound" in est.notes[0]
    assert est.verdict is Verdict.INCONCLUSIVE and est.runs_to_decide > 2000


@pytest.mark.parametrize("kw,match", [
    (dict(fault=FaultInjection("actuator", 1, 1.0)), "healthy false-alarm rate"),
    (dict(init="zero"), "init = \"stationary\""),
])
def test_refuses_plans_it_does_not_cover(vehicle, vehicle_analysis, kw, match):
    plan = make_plan(vehicle.model, vehicle_analysis, steps=20, **kw)
    det = SetDetector.from_sets("hybrid", vehicle_analysis.R, vehicle_analysis.faults)
    with pytest.raises(SimulationError, match=match):
        estimate_false_alarm(plan, det, 100, 1, analysis=vehicle_analysis, alpha=0.05)


@pytest.mark.parametrize("n_y", [1, 3])
def test_exact_probability_in_other_output_dimensions(make_random_model, n_y):
    """The same closed form for n_y = 1 and 3 (random stable models, negligible bounded part)."""
    m = make_random_model(np.random.default_rng(40 + n_y), 3, n_y, w_radius=1e-12, v_radius=1e-12)
    an = analyse(m, 1e-5)
    exact = 1.0 - an.confidence.probability
    det = SetDetector.from_sets("hybrid", an.R, an.faults)
    plan = make_plan(m, an, steps=15, disturbance="vertex")
    est = estimate_false_alarm(plan, det, 30000, 12, analysis=an, alpha=1e-5)
    assert est.weight_bound < 20 * 1e-5
    assert est.ci_low <= exact <= est.ci_high
    assert abs(est.rate / exact - 1) < 0.08


def test_cli_estimator_is(tmp_path, capsys):
    import pandas as pd

    from fdsim.cli.main import main
    from fdsim.simulation.rare import MISS_COLUMNS, TABLE_COLUMNS

    code = main(["run", "scenarios/vehicle.toml", "--estimator", "is", "--alpha", "1e-6", "--runs", "5000",
                 "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert code == 0 and "importance sampling" in out and "Misses of each fault at 1 x its MDF" in out
    t = pd.read_csv(tmp_path / "vehicle" / "false_alarm_is.csv")
    assert tuple(t.columns) == TABLE_COLUMNS
    assert list(t["disturbance"]) == list(DISTS)
    assert (t["verdict"] == "holds").all() and (t["alpha"] == 1e-6).all() and (t["runs"] == 5000).all()
    assert (t["ci_high"] <= 1e-6).all() and (t["max_alarm_weight"] <= t["weight_bound"]).all()
    m = pd.read_csv(tmp_path / "vehicle" / "miss_is.csv")
    assert tuple(m.columns) == MISS_COLUMNS
    assert sorted(set(m["fault"])) == ["f1", "f2", "s1", "s2"] and len(m) == 4 * len(DISTS)
    assert m["guaranteed"].all() and (m["verdict"] == "holds").all() and (m["magnitude_mdf"] == 1.0).all()


@pytest.mark.parametrize("argv,match", [
    (["--init", "zero"], "needs init = stationary"),
    (["--mode", "plant"], "mode = error"),
    (["--alpha", "x"], "--alpha"),
])
def test_cli_estimator_is_refuses(tmp_path, capsys, argv, match):
    from fdsim.cli.main import main

    out = tmp_path / "res"
    code = main(["run", "scenarios/vehicle.toml", "--estimator", "is", "--runs", "100", "--steps", "20",
                 "--out", str(out), *argv])
    err = capsys.readouterr().err
    assert code == 2 and match in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_cli_estimator_is_exit_status(tmp_path, capsys):
    """Too few runs to decide at alpha = 1e-6: inconclusive, exit 0, and 3 with --strict."""
    from fdsim.cli.main import main

    args = ["run", "scenarios/vehicle.toml", "--estimator", "is", "--alpha", "1e-6", "--runs", "3",
            "--steps", "20", "--disturbance", "worst"]
    assert main([*args, "--out", str(tmp_path / "a")]) == 0
    assert "inconclusive" in capsys.readouterr().out
    assert main([*args, "--out", str(tmp_path / "b"), "--strict"]) == 3
    capsys.readouterr()


# ---------------------------------------------------------------- the miss rate
def _miss_plan(sc, alpha, dist, label, factor=1.0, steps=None):
    an, det, _ = _setup(sc, alpha, 20, dist)
    fm = next(f for f in an.faults if f.label == label)
    plan = make_plan(sc.model, an, steps=steps or sc.simulation.steps, disturbance=dist,
                     fault=FaultInjection(fm.kind, fm.index, factor * fm.mdf))
    return an, det, plan


@pytest.mark.parametrize("dist,label", [("uniform", "f1"), ("worst", "f1"), ("worst", "s2")])
def test_miss_agrees_with_plain_monte_carlo(vehicle, dist, label):
    """At alpha = 0.05 the miss at 1 x MDF is seen often enough by plain Monte Carlo
    (2e5 runs): both 99% intervals overlap, and the verdict holds."""
    an, det, plan = _miss_plan(vehicle, 0.05, dist, label)
    est = estimate_miss(plan, det, 20000, 31, analysis=an, alpha=0.05)
    c = run(plan, [det], 200_000, 32, isolate=False)["hybrid"]
    k = c.runs - int(c.alarms[-1])                  # runs inside R at K: missed
    lo, hi = clopper_pearson(k, c.runs, 0.99)
    assert k > 5 and est.alarm_runs > 100
    assert est.ci_low <= hi and lo <= est.ci_high, (est, k, lo, hi)
    assert est.verdict is Verdict.HOLDS and est.event == "miss" and est.fault == label
    assert est.max_alarm_weight <= est.weight_bound       # every miss lies beyond a box facet


def test_miss_below_the_mdf_is_violated(vehicle):
    """Negative control: at 0.5 x MDF the miss rate is far above alpha, and misses occur
    with the Gaussian part inside the box, so the weight bound falls back (and says so)."""
    an, det, plan = _miss_plan(vehicle, 1e-6, "uniform", "f1", factor=0.5, steps=60)
    est = estimate_miss(plan, det, 4000, 33, analysis=an, alpha=1e-6)
    assert est.verdict is Verdict.VIOLATED
    assert est.weight_bound_source == "defensive component" and any("missed run has weight" in n for n in est.notes)


def test_miss_holds_at_one_in_a_million(vehicle):
    for dist in DISTS:
        for label in ("f1", "s1"):
            an, det, plan = _miss_plan(vehicle, 1e-6, dist, label)
            est = estimate_miss(plan, det, 8000, 34, analysis=an, alpha=1e-6)
            assert est.verdict is Verdict.HOLDS, (dist, label, est)


def test_miss_needs_a_fault(vehicle, vehicle_analysis):
    plan = make_plan(vehicle.model, vehicle_analysis, steps=20)
    det = SetDetector.from_sets("hybrid", vehicle_analysis.R, vehicle_analysis.faults)
    with pytest.raises(SimulationError, match="the miss rate needs a plan with a fault"):
        estimate_miss(plan, det, 100, 1, analysis=vehicle_analysis, alpha=0.05)


# ------------------------------------------- miss bound with the rest of the transient
def test_the_transient_offset_is_what_the_fault_adds_to_r_K(vehicle, vehicle_analysis):
    """transient_offset + lambda f is the faulty residual at K less the healthy one on
    the same noise draws (the engine, same seed, same block): the system is linear."""
    from fdsim.simulation.rare import transient_offset

    class Last:
        labels, can_isolate = ("healthy", "unknown", "ambiguous"), False

        def __init__(self):
            self.name, self.r = "last", None

        def inside(self, r):
            self.r = np.array(r)
            return np.ones(r.shape[1], dtype=bool)

        def decide(self, r, inside):
            return np.zeros(r.shape[1], dtype=np.int64)

    an = vehicle_analysis
    for f in (an.faults[0], an.faults[3]):                          # an actuator and a sensor fault
        fault = FaultInjection(f.kind, f.index, f.mdf)
        steps = 14                                                  # 4 steps after the onset: far from steady
        res = {}
        for name, flt in (("healthy", None), ("faulty", fault)):
            d = Last()
            run(make_plan(vehicle.model, an, steps=steps, fault=flt), [d], 50, [3], jobs=1)
            res[name] = d.r
        plan = make_plan(vehicle.model, an, steps=steps, fault=fault)
        delta = transient_offset(plan)
        added = res["faulty"] - res["healthy"]                     # (n_y, runs), the same in every run
        assert np.allclose(added, (delta + f.mdf * f.direction)[:, None], rtol=1e-9, atol=1e-12)
        assert np.linalg.norm(delta) > 0.05 * np.linalg.norm(f.mdf * f.direction)    # a real transient
        # Negative control: the offset of one step fewer is not what the engine adds.
        short = transient_offset(dataclasses.replace(plan, steps=steps - 1))
        assert not np.allclose(added, (short + f.mdf * f.direction)[:, None], rtol=1e-6)


def test_a_miss_still_in_its_transient_keeps_a_valid_weight_bound():
    """tank3's sensor fault s2 at 1 x MDF, K = 200, alpha = 1e-6 under worst: the fault
    is 2e-4 of lambda f short of steady at K.  Every missed run's weight stays below the
    bound that allows for it (and above the one that does not), so the verdict holds."""
    import fdsim
    from fdsim.simulation.rare import _box_bound

    sc = fdsim.load_scenario("tests/data/tank3.toml")
    an, det, _ = _setup(sc, 1e-6, 200, "worst")
    f = next(x for x in an.faults if x.label == "s2")
    plan = make_plan(sc.model, an, steps=200, disturbance="worst", fault=FaultInjection(f.kind, f.index, f.mdf))
    est = estimate_miss(plan, det, 20000, [17, 4], analysis=an, alpha=1e-6)
    mix = build_mixture(plan, an, event="miss")
    steady = _box_bound(mix.defensive, mix.probs, mix.t, mix.box)[0]       # the bound without the transient
    assert est.weight_bound_source == "box facets of R_g, less the fault's transient at K"
    assert est.weight_bound == mix.weight_bound > steady
    assert steady < est.max_alarm_weight <= est.weight_bound               # the slack is needed, and enough
    assert est.alarm_runs > 100 and not est.notes
    assert est.verdict is Verdict.HOLDS and est.worst_vertex["max_ci_high"] < 1e-6


@pytest.mark.parametrize("name", ["tank3", "tank4"])
def test_tilting_the_bounded_draws_too_gives_many_effective_alarm_runs(name):
    """At alpha = 1e-3 under uniform (rate about 1e-10) the alarms need a bounded part
    near the worst vertex of R_z, which uniform draws rarely give: with the Gaussian
    noises tilted alone a handful of runs carry the estimate (the negative control:
    fewer than 30 effective alarm runs of 12000, flagged), while the components that
    tilt the bounded draws too give hundreds, on three seeds each.  Both are unbiased,
    so their intervals overlap.  tank4's R has too many facets to list: its components
    aim at supporting half-spaces of R."""
    import fdsim

    sc = fdsim.load_scenario(f"tests/data/{name}.toml")
    an, det, plan = _setup(sc, 1e-3, sc.simulation.steps, "uniform")
    gauss_only = build_mixture(plan, an, bounded_tilt=False)
    assert gauss_only.joint is None and build_mixture(plan, an).joint.any()
    joint_ess, gauss_ess = [], []
    for seed in (1, 2, 3):
        joint = estimate_false_alarm(plan, det, 12000, [seed, 5], analysis=an, alpha=1e-3)
        gauss = estimate_false_alarm(plan, det, 12000, [seed, 5], analysis=an, alpha=1e-3, mixture=gauss_only)
        joint_ess.append(joint.ess_alarm)
        gauss_ess.append(gauss.ess_alarm)
        assert joint.verdict is gauss.verdict is Verdict.HOLDS
        assert joint.ci_low <= gauss.ci_high and gauss.ci_low <= joint.ci_high
        if not gauss_only.box.all():                   # both have facet components: the same box share
            assert joint.weight_bound == gauss.weight_bound
    assert np.median(joint_ess) >= 300, joint_ess
    assert max(gauss_ess) < 30, gauss_ess


@pytest.mark.parametrize("dist", ["uniform", "vertex"])
def test_bounded_tilt_closed_forms_match_quadrature_and_sampling(dist):
    """log M(beta), the tilted mean and variance of a bounded draw against direct sums
    (a fine midpoint rule on [0, 1], or the two points of the coin), for small, large
    and negative beta; and tilted_draw's samples have that mean."""
    from fdsim.simulation.rare import _log_mgf, _tilted_mean_var, tilted_draw

    beta = np.array([-40.0, -3.0, -1e-7, 0.0, 1e-5, 0.5, 3.0, 40.0])
    if dist == "uniform":
        x = (np.arange(200000) + 0.5) / 200000
        dens = np.exp(beta[:, None] * x[None, :])                 # unnormalised tilted density
        M = dens.mean(axis=1)
        mean = (dens * x).mean(axis=1) / M
        var = (dens * x ** 2).mean(axis=1) / M - mean ** 2
    else:
        M = (1.0 + np.exp(beta)) / 2.0
        mean = np.exp(beta) / (1.0 + np.exp(beta))
        var = mean * (1.0 - mean)
    m, v = _tilted_mean_var(beta, dist)
    assert np.allclose(_log_mgf(beta, dist), np.log(M), rtol=1e-6, atol=1e-9)
    assert np.allclose(m, mean, rtol=1e-6, atol=1e-9)
    assert np.allclose(v, var, rtol=1e-4, atol=1e-9)
    rng = np.random.default_rng(3)
    u = rng.random((beta.size, 40000))
    tilted_draw(u, np.broadcast_to(beta[:, None], u.shape), dist)
    assert np.all((u >= 0) & (u <= 1))
    assert np.all(np.abs(u.mean(axis=1) - mean) <= 5 * np.sqrt(var / u.shape[1]) + 1e-12)


def _components(mix):
    """The mixture's components as a sorted list of (normal, t, probability)."""
    return sorted((tuple(np.round(a, 12)), round(float(t), 12), round(float(p), 15))
                  for a, t, p in zip(mix.normals, mix.t, mix.probs))


def test_the_quick_ranking_of_many_facets_chooses_what_the_exact_one_does(monkeypatch):
    """tank3's R has 1156 facets, more than JOINT_CANDIDATES: the saddle points are
    first found with the last JOINT_RANK_STEPS steps exact, then solved exactly for the
    chosen facets.  The components (normals, shifts, probabilities) are those that
    solving every facet exactly chooses.  Negative control: with no step exact the
    quick ranking chooses other components."""
    import fdsim
    from fdsim.simulation import rare

    sc = fdsim.load_scenario("tests/data/tank3.toml")
    an, _, plan = _setup(sc, 1e-3, sc.simulation.steps, "uniform")
    assert len(an.R.halfspaces()[1]) > rare.JOINT_CANDIDATES
    quick = build_mixture(plan, an)
    with monkeypatch.context() as m:
        m.setattr(rare, "JOINT_CANDIDATES", 10 ** 9)
        exact = build_mixture(plan, an)
    assert _components(quick) == _components(exact) and quick.n_components > 2 * plan.n_y
    with monkeypatch.context() as m:
        m.setattr(rare, "JOINT_RANK_STEPS", 0)
        assert _components(build_mixture(plan, an)) != _components(exact)
