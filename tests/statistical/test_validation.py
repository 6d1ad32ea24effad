"""Seeded Monte Carlo validation of the 1 - alpha guarantee (Theorem 5.2).

The default run is sized to a few seconds per scenario; the ``slow`` versions
(``pytest -m slow``) use many more runs.  Verdicts use the upper end of a 99%
Clopper-Pearson interval at the evaluation step K (one independent sample per run).
"""
from __future__ import annotations

import pytest

from fdsim.analysis.core import analyse
from fdsim.simulation.detectors import SetDetector
from fdsim.model.scenario import load_scenario
from fdsim.simulation.engine import make_plan, run
from fdsim.stats import clopper_pearson, steady_rate
from fdsim.study.core import options_from_scenario, run_study

SIZES = {"default": 8192, "slow": 100_000}


def _setup(name, gaussian_scale=1.0):
    sc = load_scenario(f"scenarios/{name}.toml")
    return sc, analyse(sc.model, sc.alpha, sc.confidence_set, sc.mrpi_rtol, gaussian_scale=gaussian_scale)


def _study(name, runs):
    sc, an = _setup(name)
    opts = options_from_scenario(sc, runs=runs, power=False, methods=("hybrid",))
    return sc, run_study(sc, an, opts)


def _healthy_rates(name, runs, gaussian_scale, disturbances):
    sc, an = _setup(name, gaussian_scale)
    det = SetDetector.from_sets("hybrid", an.R, an.faults)
    s = sc.simulation
    out = {}
    for d in disturbances:
        plan = make_plan(sc.model, an, steps=s.steps, disturbance=d, init=s.init)
        out[d] = steady_rate(run(plan, [det], runs, [s.seed, 99], s.jobs)["hybrid"], s.level)
    return sc, out


def _check_guarantee(name, runs):
    sc, res = _study(name, runs)
    fa = res.false_alarm.set_index("disturbance")
    for d in ("uniform", "vertex", "worst"):
        assert fa.loc[d, "ci_high"] <= sc.alpha, (d, fa.loc[d].to_dict())
        assert fa.loc[d, "verdict"] == "holds"
    det = res.detection
    assert len(det) == 3 * len(sc.all_faults())
    assert (det["magnitude_mdf"] == 1.0).all()
    assert (det["ci_high"] <= sc.alpha).all(), det[["fault", "disturbance", "ci_high"]]
    assert (det["verdict"] == "holds").all()
    # The evaluation step is at steady state: the fault transient has died out.
    assert (det["transient_at_K"] < 1e-3).all()
    # The worst case is the hardest admissible input: more false alarms than random
    # sampling inside the boxes or at their vertices ...
    assert fa.loc["worst", "rate"] > fa.loc["uniform", "rate"], fa["rate"].to_dict()
    assert fa.loc["worst", "rate"] >= fa.loc["vertex", "rate"], fa["rate"].to_dict()
    # ... and, for every fault, at least as many misses as uniform sampling.
    miss = det.pivot(index="fault", columns="disturbance", values="rate")
    assert len(miss) == len(sc.all_faults())
    assert (miss["worst"] >= miss["uniform"]).all(), miss


@pytest.mark.parametrize("name", ["vehicle", "manipulator"])
def test_guarantee_holds(name):
    _check_guarantee(name, SIZES["default"])


@pytest.mark.slow
@pytest.mark.parametrize("name", ["vehicle", "manipulator"])
def test_guarantee_holds_large(name):
    _check_guarantee(name, SIZES["slow"])


@pytest.mark.parametrize("name", ["vehicle", "manipulator"])
@pytest.mark.parametrize("disturbance, gaussian_scale", [("uniform", 0.35), ("worst", 0.5)])
def test_negative_control_shrunk_set_is_caught(name, disturbance, gaussian_scale):
    """With the Gaussian part of R shrunk, the verdict must say the guarantee is
    violated: the lower end of the interval, not only the rate, is above alpha.
    Random sampling needs a harder shrink (0.35) than the adversary (0.5) for the
    violation to be clear at this size; both clear alpha by more than twice."""
    sc, out = _healthy_rates(name, SIZES["default"], gaussian_scale, (disturbance,))
    st = out[disturbance]
    assert st["lo"] > 2 * sc.alpha, st


def test_clopper_pearson_closed_forms():
    # k = 0: upper = 1 - (a/2)^(1/n); k = n: lower = (a/2)^(1/n)
    lo, hi = clopper_pearson(0, 100, 0.99)
    assert lo == 0.0 and hi == pytest.approx(1 - 0.005 ** (1 / 100), rel=1e-12)
    lo, hi = clopper_pearson(100, 100, 0.99)
    assert hi == 1.0 and lo == pytest.approx(0.005 ** (1 / 100), rel=1e-12)
    lo, hi = clopper_pearson(30, 100, 0.99)
    assert lo < 0.3 < hi
