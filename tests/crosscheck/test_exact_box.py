"""Two-sided checks where the theory gives equality.

With the exact-probability box (``confidence_set = "exact-box"``: half-width
``Phi^{-1}((1 + (1 - alpha)^{1/r}) / 2)`` on each of the ``r`` whitened axes,
probability exactly ``1 - alpha``) and a negligible bounded part (``W_z``,
``V_z`` of radius 1e-9, so that ``R`` is ``R_g`` up to 1e-9 of its size), the
steady false-alarm rate of the hybrid detector *equals* alpha.  A one-sided
verdict (rate <= alpha) cannot see an error that makes the detector too
cautious; the two-sided check does: the 99% Clopper-Pearson interval must
contain alpha.  Negative control: the paper's box (the box around the
chi-square ellipsoid, probability ``(2 Phi(c) - 1)^2 = 0.9715`` for
``n_y = 2``, ``alpha = 0.05``) gives a rate whose interval lies below alpha.
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from fdsim.analysis import analyse
from fdsim.methods.registry import hybrid_detector
from fdsim.model.scenario import load_scenario
from fdsim.sets.zonotope import Zonotope
from fdsim.simulation.engine import make_plan, run
from fdsim.stats import check_rate

from conftest import rebuild

SIZES = {"default": 40_000, "slow": {"vehicle": 400_000, "manipulator": 100_000}}


def _negligible_bounded(name):
    sc = load_scenario(f"scenarios/{name}.toml")
    m = sc.model
    tiny = rebuild(m, W_z=Zonotope.box(np.full(m.W_z.dim, 1e-9)), V_z=Zonotope.box(np.full(m.V_z.dim, 1e-9)))
    return sc, tiny


def _rate(sc, model, confidence_set, dist, runs, seed):
    an = analyse(model, sc.alpha, confidence_set, sc.mrpi_rtol)
    plan = make_plan(model, an, steps=sc.simulation.steps, disturbance=dist, init="stationary")
    c = run(plan, [hybrid_detector(an)], runs, [seed, 8], jobs=2)["hybrid"]
    return an, check_rate(c.alarms[-1], c.runs, sc.alpha, 0.99)


def _check(name, dist, runs):
    sc, model = _negligible_bounded(name)
    an, chk = _rate(sc, model, "exact-box", dist, runs, sc.simulation.seed)
    assert an.confidence.probability == pytest.approx(1 - sc.alpha, abs=1e-12)
    assert chk.ci_low <= sc.alpha <= chk.ci_high, chk
    return sc, model


@pytest.mark.parametrize("dist", ["uniform", "vertex"])
def test_exact_box_rate_equals_alpha(dist):
    sc, model = _check("vehicle", dist, SIZES["default"])
    # Negative control: the paper's box is larger, and the two-sided check sees it.
    an, paper = _rate(sc, model, "paper", dist, SIZES["default"], sc.simulation.seed)
    c = float(np.sqrt(stats.chi2.ppf(1 - sc.alpha, 2)))
    assert an.confidence.probability == pytest.approx((2 * stats.norm.cdf(c) - 1) ** 2, rel=1e-12)
    assert paper.ci_high < sc.alpha, paper
    assert paper.ci_low <= 1 - an.confidence.probability <= paper.ci_high, paper


@pytest.mark.slow
@pytest.mark.parametrize("name", ["vehicle", "manipulator"])
def test_exact_box_rate_equals_alpha_large(name):
    _check(name, "uniform", SIZES["slow"][name])
