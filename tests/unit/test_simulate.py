"""The simulation engine: equivalences, reproducibility, worst case, references."""
from __future__ import annotations

import numpy as np
import pytest

from fdsim.analysis.core import analyse
from fdsim.errors import SimulationError
from fdsim.model.linear import lqr_gain
from fdsim.simulation.reference import reference_residuals
from fdsim.model.scenario import load_scenario
from fdsim.simulation.engine import (BLOCK_RUNS, FaultInjection, block_seeds, make_plan, run, simulate_block,
                            worst_case_directions)
from fdsim.study.core import hybrid_detector
from fdsim.sets.zonotope import Zonotope

from conftest import rebuild

SEED = np.random.SeedSequence(20240607)


@pytest.fixture(scope="module")
def veh(vehicle, vehicle_analysis):
    return vehicle, vehicle_analysis


@pytest.fixture(scope="module")
def man(manipulator, manip_analysis):
    return manipulator, manip_analysis


def _record(plan, det, n=64, seed=SEED):
    _, rec = simulate_block(plan, [det], seed, n, record=True)
    return rec


@pytest.mark.parametrize("fault", [None, FaultInjection("actuator", 1, 0.3), FaultInjection("sensor", 2, 0.4)])
@pytest.mark.parametrize("dist", ["uniform", "vertex", "worst"])
def test_plant_mode_matches_error_mode(veh, fault, dist):
    """Plant (1) + observer (2) with feedback give the residuals of (4)-(5) on the same draws."""
    sc, an = veh
    det = hybrid_detector(an)
    kw = dict(steps=40, disturbance=dist, fault=fault)
    r_err = _record(make_plan(sc.model, an, mode="error", **kw), det)["r"]
    r_pl = _record(make_plan(sc.model, an, mode="plant", **kw), det)["r"]
    assert np.max(np.abs(r_err - r_pl)) < 1e-9


def test_feedback_leaves_residual_unchanged(man):
    """Separation: the residual does not depend on the stabilising feedback."""
    sc, an = man
    det = hybrid_detector(an)
    K1 = sc.model.K
    K2 = lqr_gain(sc.model.A, 5.0 * sc.model.B) * 5.0   # another stabilising gain
    assert np.max(np.abs(np.linalg.eigvals(sc.model.A - sc.model.B @ K2))) < 1
    kw = dict(steps=60, mode="plant", fault=FaultInjection("actuator", 2, 1.0))
    r1 = _record(make_plan(sc.model, an, feedback=K1, **kw), det)["r"]
    r2 = _record(make_plan(sc.model, an, feedback=K2, u_ref=[0.3, -0.2], **kw), det)["r"]
    assert np.max(np.abs(r1 - r2)) < 1e-8
    # Negative control: a different fault changes the residual by far more than the tolerance.
    r3 = _record(make_plan(sc.model, an, feedback=K1, **{**kw, "fault": FaultInjection("actuator", 2, 1.1)}), det)["r"]
    assert np.max(np.abs(r1 - r3)) > 1e-3


def test_plant_mode_refuses_unstable_plant_without_feedback(veh):
    sc, an = veh
    m = sc.model
    bare = rebuild(m, K=None)                                  # the same plant without state feedback
    assert bare.K is None and m.K is not None
    with pytest.raises(SimulationError, match=r"open-loop unstable \(spectral radius of A 1\.397\).*precision"):
        make_plan(bare, an, steps=20, mode="plant")


@pytest.mark.parametrize("mode", ["error", "plant"])
@pytest.mark.parametrize("fault", [None, FaultInjection("sensor", 1, 0.3)])
def test_filterpy_reference_matches_engine(veh, mode, fault):
    """The per-trajectory filterpy observer gives the engine's residuals on the same draws."""
    sc, an = veh
    plan = make_plan(sc.model, an, steps=30, disturbance="uniform", mode=mode, fault=fault)
    rec = _record(plan, hybrid_detector(an), n=5)
    for j in range(5):
        ref = reference_residuals(plan, rec["draws"][:, :, j], rec["e0"][:, j])
        assert np.max(np.abs(ref - rec["r"][:, :, j])) < 1e-9


def test_reference_detects_a_wrong_residual(veh):
    """Negative control for the reference comparison: other draws give other residuals."""
    sc, an = veh
    plan = make_plan(sc.model, an, steps=30)
    rec = _record(plan, hybrid_detector(an), n=2)
    ref = reference_residuals(plan, rec["draws"][:, :, 1], rec["e0"][:, 1])
    assert np.max(np.abs(ref - rec["r"][:, :, 0])) > 1e-3


def test_counts_do_not_depend_on_jobs(veh):
    sc, an = veh
    det = hybrid_detector(an)
    plan = make_plan(sc.model, an, steps=30, fault=FaultInjection("actuator", 1, 0.2))
    runs = 2 * BLOCK_RUNS + 123
    a = run(plan, [det], runs, [7, 1], jobs=1)["hybrid"]
    b = run(plan, [det], runs, [7, 1], jobs=2)["hybrid"]
    c = run(plan, [det], runs, [7, 2], jobs=2)["hybrid"]
    for name in ("alarms", "first_alarm", "first_detection", "first_isolation", "final_decision"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert a.runs == runs and a.first_alarm.sum() == runs
    assert not np.array_equal(a.alarms, c.alarms)        # another seed gives other numbers


@pytest.mark.parametrize("dist", ["uniform", "worst"])
def test_final_only_gives_the_same_decisions_at_K(veh, dist):
    """Memoryless detectors evaluated at K alone (the threshold sweep's rates): the
    alarms and final decisions at K equal a full evaluation's on the same runs, the
    earlier steps are left at zero; a detector with a state over the steps (a
    persistence rule, a Kalman filter) is refused."""
    from fdsim.methods.compare import chi2_detector
    from fdsim.simulation.detectors import SetDetector

    sc, an = veh
    det = hybrid_detector(an)
    plan = make_plan(sc.model, an, steps=30, disturbance=dist, fault=FaultInjection("sensor", 1, 0.05))
    full = run(plan, [det], 3000, [7, 3], jobs=2)["hybrid"]
    last = run(plan, [det], 3000, [7, 3], jobs=2, final_only=True)["hybrid"]
    assert full.alarms[-1] == last.alarms[-1] and 0 < full.alarms[-1] < 3000
    assert np.array_equal(full.final_decision, last.final_decision)
    assert np.all(last.alarms[:-1] == 0) and full.alarms[:-1].sum() > 0
    with pytest.raises(SimulationError, match="keeps a state over the steps"):
        run(plan, [SetDetector.from_sets("hybrid", an.R, an.faults, persistence=2)], 100, 1, final_only=True)
    with pytest.raises(SimulationError, match="keeps a state over the steps"):
        run(plan, [chi2_detector(sc.model, an.alpha, "chi2-kalman")], 100, 1, final_only=True)


def test_block_seeds_are_prefix_stable():
    """Adding runs adds blocks; it does not change the earlier blocks' streams."""
    a = block_seeds(5, BLOCK_RUNS + 1)
    b = block_seeds(5, 3 * BLOCK_RUNS)
    assert [s.spawn_key for s, _, _ in a] == [s.spawn_key for s, _, _ in b[:2]]
    assert a[-1][2] == 1 and sum(n for _, _, n in b) == 3 * BLOCK_RUNS


def test_counts_are_consistent_with_recorded_residuals(veh):
    """The tallies equal a direct, loop-based evaluation of the recorded residuals."""
    sc, an = veh
    det = hybrid_detector(an)
    plan = make_plan(sc.model, an, steps=25, onset=10, fault=FaultInjection("sensor", 2, 0.25))
    counts, rec = simulate_block(plan, [det], SEED, 300, record=True)
    c = counts["hybrid"]
    r = rec["r"]
    inside = np.array([an.R.contains(r[k].T) for k in range(25)])       # (K, n)
    assert np.array_equal(c.alarms, (~inside).sum(axis=1))
    first = np.where((~inside).any(axis=0), np.argmax(~inside, axis=0), 25)
    assert np.array_equal(c.first_alarm, np.bincount(first, minlength=26))
    post = ~inside[10:]
    delay = np.where(post.any(axis=0), np.argmax(post, axis=0), 15)
    assert np.array_equal(c.first_detection, np.bincount(delay, minlength=16))


def _noise_free_bounded(model):
    """The same model with the Gaussian part switched off (zero covariances)."""
    return rebuild(model, Q_w=0 * model.Q_w, Q_v=0 * model.Q_v)


@pytest.mark.parametrize("name", ["vehicle", "manipulator"])
def test_worst_case_reaches_the_vertices_of_R_z(name):
    """With the Gaussian part off, the adversary puts r_z,K at the vertex of R_z it
    targets, up to the mRPI precision, and never outside R_z."""
    sc = load_scenario(f"scenarios/{name}.toml")
    model = _noise_free_bounded(sc.model)
    an = analyse(model, sc.alpha)
    plan = make_plan(model, an, steps=60 if name == "vehicle" else 300, disturbance="worst", init="stationary")
    n = plan.n_vertices
    rec = _record(plan, hybrid_detector(an), n=n)
    rK = rec["r"][-1]                                        # (n_y, n)
    D = plan.worst_directions                                # run j targets direction j
    h = an.R_z.support(D.T)
    achieved = np.einsum("in,in->n", D, rK)
    slack = np.abs(model.C).sum(axis=1).max() * an.mrpi.hausdorff_bound + 1e-9
    width = float(np.ptp(an.R_z.support(np.vstack([np.eye(2), -np.eye(2)]))))
    assert np.all(achieved <= h + 1e-9)
    assert np.all(h - achieved <= slack + 1e-6 * width)
    assert an.R_z.contains(rK.T, rtol=1e-9).all()
    # Negative control: random bounded inputs do not reach the vertices.
    plan_u = make_plan(model, an, steps=plan.steps, disturbance="uniform")
    rU = _record(plan_u, hybrid_detector(an), n=n)["r"][-1]
    assert np.median(h - np.einsum("in,in->n", D, rU)) > 100 * (slack + 1e-6 * width)


def test_worst_case_directions_cover_every_vertex(veh):
    sc, an = veh
    D = worst_case_directions(an.R_z)
    V = an.R_z.vertices_2d()
    # each direction's support point is a distinct vertex
    pts = np.array([an.R_z.support_point(d) for d in D.T])
    assert D.shape[1] == V.shape[0]
    assert len({tuple(np.round(p, 12)) for p in pts}) == V.shape[0]


def test_stationary_init_is_stationary(man):
    """With the stationary initial error the alarm rate at k = 1 matches the rate at
    k = K (two-proportion bound); with zero initial error it does not."""
    sc, an = man
    det = hybrid_detector(an)
    runs = 3 * BLOCK_RUNS
    res = {}
    for init in ("stationary", "zero"):
        plan = make_plan(sc.model, an, steps=150, init=init, disturbance="uniform")
        res[init] = run(plan, [det], runs, [11], jobs=2)["hybrid"].alarms / runs
    p1, pK = res["stationary"][0], res["stationary"][-1]
    sd = np.sqrt(2 * pK * (1 - pK) / runs)
    assert abs(p1 - pK) < 4.5 * sd + 1e-4
    z1, zK = res["zero"][0], res["zero"][-1]
    assert z1 < zK - 4.5 * sd           # zero start: the Gaussian part is not yet stationary


def test_bad_settings(veh):
    sc, an = veh
    with pytest.raises(SimulationError, match=r"steps must be after the fault onset \(10\), got 10"):
        make_plan(sc.model, an, steps=10)
    with pytest.raises(SimulationError, match=r"disturbance must be one of uniform, vertex, worst, got 'gauss'"):
        make_plan(sc.model, an, steps=20, disturbance="gauss")
    with pytest.raises(SimulationError, match=r"mode must be one of error, plant, got 'x'"):
        make_plan(sc.model, an, steps=20, mode="x")
    with pytest.raises(SimulationError, match=r"init must be one of stationary, zero, given, got 'hot'"):
        make_plan(sc.model, an, steps=20, init="hot")
    with pytest.raises(SimulationError, match=r"fault magnitude must be finite and >= 0, got -1"):
        make_plan(sc.model, an, steps=20, fault=FaultInjection("actuator", 1, -1.0))
    with pytest.raises(SimulationError, match=r"fault magnitude must be finite and >= 0, got nan"):
        make_plan(sc.model, an, steps=20, fault=FaultInjection("actuator", 1, float("nan")))
    plan = make_plan(sc.model, an, steps=20)
    with pytest.raises(SimulationError, match=r"runs must be >= 1, got 0"):
        run(plan, [hybrid_detector(an)], 0, 1)
    with pytest.raises(SimulationError, match=r"jobs must be >= 1, got 0"):
        run(plan, [hybrid_detector(an)], 10, 1, jobs=0)


def test_semidefinite_covariance_draws_fewer_normals(veh):
    sc, an = veh
    m = sc.model
    Qw = np.array([[0.001, 0.001], [0.001, 0.001]])            # rank 1
    m2 = rebuild(m, Q_w=Qw)
    an2 = analyse(m2, sc.alpha)
    plan = make_plan(m2, an2, steps=20)
    assert plan.p_g == 3
    rec = _record(plan, hybrid_detector(an2), n=8)
    assert np.all(np.isfinite(rec["r"]))


def test_nonzero_bounded_centres_are_simulated(veh):
    """Non-zero centres of W_z and V_z shift the residual by the steady centre of R_z."""
    sc, an = veh
    m = sc.model
    W = Zonotope(np.array([0.02, -0.01]), m.W_z.generators)
    V = Zonotope(np.array([0.01, 0.03]), m.V_z.generators)
    m2 = rebuild(m, W_z=W, V_z=V)
    an2 = analyse(m2, sc.alpha)
    plan = make_plan(m2, an2, steps=40, disturbance="uniform")
    r = _record(plan, hybrid_detector(an2), n=4000)["r"]
    mean = r[-1].mean(axis=1)
    se = r[-1].std(axis=1) / np.sqrt(4000)
    assert np.all(np.abs(mean - an2.R.center) < 5 * se)
    assert np.linalg.norm(an2.R.center - an.R.center) > 20 * se.max()


@pytest.mark.parametrize("n_y", [1, 3, 6])
@pytest.mark.parametrize("dist", ["uniform", "worst"])
def test_engine_in_other_output_dimensions(n_y, dist):
    """The engine, the exact membership and the worst-case adversary work for any
    n_y: the tallies equal a direct evaluation with the zonotope's own test."""
    from conftest import random_model

    rng = np.random.default_rng(100 + n_y)
    n_x = n_y + 1
    model = random_model(rng, n_x, n_y, rho=0.6, n_wz=2, n_vz=1, n_wg=n_x, n_vg=n_y)
    an = analyse(model, 0.05, mrpi_rtol=1e-3)
    det = hybrid_detector(an)
    plan = make_plan(model, an, steps=20, disturbance=dist, fault=FaultInjection("actuator", 1, 0.8 * an.faults[0].mdf))
    counts, rec = simulate_block(plan, [det], SEED, 400, record=True)
    r = rec["r"]
    direct = np.array([an.R.contains(r[k].T, method="lp") for k in (0, 9, 19)])
    assert np.array_equal(counts["hybrid"].alarms[[0, 9, 19]], (~direct).sum(axis=1))
    assert 0 < counts["hybrid"].alarms[-1] < 400


def test_three_outputs_lookup_counts_equal_the_brackets(make_random_model):
    # In R^3 the detector's membership is the direction lookup; every count of a
    # faulty run with isolation at every step equals that of the bracket oracle.
    import dataclasses

    from fdsim.sets.membership import MembershipOracle

    model = make_random_model(np.random.default_rng(3), 4, 3, n_f=2, n_s=1)
    an = analyse(model, 0.05)
    det = hybrid_detector(an)
    assert det.oracle.method == "lookup" and an.R.n_generators > 100
    slow = dataclasses.replace(det, name="bracket", oracle=MembershipOracle(an.R, method="bracket"))
    f = an.faults[0]
    plan = make_plan(model, an, steps=40, fault=FaultInjection(f.kind, f.index, f.mdf))
    out = run(plan, [det, slow], 3000, [7], jobs=2)
    a, b = out[det.name], out["bracket"]
    assert 0 < a.alarms.sum() < a.runs * plan.steps
    one = run(plan, [det], 3000, [7], jobs=1)[det.name]        # and whatever the number of threads
    for field in ("alarms", "first_alarm", "first_detection", "first_isolation", "final_decision"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
        np.testing.assert_array_equal(getattr(a, field), getattr(one, field))


@pytest.mark.parametrize("dist", ["uniform", "vertex"])
def test_fused_burn_in_equals_the_step_by_step_recursion(veh, dist):
    # The burn-in's one product per step against (4) written out step by step on
    # the same draws: e <- A_cl e + H_W (2 u - 1) + c_W, then the Gaussian part.
    from fdsim.simulation.engine import _draw_bounded, _initial_error

    sc, an = veh
    plan = make_plan(sc.model, an, steps=20, disturbance=dist)
    n = 257
    got = _initial_error(plan, np.random.Generator(np.random.SFC64(SEED)), n, None)
    rng = np.random.Generator(np.random.SFC64(SEED))
    e = np.zeros((plan.n_x, n))
    u = np.empty((plan.p_b, n))
    for _ in range(plan.burn_in):
        _draw_bounded(plan, rng, u, 0, None)
        e = sc.model.A_cl @ e + plan.H_W @ (2.0 * u - 1.0) + plan.c_W[:, None]
    z = rng.standard_normal((plan.e_g_factor.shape[1], n))
    e = e + plan.e_g_mean[:, None] + plan.e_g_factor @ z
    assert plan.burn_in >= 5
    np.testing.assert_allclose(got, e, rtol=0, atol=1e-12 * max(1.0, np.abs(e).max()))


@pytest.mark.parametrize("chunk", [1, 7, 512, 100_000])
def test_worst_initial_error_in_chunks_is_the_whole_product(manipulator, manip_analysis, monkeypatch, chunk):
    # The initial error of the adversary is computed a few hundred target directions at a
    # time (bounded memory); any chunk size gives the support points of the whole product.
    from fdsim.simulation import engine

    an, m = manip_analysis, manipulator.model
    dirs = engine.worst_case_directions(an.R_z, analysis=an)[:, :600]
    monkeypatch.setattr(engine, "WORST_INIT_CHUNK", chunk)
    _, init = engine._worst_case_tables(m, an, 40, dirs)
    E = an.mrpi.set
    g0 = (m.C @ np.linalg.matrix_power(m.A_cl, 39)).T @ dirs
    want = E.center[:, None] + E.generators @ np.where(E.generators.T @ g0 >= 0, 1.0, -1.0)
    assert init.shape == want.shape == (m.n_x, 600)
    np.testing.assert_allclose(init, want, rtol=0, atol=1e-12 * np.abs(want).max())
