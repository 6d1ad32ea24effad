"""A power curve from one simulation: the points of a fault share the runs of its
healthy plan (:func:`fdsim.simulation.engine.run_shifted`).

In error mode the fault enters the step matrix only through its constant column,
so a faulty run's residual is the healthy run's plus the fault's own noise-free
residual (:func:`fault_offsets`), on the same draws.  The check: the counts of
every point equal, array for array, those of simulating that point on its own with
the same seed; the residual difference of two recorded runs equals the offsets.
Negative controls: offsets one step late, and the offsets of another magnitude,
give other counts.
"""
from __future__ import annotations

import numpy as np
import pytest

from fdsim.errors import SimulationError
from fdsim.simulation import engine
from fdsim.simulation.engine import (FaultInjection, block_seeds, fault_offsets, make_plan, run, run_power_curve,
                                     run_shifted, shifts_apply, simulate_block)
from fdsim.stats import delay_summary
from fdsim.study.core import build_detectors, options_from_scenario

FIELDS = ("alarms", "first_alarm", "first_detection", "first_isolation", "final_decision")


def _setup(request, name, disturbance):
    sc = request.getfixturevalue(name)
    an = request.getfixturevalue("vehicle_analysis" if name == "vehicle" else "manip_analysis")
    dets = build_detectors(sc, an, options_from_scenario(sc), disturbance=disturbance)

    def make(kind=None, index=None, mag=0.0, dist=disturbance, mode="error"):
        fault = None if kind is None else FaultInjection(kind, index, mag)
        return make_plan(sc.model, an, steps=sc.simulation.steps, onset=sc.simulation.onset, disturbance=dist,
                         init="stationary", mode=mode, fault=fault)
    return sc, an, dets, make


def _same(a, b) -> bool:
    return set(a) == set(b) and all(np.array_equal(getattr(a[n], f), getattr(b[n], f)) for n in a for f in FIELDS)


@pytest.mark.parametrize("name, disturbance", [("vehicle", "uniform"), ("vehicle", "vertex"),
                                               ("manipulator", "uniform")])
def test_every_point_has_the_counts_of_its_own_simulation_on_the_same_seed(request, name, disturbance):
    sc, an, dets, make = _setup(request, name, disturbance)
    # An actuator and a sensor fault, below, at and above the MDF; isolation tallied too.
    plans = [make(f.kind, f.index, x * f.mdf) for f in (an.faults[0], an.faults[-1]) for x in (0.5, 1.0, 1.5)]
    assert {p.fault.kind for p in plans} == {"actuator", "sensor"}
    shared = run_shifted(make(), plans, dets, 1200, [11], jobs=2)
    alarms = []
    for p, got in zip(plans, shared):
        own = run(p, dets, 1200, [11], 2)
        assert _same(got, own), p.fault
        alarms.append(int(got["hybrid"].alarms[-1]))
    assert len(set(alarms)) > 2                             # the points differ: the check has something to see


def test_the_offsets_are_the_residual_a_fault_adds(request):
    sc, an, dets, make = _setup(request, "vehicle", "uniform")
    f = an.faults[-1]
    p = make(f.kind, f.index, f.mdf)
    ss = block_seeds([3], 200)[0][0]
    _, faulty = simulate_block(p, dets, ss, 200, record=True)
    _, healthy = simulate_block(make(), dets, ss, 200, record=True)
    off = fault_offsets(p)
    assert np.allclose(faulty["r"] - healthy["r"], off[:, :, None], rtol=0, atol=1e-12)
    onset = sc.simulation.onset
    assert not off[:onset].any() and np.abs(off[onset]).max() > 0
    assert np.allclose(off[-1], engine.fault_residual_at(sc.model, p.fault, p.steps, p.onset), atol=1e-12)


@pytest.mark.parametrize("bug", ["one step late", "another magnitude"])
def test_negative_control_wrong_offsets_give_other_counts(request, monkeypatch, bug):
    sc, an, dets, make = _setup(request, "vehicle", "uniform")
    f = an.faults[0]
    plans = [make(f.kind, f.index, f.mdf)]
    right = fault_offsets
    wrong = {"one step late": lambda p: np.roll(right(p), 1, axis=0),
             "another magnitude": lambda p: 0.9 * right(p)}[bug]
    monkeypatch.setattr(engine, "fault_offsets", wrong)
    got = run_shifted(make(), plans, dets, 1200, [11], jobs=1)[0]
    assert not _same(got, run(plans[0], dets, 1200, [11], 1))


def test_where_a_fault_is_more_than_a_shift_the_points_are_simulated_apart(request):
    sc, an, dets, make = _setup(request, "vehicle", "worst")
    f = an.faults[0]
    plans = [make(f.kind, f.index, x * f.mdf) for x in (0.5, 1.0)]
    assert not shifts_apply(make()) and shifts_apply(make(dist="uniform")) and not shifts_apply(make(dist="uniform", mode="plant"))
    with pytest.raises(SimulationError, match="uniform or vertex"):
        run_shifted(make(), plans, dets, 100, [1])
    seeds = [[21], [22]]
    built = []
    got = run_power_curve(lambda: built.append(1) or make(), plans, dets, 300, [20], seeds, jobs=1)
    assert built == []                                  # the healthy plan under worst is not even built
    for p, s, c in zip(plans, seeds, got):
        assert _same(c, run(p, dets, 300, s, 1, None, False))


def test_a_plan_of_another_model_is_refused(request):
    sc, an, dets, make = _setup(request, "vehicle", "uniform")
    f = an.faults[0]
    other = make(f.kind, f.index, f.mdf, dist="vertex")
    with pytest.raises(SimulationError, match="a fault of the base plan"):
        run_shifted(make(), [other], dets, 100, [1])


def test_the_power_curve_shares_one_simulation_where_it_can(request):
    sc, an, dets, make = _setup(request, "vehicle", "uniform")
    f = an.faults[1]
    plans = [make(f.kind, f.index, x * f.mdf) for x in (0.5, 1.0)]
    got = run_power_curve(make, plans, dets, 500, [30], [[31], [32]], jobs=1)
    want = run_shifted(make(), plans, dets, 500, [30], jobs=1, isolate=False)
    assert all(_same(g, w) for g, w in zip(got, want))
    assert not _same(got[0], run(plans[0], dets, 500, [31], 1, None, False))     # not the per-point seeds


# ------------------------------------------------- a study's faults as shifts of its healthy runs
@pytest.mark.parametrize("with_base", [True, False])
def test_a_group_has_the_healthy_counts_of_run_and_each_fault_those_of_its_own_simulation(request, with_base):
    sc, an, dets, make = _setup(request, "vehicle", "vertex")
    plans = [make(f.kind, f.index, x * f.mdf) for f in an.faults for x in (0.3, 1.0)]
    head, rest = engine.run_group(make(), plans, dets, 1500, [12], jobs=2, with_base=with_base)
    if with_base:
        assert _same(head, run(make(), dets, 1500, [12], 2))
    else:
        assert head is None
    assert len(rest) == len(plans)
    for p, got in zip(plans, rest):
        assert _same(got, run(p, dets, 1500, [12], 2)), p.fault
    assert len({int(c["hybrid"].alarms[-1]) for c in rest}) > 1


def _paired_setup(request):
    from fdsim.methods.paired import comparison_detectors

    sc, an, _, make = _setup(request, "vehicle", "uniform")
    cfg = options_from_scenario(sc, methods=("hybrid", "bounded", "chi2"))
    dets = comparison_detectors(sc, an, cfg)
    assert any(hasattr(d, "fresh") for d in dets)               # a Kalman filter with a state per block
    return an, dets, make


def _same_paired(a, b) -> bool:
    return (_same(a.counts, b.counts)
            and all(np.array_equal(a.detection_delay[n], b.detection_delay[n]) for n in a.counts)
            and all(np.array_equal(a.isolation_delay[n], b.isolation_delay[n]) for n in a.counts))


def test_a_paired_group_gives_each_configuration_its_paired_runs_on_the_same_seed(request):
    """Counts and per-run delays of every method, the Kalman filters' included, equal those
    of run_paired of each configuration alone on the healthy seed; on two threads, in
    blocks of fewer runs than the runs."""
    from fdsim.methods.paired import run_paired, run_paired_group

    an, dets, make = _paired_setup(request)
    plans = [make(f.kind, f.index, f.mdf) for f in an.faults[:2]]
    runs = 700
    head, rest = run_paired_group(make(), plans, dets, runs, [13], jobs=2)
    assert _same_paired(head, run_paired(make(), dets, runs, [13], 2))
    for p, got in zip(plans, rest):
        assert _same_paired(got, run_paired(p, dets, runs, [13], 2)), p.fault
        assert np.isfinite(got.detection_delay["hybrid"]).any()


def test_negative_control_a_filter_state_shared_by_the_configurations_changes_their_runs(request, monkeypatch):
    from fdsim.methods import compare
    from fdsim.methods.paired import run_paired, run_paired_group

    an, dets, make = _paired_setup(request)
    plans = [make(f.kind, f.index, f.mdf) for f in an.faults[:2]]
    want = [run_paired(p, dets, 700, [13], 1) for p in plans]
    one: dict = {}
    real = compare.KalmanChi2Detector.fresh
    monkeypatch.setattr(compare.KalmanChi2Detector, "fresh", lambda self: one.setdefault(self.name, real(self)))
    _, rest = run_paired_group(make(), plans, dets, 700, [13], jobs=1)
    assert not all(_same_paired(g, w) for g, w in zip(rest, want))


@pytest.mark.parametrize("jobs", [1, 2])
def test_each_row_of_the_study_is_its_fault_simulated_alone_on_the_healthy_seed(jobs):
    """The study's detection rows (every fault, both random models) and false-alarm rows
    are those of simulating that configuration alone on the seed of its model's healthy
    runs: no row takes another configuration's counts, whatever the groups."""
    import fdsim
    from fdsim.simulation.engine import config_seed
    from fdsim.stats import isolation_summary
    from fdsim.study.core import run_study

    sc = fdsim.load_scenario("vehicle")
    an = fdsim.analyse(sc)
    cfg = options_from_scenario(sc, runs=400, steps=30, seed=5, methods=("hybrid", "bounded"), power=False,
                                disturbances=("uniform", "vertex"), jobs=jobs)
    res = run_study(sc, an, cfg)
    mags = dict(zip(res.detection["fault"], res.detection["magnitude"]))
    faults = {f.label: f for f in an.faults}
    assert len(res.detection) == 2 * 2 * len(faults)
    for dist in cfg.disturbances:
        dets = build_detectors(sc, an, cfg, disturbance=dist)
        seed = config_seed(cfg.seed, "healthy", dist)

        def plan(fault=None):
            return make_plan(sc.model, an, steps=cfg.steps, onset=cfg.onset, disturbance=dist, init=cfg.init,
                             mode=cfg.mode, fault=fault)
        alone = run(plan(), dets, cfg.runs, seed, 1)
        fa = res.false_alarm.set_index(["method", "disturbance"])
        for d in dets:
            assert fa.loc[(d.name, dist), "alarms"] == alone[d.name].alarms[-1]
        for label, f in faults.items():
            alone = run(plan(FaultInjection(f.kind, f.index, mags[label])), dets, cfg.runs, seed, 1)
            rows = res.detection[(res.detection["fault"] == label) & (res.detection["disturbance"] == dist)]
            for _, r in rows.iterrows():
                c = alone[r["method"]]
                assert r["misses"] == c.runs - c.alarms[-1], (label, dist, r["method"])
                ds = delay_summary(c, cfg.onset)
                assert (r["mean_delay"], r["median_isolation_delay"]) == pytest.approx(
                    (ds["mean_delay"], isolation_summary(c)["median_isolation_delay"]), nan_ok=True)


@pytest.mark.parametrize("jobs", [1, 2])
def test_the_sweep_and_the_common_magnitude_rows_are_their_faults_simulated_alone(vehicle, vehicle_analysis, jobs):
    """The threshold sweep's detection rates and the common-magnitude rows of the fair
    comparison equal those of each fault simulated alone on the seed of the faults' shared
    healthy runs; the sweep's false-alarm rates keep the healthy runs of their own key."""
    from fdsim.methods import fair
    from fdsim.methods.paired import comparison_detectors, run_paired
    from fdsim.simulation.engine import config_seed

    sc, an = vehicle, vehicle_analysis
    cfg = options_from_scenario(sc, runs=300, steps=30, seed=4, disturbances=("uniform",), power=False,
                                methods=("hybrid", "bounded", "chi2"), jobs=jobs)

    def plan(fault=None):
        return make_plan(sc.model, an, steps=cfg.steps, onset=cfg.onset, disturbance="uniform", init=cfg.init,
                         mode=cfg.mode, fault=fault)
    roc = fair.roc_sweep(sc, an, cfg, runs=300, healthy_runs=400, hybrid_alphas=(0.01, 0.05), kappas=(3.0,),
                         chi2_alphas=(0.05,))
    specs = fair.roc_detectors(sc, an, cfg, "uniform", hybrid_alphas=(0.01, 0.05), kappas=(3.0,), chi2_alphas=(0.05,))
    dets = [s[4] for s in specs]
    healthy = run(plan(), dets, 400, config_seed(cfg.seed, "roc", "healthy", "uniform"), 1, final_only=True,
                  isolate=False)
    seed = config_seed(cfg.seed, "roc", "faults", "uniform")
    checked = 0
    for (label, mag), rows in roc.groupby(["fault", "magnitude"], sort=False):
        f = next(x for x in an.faults if x.label == label)
        alone = run(plan(FaultInjection(f.kind, f.index, mag)), dets, 300, seed, 1, final_only=True, isolate=False)
        for (m, par, val, nom, d), (_, r) in zip(specs, rows.iterrows()):
            assert (r["detection_rate"], r["false_alarm_rate"]) == pytest.approx(
                (alone[d.name].alarms[-1] / 300, healthy[d.name].alarms[-1] / 400)), (label, d.name)
            checked += 1
    assert checked == len(roc) and roc["detection_rate"].nunique() > 2
    common = fair.common_rows(sc, an, cfg, {}, runs=300)
    dets = comparison_detectors(sc, an, cfg, variants=False)
    seed = config_seed(cfg.seed, "fair-common", "uniform")
    for label, rows in common.groupby("fault", sort=False):
        f = next(x for x in an.faults if x.label == label)
        pr = run_paired(plan(FaultInjection(f.kind, f.index, float(rows["magnitude"].iloc[0]))), dets, 300, seed, 1)
        for _, r in rows.iterrows():
            c = pr.counts[r["method"]]
            assert r["detected_fraction"] == pytest.approx(1.0 - delay_summary(c, cfg.onset)["never_detected_fraction"])
            assert r["mean_detection_delay"] == pytest.approx(float(np.mean(
                pr.detection_delay[r["method"]][np.isfinite(pr.detection_delay[r["method"]])])), nan_ok=True)
