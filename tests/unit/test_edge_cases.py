"""Edge cases: nearly singular noise, flat healthy sets, the hiding adversary,
and the multiplicity-adjusted worst-case verdict."""
from __future__ import annotations

import copy
import tomllib

import numpy as np
import pytest

from fdsim.analysis.core import analyse
from fdsim.simulation.detectors import SetDetector
from fdsim.model.scenario import scenario_from_dict
from fdsim.simulation.engine import Counts, FaultInjection, make_plan, run
from fdsim.stats import Elimination, clopper_pearson, worst_vertex


def _flat_vehicle(eps: float):
    """Vehicle data with a second output that is 0.7 x the first one, plus ``eps``
    of Gaussian noise: R is flat (eps = 0) or nearly flat (eps > 0)."""
    with open("scenarios/vehicle.toml", "rb") as fh:
        d = copy.deepcopy(tomllib.load(fh))
    d["plant"]["C"] = [[1.0, 0.0], [0.7, 0.0]]
    d["observer"]["L"] = [[1.1043 * 0.5, 1.1043 * 0.5 / 0.7], [36.17 * 0.5, 36.17 * 0.5 / 0.7]]
    d["bounded"]["F_z"] = [[0.4218, 0.7922], [0.7 * 0.4218, 0.7 * 0.7922]]
    d["gaussian"]["F_g"] = [[0.6557, 0.8491], [0.7 * 0.6557 + eps, 0.7 * 0.8491]]
    sc = scenario_from_dict(d, "flat")
    return sc, analyse(sc.model, sc.alpha)


@pytest.mark.parametrize("eps", [1e-7, 1e-6, 1e-4])
def test_tiny_noise_directions_keep_their_width(eps):
    """A variance of 1e-15 relative is still variance: R_g keeps that direction,
    and the false-alarm rate stays below alpha."""
    sc, an = _flat_vehicle(eps)
    assert an.confidence.rank == 2
    det = SetDetector.from_sets("hybrid", an.R, an.faults)
    c = run(make_plan(sc.model, an, steps=20, disturbance="uniform"), [det], 4000, [3], jobs=2)["hybrid"]
    hi = clopper_pearson(int(c.alarms[-1]), c.runs, 0.99)[1]
    assert hi <= sc.alpha


@pytest.mark.parametrize("eps", [0.0, 1e-7])
def test_flat_R_gives_degenerate_mdf_not_a_false_violation(eps):
    """Across a (nearly) flat R the MDF shift is at round-off level: flagged
    degenerate and left out of simulation, rather than reported as a violation."""
    sc, an = _flat_vehicle(eps)
    bad = [f for f in an.faults if f.method == "degenerate"]
    assert bad, "a fault direction leaving the flat R must be flagged"
    for f in bad:
        assert not f.simulable and f.mdf * np.linalg.norm(f.direction) < 1e-6
    assert all(f.simulable for f in an.faults if f.method != "degenerate")
    _, regular = _flat_vehicle(1e-4)
    assert all(f.simulable for f in regular.faults)            # negative control
    det = SetDetector.from_sets("hybrid", an.R, an.faults)
    assert set(det.fault_labels).isdisjoint({f.label for f in bad})


def test_hiding_adversary_pushes_across_the_touching_facet():
    with open("scenarios/vehicle.toml", "rb") as fh:
        sc = scenario_from_dict(tomllib.load(fh), "vehicle")
    an = analyse(sc.model, sc.alpha)
    for f in an.faults:
        plan = make_plan(sc.model, an, steps=30, disturbance="worst", fault=FaultInjection(f.kind, f.index, f.mdf))
        d = plan.worst_directions[:, 0]
        assert np.allclose(d, -f.facet_normal / np.linalg.norm(f.facet_normal))
        assert f.facet_normal @ f.direction > 0      # the facet faces the fault


def _counts_with(vertex_runs, vertex_alarms):
    n = int(np.sum(vertex_runs))
    c = Counts.zeros(20, 10, 4, len(vertex_runs))
    c.runs = n
    c.vertex_runs[:] = vertex_runs
    c.vertex_alarms[:] = vertex_alarms
    return c


def test_worst_vertex_interval_is_bonferroni_adjusted_over_vertices_and_rounds():
    runs = np.full(10, 1000)
    alarms = np.array([10, 12, 9, 11, 30, 10, 8, 12, 11, 10])
    elim = Elimination.make(10, 10_000, 0.99)
    assert elim.arms == 10 and elim.rounds == 6          # 250, 500, ..., 8000 runs per vertex
    wv = worst_vertex(_counts_with(runs, alarms), np.eye(2)[:, [0] * 10], elim, 0.05)
    assert wv["groups"] == 10 and wv["vertices_from"] == 4 and wv["rate"] == pytest.approx(0.03)
    plain = clopper_pearson(30, 1000, 0.99)[1]
    adjusted = clopper_pearson(30, 1000, 1 - 0.01 / 60)[1]
    assert wv["ci_high"] == pytest.approx(adjusted) and wv["max_ci_high"] == pytest.approx(adjusted)
    # Unadjusted the vertex would hold (upper 0.0475 <= 0.05); adjusted for 10 x 6 intervals it does not.
    assert plain < 0.05 < adjusted
    assert wv["level"] == pytest.approx(1 - 0.01 / 60) and wv["verdict"] == "inconclusive"
