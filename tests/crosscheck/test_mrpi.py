"""The outer approximation E_z of the mRPI set of (6a).

The guarantee is for EVERY admissible bounded input sequence, so the main check
drives (6a) with the worst-case inputs for a direction ``d``: the input at lag
``j`` before the evaluation step maximises ``d . A_cl^j (E_z w_z - L F_z v_z)``,
i.e. ``w_z = c_w + H_w sign(H_w^T E_z^T A_cl^{jT} d)`` and likewise for ``v_z``.
After ``N >= terms`` steps ``d . e_N`` is the support of the partial sum
``F_N`` in ``d``, a lower bound of the true mRPI support, so it must lie between
``h_{E_z}(d) - hausdorff_bound * ||d||_1`` and ``h_{E_z}(d)``.
"""
from __future__ import annotations

import warnings

import numpy as np
import pytest

from fdsim.analysis.core import bounded_disturbance_set
from fdsim.errors import FdsimError
from fdsim.sets.invariant import mrpi_outer
from fdsim.sets.zonotope import Zonotope

RANDOM_SHAPES = [(2, 1, 1), (3, 2, 2), (4, 2, 3), (5, 3, 4)]   # (n_x, n_y, seed)


def _mrpi(model, **kw):
    return mrpi_outer(model.A_cl, bounded_disturbance_set(model), **kw)


def _models(request_param, manipulator, vehicle, make_random_model):
    if request_param == "manipulator":
        return manipulator.model
    if request_param == "vehicle":
        return vehicle.model
    n_x, n_y, seed = request_param
    return make_random_model(np.random.default_rng(seed), n_x, n_y, centres=True)


CASES = ["manipulator", "vehicle", *RANDOM_SHAPES]
IDS = ["manipulator", "vehicle", *[f"random{nx}x{ny}" for nx, ny, _ in RANDOM_SHAPES]]


@pytest.fixture(params=CASES, ids=IDS)
def model(request, manipulator, vehicle, make_random_model):
    return _models(request.param, manipulator, vehicle, make_random_model)


def _directions(rng, n, k):
    D = rng.standard_normal((k, n))
    return np.vstack([D, np.eye(n), -np.eye(n)])


def worst_case_trajectory(model, d, N, e0):
    """(6a) from ``e0`` for ``N`` steps with the inputs that maximise ``d . e_N``."""
    A = model.A_cl
    LF = model.L @ model.F_z
    Hw, cw = model.W_z.generators, model.W_z.center
    Hv, cv = model.V_z.generators, model.V_z.center
    Ew, Ev = model.E_z @ Hw, -LF @ Hv
    P = np.empty((N, A.shape[0]))        # P[j] = A^{jT} d
    p = np.asarray(d, dtype=float)
    for j in range(N):
        P[j] = p
        p = A.T @ p
    traj = np.empty((N + 1, A.shape[0]))
    traj[0] = e = np.asarray(e0, dtype=float)
    for k in range(N):
        j = N - 1 - k
        wz = cw + Hw @ np.sign(Ew.T @ P[j])
        vz = cv + Hv @ np.sign(Ev.T @ P[j])
        e = A @ e + model.E_z @ wz - LF @ vz
        traj[k + 1] = e
    return traj


def random_trajectories(model, rng, runs, N, e0, vertex):
    """(6a) driven by random admissible inputs, ``runs`` copies in parallel."""
    A = model.A_cl
    LF = model.L @ model.F_z
    Hw, cw = model.W_z.generators, model.W_z.center
    Hv, cv = model.V_z.generators, model.V_z.center
    e = np.tile(np.asarray(e0, dtype=float), (runs, 1))
    out = [e]
    for _ in range(N):
        if vertex:
            uw = rng.choice([-1.0, 1.0], size=(runs, Hw.shape[1]))
            uv = rng.choice([-1.0, 1.0], size=(runs, Hv.shape[1]))
        else:
            uw = rng.uniform(-1, 1, (runs, Hw.shape[1]))
            uv = rng.uniform(-1, 1, (runs, Hv.shape[1]))
        wz = cw + uw @ Hw.T
        vz = cv + uv @ Hv.T
        e = e @ A.T + wz @ model.E_z.T - vz @ LF.T
        out.append(e)
    return np.stack(out)            # (N + 1, runs, n)


def partial_sum(res):
    """The unscaled partial sum F_s (centre c_e) of an MRPIResult."""
    E = res.set
    return Zonotope(E.center, E.generators[:, :res.n_lag_generators] / res.scale)


def _slack(h):
    return 1e-9 * max(1.0, float(np.max(np.abs(h))))


# ------------------------------------------------------------------ (a)
def test_worst_case_trajectories_stay_inside(model):
    rng = np.random.default_rng(1)
    res = _mrpi(model)
    E = res.set
    n = model.n_x
    N = 2 * res.terms
    D = _directions(rng, n, 100)
    hD = E.support(D)
    for d in rng.standard_normal((4, n)):
        traj = worst_case_trajectory(model, d, N, E.center)
        h = E.support(d)
        val = float(d @ traj[-1])
        assert val <= h + _slack(h)
        # tight: the trajectory reaches the support up to the reported precision
        assert val >= h - res.hausdorff_bound * np.abs(d).sum() - _slack(h)
        # the whole trajectory stays in E_z (checked along many directions)
        assert np.all(traj @ D.T <= hD + _slack(hD))


def test_worst_case_from_zero_for_scenarios(manipulator, vehicle):
    # the shipped scenarios have zero-centred sets: start from e = 0 as in (6a)
    rng = np.random.default_rng(2)
    for sc in (manipulator, vehicle):
        res = _mrpi(sc.model)
        assert np.all(res.set.center == 0)
        for d in rng.standard_normal((3, sc.model.n_x)):
            traj = worst_case_trajectory(sc.model, d, 2 * res.terms, np.zeros(sc.model.n_x))
            h = res.set.support(d)
            assert float(d @ traj[-1]) <= h + _slack(h)
            assert float(d @ traj[-1]) >= h * (1 - 1e-5)


@pytest.mark.parametrize("vertex", [False, True], ids=["uniform", "vertex"])
def test_random_trajectories_stay_inside(model, vertex):
    rng = np.random.default_rng(3)
    res = _mrpi(model)
    E = res.set
    D = _directions(rng, model.n_x, 60)
    hD = E.support(D)
    N = min(2 * res.terms, 400)
    traj = random_trajectories(model, rng, 100, N, E.center, vertex)
    assert np.all(traj @ D.T <= hD + _slack(hD))


# ------------------------------------------------------------------ (b)
def test_reported_precision(model):
    rng = np.random.default_rng(4)
    res = _mrpi(model)
    E, Fs = res.set, partial_sum(res)
    D = _directions(rng, model.n_x, 500)
    gap = E.support(D) - Fs.support(D)
    bound = res.hausdorff_bound * np.abs(D).sum(axis=1)
    tiny = 1e-12 * max(1.0, float(np.abs(E.support(D)).max()))
    assert np.all(gap >= -tiny)                      # F_s inside E_z
    assert np.all(gap <= bound * (1 + 1e-9) + tiny)
    # the bound is relative to the infinity-norm radius of F_s
    lo, hi = Fs.interval_hull()
    M = float(np.max(hi - Fs.center))
    assert res.hausdorff_bound == pytest.approx(res.achieved_rtol * M, rel=1e-9)


def test_generators_are_powers_of_A(vehicle):
    """The generators are A_cl^i H for i < terms, with A_cl and H taken from the
    model itself (not from the result), all scaled by 1 / (1 - a)."""
    model = vehicle.model
    A_cl = model.A - model.L @ model.C
    H = bounded_disturbance_set(model).generators              # E_z W_z + (-L F_z) V_z
    res = _mrpi(model)
    m = H.shape[1]
    assert res.terms > 1 and res.set.generators.shape == (model.n_x, res.terms * m)
    assert res.scale == pytest.approx(1.0 / (1.0 - res.a), rel=1e-12)
    G = res.set.generators / res.scale
    Ai = np.eye(model.n_x)
    for i in range(res.terms):
        np.testing.assert_allclose(G[:, i * m:(i + 1) * m], Ai @ H, rtol=1e-12, atol=1e-18)
        Ai = A_cl @ Ai


# ------------------------------------------------------------------ (c)
@pytest.mark.parametrize("rtol", [1e-3, 1e-6, 1e-9])
def test_converged_to_requested_rtol(model, rtol):
    res = _mrpi(model, rtol=rtol)
    assert res.converged
    assert res.achieved_rtol <= rtol
    assert res.rtol == rtol
    assert 0 <= res.a < 1


def test_max_terms_reached_warns(manipulator):
    # the slow poles (|z| = 0.969) need about 530 terms for rtol = 1e-6
    with pytest.warns(RuntimeWarning, match=r"200 terms .*raise analysis\.mrpi_max_terms \(now 200\)"):
        res = _mrpi(manipulator.model, max_terms=200)
    assert not res.converged
    assert res.achieved_rtol > res.rtol
    assert res.terms == 200
    assert 0 < res.a < 1 and np.all(np.isfinite(res.set.generators))


def test_max_terms_without_contraction_is_an_error(manipulator):
    # after 5 terms A^5 W is not yet inside W: there is no finite outer bound
    with pytest.raises(FdsimError, match=r"no contraction within 5 terms .*raise analysis\.mrpi_max_terms \(now 5\)$"):
        _mrpi(manipulator.model, max_terms=5)


# ------------------------------------------------------------------ (d)
def test_negative_control_shrunk_set_is_left(model):
    """A set 10 % too small is left by the worst-case trajectory: the
    containment check of (a) is able to fail."""
    rng = np.random.default_rng(5)
    res = _mrpi(model)
    E = res.set
    small = Zonotope(E.center, 0.9 * E.generators)
    for d in rng.standard_normal((3, model.n_x)):
        traj = worst_case_trajectory(model, d, 2 * res.terms, E.center)
        assert float(d @ traj[-1]) > small.support(d) + _slack(small.support(d))


# ------------------------------------------------------------------ (e)
@pytest.mark.parametrize("seed", [6, 7, 8])
def test_rank_deficient_W_uses_tail_box(make_random_model, seed):
    rng = np.random.default_rng(seed)
    model = make_random_model(rng, 2, 1, centres=True,
                              E_z=[[1.0, 0.0], [0.5, 0.0]], F_z=np.zeros((1, 1)))
    W = bounded_disturbance_set(model)
    assert np.linalg.matrix_rank(W.generators) == 1       # W is a segment
    res = _mrpi(model)
    assert res.method == "tail-box"
    assert res.scale == 1.0 and res.converged and res.achieved_rtol <= res.rtol
    E = res.set
    assert E.n_generators == res.n_lag_generators + 2      # plus the tail box
    D = _directions(rng, 2, 100)
    hD = E.support(D)
    Fs = partial_sum(res)
    gap = E.support(D) - Fs.support(D)
    np.testing.assert_allclose(gap, res.hausdorff_bound * np.abs(D).sum(axis=1), rtol=1e-9, atol=1e-15)
    for d in rng.standard_normal((4, 2)):
        traj = worst_case_trajectory(model, d, 2 * res.terms, E.center)
        h = E.support(d)
        assert float(d @ traj[-1]) <= h + _slack(h)
        assert float(d @ traj[-1]) >= h - res.hausdorff_bound * np.abs(d).sum() - _slack(h)
        assert np.all(traj @ D.T <= hD + _slack(hD))
    traj = random_trajectories(model, rng, 100, 2 * res.terms, E.center, vertex=True)
    assert np.all(traj @ D.T <= hD + _slack(hD))


def test_no_bounded_uncertainty_gives_the_centre():
    A = np.array([[0.5, 0.1], [0.0, 0.3]])
    W = Zonotope([0.1, -0.2])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = mrpi_outer(A, W)
    np.testing.assert_allclose(res.set.center, np.linalg.solve(np.eye(2) - A, [0.1, -0.2]), rtol=1e-14)
    assert res.set.n_generators == 0 and res.hausdorff_bound == 0.0
