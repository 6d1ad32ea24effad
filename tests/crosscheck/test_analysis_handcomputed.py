"""Closed-form cases of the whole analysis, worked out by hand.

Scalar system (n_x = n_y = 1)
-----------------------------
Plant ``x+ = A x + G f + E_z w_z + E_g w_g``, ``y = C x + P s + F_z v_z + F_g v_g``
with ``C = 1``, ``A = 1.2``, ``L = 0.7``, so ``a = A - L C = 0.5``.

Bounded part (6a): ``e+ = a e + E_z w_z - L F_z v_z`` with ``E_z = F_z = 1``,
``|w_z| <= w``, ``|v_z| <= v``.  The input set is the interval of half-width
``b = w + L v`` and the mRPI set is ``sum_i a^i [-b, b] = [-e*, e*]`` with
``e* = b / (1 - a)``.  For a scalar, ``a^s W = a^s W`` exactly, so the
contraction factor is ``a^s``, the scale is ``1 / (1 - a^s)`` and the Rakovic
outer approximation ``(1 - a^s)^{-1} sum_{i<s} a^i W`` is ``[-e*, e*]`` exactly.

(8): ``R_z = C E_z + F_z V_z = [-(e* + v), e* + v]``, i.e. ``rz = e* + v``.

Gaussian part (6b): ``e_g+ = a e_g + E_g w_g - L F_g v_g``; the input variance is
``gamma = E_g^2 Q_w + L^2 F_g^2 Q_v`` and the stationary variance solves
``Phi = a^2 Phi + gamma``: ``Phi = gamma / (1 - a^2)`` (9b).  The mean solves
``beta = a beta + E_g w_c - L F_g v_c``: ``beta = (E_g w_c - L F_g v_c) / (1 - a)``
(9a).  By (10) ``r_g ~ N(mu, Q)`` with ``mu = beta + F_g v_c`` and
``Q = Phi + F_g^2 Q_v``.

Theorem 5.1 in R^1: ``R_g = [mu - c sqrt(Q), mu + c sqrt(Q)]`` with
``c = sqrt(chi2_1(1 - alpha)) = Phi_N^{-1}(1 - alpha / 2)`` (a chi-square with one
degree of freedom is a squared standard normal), which is also the exact box,
so both confidence sets coincide and have probability exactly ``1 - alpha``.

Halfwidth of ``R = R_z + R_g``: ``hR = rz + c sqrt(Q)``.  ``R + (-R)`` is the
interval ``[-2 hR, 2 hR]``.

Actuator fault ``G = 1``: ``lambda = C (1 - a)^{-1} G = 1 / (1 - a) = 2`` and the
MDF is the distance to the boundary of ``[-2 hR, 2 hR]`` along ``lambda``, in
fault units: ``f* = 2 hR / |lambda| = 2 hR (1 - a) = hR``.

Sensor fault ``P = 1`` (Remark 5.3): at steady state ``e = a e - L s``, so
``e = -L s / (1 - a)`` and ``r = C e + s = (1 - L / (1 - a)) s``:
``sigma = 1 - 0.7 / 0.5 = -0.4`` and ``s* = 2 hR / |sigma| = 5 hR``.
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from fdsim.analysis.core import analyse, bounded_disturbance_set
from fdsim.sets.invariant import mrpi_outer
from fdsim.analysis.mdf import fault_direction
from fdsim.model.linear import make_model
from fdsim.sets.zonotope import Zonotope

ALPHA = 0.05

# scalar data
A1, L1, a1 = 1.2, 0.7, 0.5
w1, v1 = 0.02, 0.01
Eg1, Fg1, Qw1, Qv1 = 0.3, 0.5, 0.04, 0.01


def scalar_model(w_mean=0.0, v_mean=0.0, w_c=0.0, v_c=0.0):
    return make_model(
        A=[[A1]], C=[[1.0]], L=[[L1]], E_z=[[1.0]], F_z=[[1.0]],
        W_z=Zonotope([w_c], [[w1]]), V_z=Zonotope([v_c], [[v1]]),
        E_g=[[Eg1]], F_g=[[Fg1]], Q_w=[[Qw1]], Q_v=[[Qv1]],
        G=[[1.0]], P=[[1.0]], w_mean=[w_mean], v_mean=[v_mean],
    )


def scalar_hand():
    e_star = (w1 + L1 * v1) / (1 - a1)                  # = 0.054
    rz = e_star + v1                                    # = 0.064
    gamma = Eg1 ** 2 * Qw1 + L1 ** 2 * Fg1 ** 2 * Qv1   # = 0.004825
    Phi = gamma / (1 - a1 ** 2)
    Q = Phi + Fg1 ** 2 * Qv1
    c = stats.norm.ppf(1 - ALPHA / 2)
    hR = rz + c * np.sqrt(Q)
    return dict(e_star=e_star, rz=rz, gamma=gamma, Phi=Phi, Q=Q, c=c, hR=hR)


def test_scalar_hand_numbers_are_what_the_comment_says():
    h = scalar_hand()
    assert h["e_star"] == pytest.approx(0.054, rel=1e-12)
    assert h["rz"] == pytest.approx(0.064, rel=1e-12)
    assert h["gamma"] == pytest.approx(0.004825, rel=1e-12)
    assert np.sqrt(stats.chi2.ppf(1 - ALPHA, 1)) == pytest.approx(h["c"], rel=1e-12)


def test_scalar_mrpi_interval():
    m = scalar_model()
    h = scalar_hand()
    mrpi = mrpi_outer(m.A_cl, bounded_disturbance_set(m))
    assert mrpi.method == "rakovic" and mrpi.converged
    assert mrpi.a == pytest.approx(a1 ** mrpi.terms, rel=1e-9)
    assert mrpi.scale == pytest.approx(1 / (1 - a1 ** mrpi.terms), rel=1e-12)
    lo, hi = mrpi.set.interval_hull()
    # outer, and within the reported Hausdorff bound of the exact interval
    assert hi[0] >= h["e_star"] * (1 - 1e-12) and lo[0] <= -h["e_star"] * (1 - 1e-12)
    assert abs(hi[0] - h["e_star"]) <= mrpi.hausdorff_bound + 1e-15
    assert abs(lo[0] + h["e_star"]) <= mrpi.hausdorff_bound + 1e-15
    # in R^1 the Rakovic approximation is exact (see the module docstring)
    assert hi[0] == pytest.approx(h["e_star"], rel=1e-12)
    assert mrpi.hausdorff_bound <= mrpi.rtol * h["e_star"] * 1.0001 + 1e-15


@pytest.mark.parametrize("confidence_set", ["paper", "exact-box"])
def test_scalar_analysis_closed_form(confidence_set):
    h = scalar_hand()
    an = analyse(scalar_model(), ALPHA, confidence_set)
    np.testing.assert_allclose(an.gaussian.Phi, [[h["Phi"]]], rtol=1e-12)
    np.testing.assert_allclose(an.gaussian.Q, [[h["Q"]]], rtol=1e-12)
    assert an.confidence.radius == pytest.approx(h["c"], rel=1e-12)
    assert an.confidence.probability == pytest.approx(1 - ALPHA, abs=1e-12)
    lo, hi = an.R_z.interval_hull()
    assert hi[0] == pytest.approx(h["rz"], rel=1e-10) and lo[0] == pytest.approx(-h["rz"], rel=1e-10)
    lo, hi = an.R.interval_hull()
    assert hi[0] == pytest.approx(h["hR"], rel=1e-10) and lo[0] == pytest.approx(-h["hR"], rel=1e-10)

    act = an.fault("actuator", 1)
    assert act.direction[0] == pytest.approx(1 / (1 - a1), rel=1e-12)
    assert act.mdf == pytest.approx(2 * h["hR"] * (1 - a1), rel=1e-6)
    assert act.mdf == pytest.approx(h["hR"], rel=1e-6)
    sen = an.fault("sensor", 1)
    assert sen.direction[0] == pytest.approx(1 - L1 / (1 - a1), rel=1e-12)
    assert sen.direction[0] == pytest.approx(-0.4, rel=1e-12)
    assert sen.mdf == pytest.approx(5 * h["hR"], rel=1e-6)
    for f in (act, sen):
        assert f.method == "facets+lp"
        assert f.mdf_facets == pytest.approx(f.mdf_lp, rel=1e-6)


def test_scalar_means_shift_centre_not_mdf():
    # beta = (E_g w_c - L F_g v_c) / (1 - a) = (0.03 + 0.07) / 0.5 = 0.2,
    # mu = beta + F_g v_c = 0.2 - 0.1 = 0.1.
    an0 = analyse(scalar_model(), ALPHA)
    an = analyse(scalar_model(w_mean=0.1, v_mean=-0.2), ALPHA)
    assert an.gaussian.beta[0] == pytest.approx(0.2, rel=1e-12)
    assert an.gaussian.mu[0] == pytest.approx(0.1, rel=1e-12)
    assert an.R.center[0] == pytest.approx(0.1, rel=1e-12)
    for f0, f in zip(an0.faults, an.faults):
        assert f.mdf == pytest.approx(f0.mdf, rel=1e-12)


# ---------------------------------------------------------------------------
# 2-D case with A_cl = 0.5 I (as in the vehicle), everything axis-aligned.
#
# C = I, L = diag(l), A = 0.5 I + L, E_z = F_z = I, W_z = box(w), V_z = box(v).
# The input set of (6a) is box(w) + box(L v) = box(b) with b = w + l * v
# (parallel generators add up).  A_cl^s box(b) = 0.5^s box(b) exactly, so as in
# R^1 the approximation is exact: E_z = sum_i 0.5^i box(b) = box(b / (1 - 0.5))
# = box(2 b).  R_z = box(2 b + v).
# Diagonal E_g, F_g, Q_w, Q_v give a diagonal Q = Phi + F_g Q_v F_g^T with
# Phi_i = gamma_i / (1 - 0.25), gamma_i = E_g,i^2 Q_w,i + l_i^2 F_g,i^2 Q_v,i, so
# R_g = box(c sqrt(Q_i)) with c = sqrt(chi2_2(1 - alpha)) = sqrt(-2 ln alpha)
# (the chi-square with 2 degrees of freedom is exponential with mean 2).
# R = box(hR), hR_i = 2 b_i + v_i + c sqrt(Q_i), and R + (-R) = box(2 hR).
#
# The distance from 0 to the boundary of box(2 hR) along lambda is
# min_i 2 hR_i / |lambda_i|.  With (I - A_cl)^{-1} = 2 I:
#   G_1 = e_1:    lambda = (2, 0)  -> f* = hR_1
#   G_2 = (1, 1): lambda = (2, 2)  -> f* = min(hR_1, hR_2)
#   G_3 = 0:      lambda = 0       -> no MDF (inf)
#   P_1 = e_2: sigma = (I - 2 L) e_2 = (0, 1 - 2 l_2)  -> s* = 2 hR_2 / (1 - 2 l_2)
#   P_2 = e_1: sigma = (1 - 2 l_1, 0)                    -> s* = 2 hR_1 / (1 - 2 l_1)
# ---------------------------------------------------------------------------
l2d = np.array([0.3, 0.2])
w2d = np.array([0.01, 0.03])
v2d = np.array([0.02, 0.01])
Eg2d, Fg2d = np.array([0.4, 0.2]), np.array([0.3, 0.6])
Qw2d, Qv2d = np.array([0.01, 0.02]), np.array([0.01, 0.005])


def model_2d(c_w=(0.0, 0.0), c_v=(0.0, 0.0)):
    return make_model(
        A=0.5 * np.eye(2) + np.diag(l2d), C=np.eye(2), L=np.diag(l2d),
        E_z=np.eye(2), F_z=np.eye(2),
        W_z=Zonotope(c_w, np.diag(w2d)), V_z=Zonotope(c_v, np.diag(v2d)),
        E_g=np.diag(Eg2d), F_g=np.diag(Fg2d), Q_w=np.diag(Qw2d), Q_v=np.diag(Qv2d),
        G=[[1.0, 1.0, 0.0], [0.0, 1.0, 0.0]], P=[[0.0, 1.0], [1.0, 0.0]],
    )


def hand_2d(c):
    b = w2d + l2d * v2d
    gamma = Eg2d ** 2 * Qw2d + l2d ** 2 * Fg2d ** 2 * Qv2d
    Q = gamma / 0.75 + Fg2d ** 2 * Qv2d
    hR = 2 * b + v2d + c * np.sqrt(Q)
    return b, Q, hR


@pytest.mark.parametrize("confidence_set", ["paper", "exact-box"])
def test_2d_closed_form(confidence_set):
    if confidence_set == "paper":
        c = np.sqrt(-2 * np.log(ALPHA))
    else:  # each whitened axis holds (1 - alpha)^(1/2)
        c = stats.norm.ppf((1 + np.sqrt(1 - ALPHA)) / 2)
    b, Q, hR = hand_2d(c)
    an = analyse(model_2d(), ALPHA, confidence_set)
    assert an.mrpi.method == "rakovic"
    lo, hi = an.mrpi.set.interval_hull()
    np.testing.assert_allclose(hi, 2 * b, rtol=1e-12)
    np.testing.assert_allclose(lo, -2 * b, rtol=1e-12)
    np.testing.assert_allclose(an.gaussian.Q, np.diag(Q), rtol=1e-12, atol=1e-18)
    assert an.confidence.radius == pytest.approx(c, rel=1e-12)
    lo, hi = an.R.interval_hull()
    np.testing.assert_allclose(hi, hR, rtol=1e-10)
    # R is the box itself, not just inside it: its support along the diagonal
    # is the sum of the half-widths.
    assert an.R.support([1.0, 1.0]) == pytest.approx(hR.sum(), rel=1e-10)
    assert an.R.support([1.0, -1.0]) == pytest.approx(hR.sum(), rel=1e-10)

    expected = {
        ("actuator", 1): hR[0],
        ("actuator", 2): min(hR),
        ("sensor", 1): 2 * hR[1] / (1 - 2 * l2d[1]),
        ("sensor", 2): 2 * hR[0] / (1 - 2 * l2d[0]),
    }
    for (kind, i), value in expected.items():
        f = an.fault(kind, i)
        assert f.mdf == pytest.approx(value, rel=1e-6), (kind, i)
        assert f.mdf_facets == pytest.approx(value, rel=1e-6)
        assert f.mdf_lp == pytest.approx(value, rel=1e-6)
    np.testing.assert_allclose(an.fault("actuator", 1).direction, [2.0, 0.0], atol=1e-14)
    np.testing.assert_allclose(an.fault("sensor", 1).direction, [0.0, 1 - 2 * l2d[1]], atol=1e-14)


def test_zero_fault_direction_has_no_mdf():
    an = analyse(model_2d(), ALPHA)
    f = an.fault("actuator", 3)
    assert np.all(f.direction == 0)
    assert f.mdf == np.inf
    assert f.method == "none"
    assert f.mdf_facets is None and f.mdf_lp is None and f.faulty_set is None
    assert f.agreement is None


def test_centres_2d_closed_form():
    # c_e = (I - 0.5 I)^{-1} (E_z c_w - L F_z c_v) = 2 (c_w - l * c_v)
    c_w, c_v = np.array([0.05, -0.02]), np.array([0.01, 0.03])
    an0 = analyse(model_2d(), ALPHA)
    an = analyse(model_2d(c_w, c_v), ALPHA)
    np.testing.assert_allclose(an.mrpi.set.center, 2 * (c_w - l2d * c_v), rtol=1e-12)
    # R_z centre: C c_e + F_z c_v
    np.testing.assert_allclose(an.R_z.center, 2 * (c_w - l2d * c_v) + c_v, rtol=1e-12)
    np.testing.assert_allclose(an.R.generators, an0.R.generators, rtol=0, atol=1e-15)
    for f0, f in zip(an0.faults, an.faults):
        assert f.mdf == pytest.approx(f0.mdf, rel=1e-12)


def test_centres_random_model(make_random_model, rebuild_model):
    rng = np.random.default_rng(11)
    m0 = make_random_model(rng, 3, 2, centres=False)
    c_w, c_v = rng.uniform(-0.2, 0.2, m0.E_z.shape[1]), rng.uniform(-0.2, 0.2, m0.F_z.shape[1])
    m = rebuild_model(m0, W_z=Zonotope(c_w, m0.W_z.generators), V_z=Zonotope(c_v, m0.V_z.generators))
    an0, an = analyse(m0, ALPHA), analyse(m, ALPHA)
    c_e = np.linalg.solve(np.eye(3) - m.A_cl, m.E_z @ c_w - m.L @ m.F_z @ c_v)
    assert np.linalg.norm(c_e) > 1e-2          # the shift is not negligible
    np.testing.assert_allclose(an.mrpi.set.center, c_e, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(an.R.center - an0.R.center, m.C @ c_e + m.F_z @ c_v, rtol=1e-10, atol=1e-14)
    for f0, f in zip(an0.faults, an.faults):
        assert f.mdf == pytest.approx(f0.mdf, rel=1e-9)
        np.testing.assert_allclose(f.direction, fault_direction(m0, f.kind, f.index), rtol=1e-12)
