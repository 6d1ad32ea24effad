"""Configurations several at once (fdsim.simulation.configs): the same numbers in
the same order as one after another, failures that stop the rest, a callback that
is never entered twice at once, and the BLAS limits put back."""
import threading
import time

import pandas as pd
import pytest
from threadpoolctl import threadpool_info, threadpool_limits

import fdsim
from fdsim.simulation.configs import run_configs


def _task(i, log):
    def task(*, jobs, progress):
        log.append((i, jobs))
        if progress:
            progress(f"c{i}", 1, 1)
        return i * i
    return task


@pytest.mark.parametrize("jobs,concurrent", [(1, True), (2, True), (3, True), (2, False)])
def test_results_come_back_in_order_with_the_threads_shared(jobs, concurrent):
    log = []
    out = run_configs([_task(i, log) for i in range(7)], jobs, concurrent=concurrent)
    assert out == [i * i for i in range(7)]
    # Several at once: one thread each (jobs // running); one after another: all of them.
    per_task = 1 if (concurrent and jobs > 1) else jobs
    assert sorted(log) == [(i, per_task) for i in range(7)]
    one = []
    assert run_configs([_task(0, one)], 2) == [0] and one == [(0, 2)]       # alone: every thread


def test_the_first_failure_stops_the_others_and_is_raised():
    seen = {"blocks": 0}

    def failing(*, jobs, progress):
        time.sleep(0.05)
        raise ValueError("plan of c0 failed")

    def long(*, jobs, progress):
        for k in range(2000):                      # 2000 "blocks" of 10 ms: 20 s if never stopped
            time.sleep(0.01)
            seen["blocks"] += 1
            progress("c1", k, 2000)
        return "finished"

    t0 = time.perf_counter()
    with pytest.raises(ValueError, match="plan of c0 failed"):
        run_configs([failing, long], 2)
    assert time.perf_counter() - t0 < 5 and seen["blocks"] < 400


def test_the_progress_callback_is_never_entered_by_two_threads_at_once():
    inside, overlaps = [0], [0]

    def callback(label, done, total):
        inside[0] += 1
        if inside[0] > 1:
            overlaps[0] += 1
        time.sleep(0.0005)
        inside[0] -= 1

    def task(*, jobs, progress):
        for k in range(200):
            progress("c", k, 200)

    run_configs([task, task], 2, callback)
    assert overlaps[0] == 0
    # Negative control: the same callback from two bare threads does overlap.
    threads = [threading.Thread(target=task, kwargs={"jobs": 1, "progress": callback}) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert overlaps[0] > 0


def test_blas_threads_are_put_back():
    # From two BLAS threads (the test workers keep one), so that putting them back shows.
    with threadpool_limits(limits=2, user_api="blas"):
        before = [(i["internal_api"], i["num_threads"]) for i in threadpool_info()]
        if not any(i["user_api"] == "blas" and i["num_threads"] == 2 for i in threadpool_info()):
            pytest.skip("this BLAS cannot run two threads")

        def task(*, jobs, progress):
            return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]

        inner = run_configs([task, task, task], 2)
        assert all(n == 1 for x in inner for n in x)          # one BLAS thread while they share the cores
        assert [(i["internal_api"], i["num_threads"]) for i in threadpool_info()] == before


def test_a_whole_study_does_not_depend_on_the_threads():
    """Every table of a study (each disturbance model, each fault, the power curve
    and the paired comparison) is the same with one thread as with two, where the
    configurations run two at once."""
    sc = fdsim.load_scenario("vehicle")
    kw = dict(runs=600, steps=30, seed=5, methods=("hybrid", "bounded"), power=True, power_runs=150,
              progress=False)
    one, two = fdsim.validate(sc, jobs=1, **kw), fdsim.validate(sc, jobs=2, **kw)
    for name in ("false_alarm", "detection", "per_step", "power"):
        a, b = getattr(one.study, name), getattr(two.study, name)
        assert len(a) > 3
        pd.testing.assert_frame_equal(a, b)
    pd.testing.assert_frame_equal(one.comparison.table, two.comparison.table)
    assert one.study.false_alarm["disturbance"].nunique() == 3 and one.study.detection["fault"].nunique() == 4
    # Negative control: another seed changes the tables this test compares.
    other = fdsim.validate(sc, jobs=2, **{**kw, "seed": 6})
    assert not other.study.per_step["alarms"].equals(two.study.per_step["alarms"])


def test_the_own_mdf_power_and_the_mission_curves_do_not_depend_on_the_threads():
    from fdsim.report.mission import mission_curves
    from fdsim.report.pipeline import own_mdf_power

    sc = fdsim.load_scenario("vehicle")
    an = fdsim.analyse(sc)
    power = pd.DataFrame([{"method": m, "disturbance": "uniform", "fault": f, "magnitude_mdf": x, "runs": 300}
                          for m in ("hybrid", "bounded") for f in ("f1", "s2") for x in (0.5, 1.0, 2.0)])
    one, two = own_mdf_power(sc, an, power, jobs=1), own_mdf_power(sc, an, power, jobs=2)
    assert len(one) == 6 and one["rate"].nunique() > 1
    pd.testing.assert_frame_equal(one, two)
    kw = dict(Ts=(10, 20, 50), sim_Ts=(20,), samples=2000, runs=200, seed=3)
    a, b = mission_curves(sc, an, jobs=1, **kw), mission_curves(sc, an, jobs=2, **kw)
    for name in ("gaussian", "simulated"):
        assert len(getattr(a, name)) > 3
        pd.testing.assert_frame_equal(getattr(a, name), getattr(b, name))
    assert list(a.gaussian["T"].drop_duplicates()) == [10, 20, 50]          # in the order of the horizons


def test_the_study_takes_the_configurations_it_shares_with_the_comparison(monkeypatch):
    """With a comparison method the paired comparison runs first, and the study takes
    its healthy and 1 x MDF configurations under the first model (the same healthy runs,
    plan, blocks and detectors, each fault a shift of them): the tables are those of the
    study alone, which simulates the healthy runs of each model once per group of
    configurations (two groups on two threads), and the bar's total is what was tallied."""
    import fdsim.study.core as core
    from fdsim.model.config import config_from_kwargs
    from fdsim.study.pipeline import run as run_pipeline
    from fdsim.study.progress import study_runs

    sc = fdsim.load_scenario("vehicle")
    an = fdsim.analyse(sc)
    cfg = config_from_kwargs(sc.config, runs=600, steps=30, seed=8, methods=("hybrid", "bounded", "chi2"),
                             power=False, disturbances=("uniform", "vertex"), jobs=2)
    assert core.shares_comparison_runs(cfg) and core.shared_configurations(sc, an, cfg) == 5
    calls = {"run": 0, "run_group": 0}

    def counting(name, real):
        def f(*a, **k):
            calls[name] += 1
            return real(*a, **k)
        return f

    for name in calls:
        monkeypatch.setattr(core, name, counting(name, getattr(core, name)))
    seen: dict = {}
    res = run_pipeline(sc, cfg, analysis=an, progress=lambda label, done, total: seen.__setitem__(label, done))
    taken = dict(calls)
    calls.update(run=0, run_group=0)
    alone = core.run_study(sc, an, cfg)
    # 2 models x (healthy + 4 faults) in two groups each; the first model's 5 are shared.
    assert (taken, calls) == ({"run": 0, "run_group": 2}, {"run": 0, "run_group": 4})
    for name in ("false_alarm", "detection", "per_step", "confusion"):
        pd.testing.assert_frame_equal(getattr(res.study, name), getattr(alone, name))
    assert sum(seen.values()) == study_runs(sc, an, cfg, comparison=True)
    # Negative control: counts taken from another configuration (a fault's for the healthy one) change the tables.
    wrong = {("healthy", "uniform"): res.comparison.counts[("fault", "f1", an.faults[0].mdf, "uniform")]}
    bad = core.run_study(sc, an, cfg, shared=wrong)
    assert not bad.false_alarm["rate"].equals(alone.false_alarm["rate"])
