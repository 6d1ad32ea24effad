"""Larger systems: the facet degeneracy test is free of scale and dimension, the
mRPI contraction needs no facet enumeration of a large W, and ``fdsim mdf``
handles n = 60 states (n = 200 in the slow run and in benchmarks/bench_large.py)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from fdsim.cli.main import main
from fdsim.sets.invariant import _contraction_full_dim, _contraction_rule
from fdsim.sets.zonotope import Zonotope


def _inside_by_coefficients(H, x):
    """Membership of the points x (columns) in <0, H> for a square invertible H."""
    return np.abs(np.linalg.solve(H, x)).max(axis=0) <= 1.0


@pytest.mark.parametrize("n", [3, 12, 50, 60])
def test_full_rank_square_generators_have_2n_facets(n):
    """A parallelotope in R^n has exactly 2n facets; before the scale-free test
    none were found from n = 50 on."""
    rng = np.random.default_rng(n)
    H = 0.01 * rng.standard_normal((n, n))
    A, b = Zonotope(np.zeros(n), H).halfspaces()
    assert A.shape == (2 * n, n)
    assert np.allclose(np.linalg.norm(A, axis=1), 1.0)
    # Points on either side of the boundary are classified as the coefficients say.
    xi = rng.uniform(-1, 1, (n, 400))
    xi[rng.integers(0, n, 400), np.arange(400)] = rng.choice([0.999, 1.001], 400) * rng.choice([-1, 1], 400)
    x = H @ xi
    by_h = (A @ x - b[:, None]).max(axis=0) <= 0.0
    assert np.array_equal(by_h, _inside_by_coefficients(H, x))
    assert 0 < by_h.mean() < 1


@pytest.mark.parametrize("scale", [1e-12, 1e-3, 1.0, 1e9])
def test_facets_do_not_depend_on_scale(scale):
    rng = np.random.default_rng(4)
    H = rng.standard_normal((5, 9))
    A1, b1 = Zonotope(np.zeros(5), H).halfspaces()
    A2, b2 = Zonotope(np.zeros(5), scale * H).halfspaces()
    assert A1.shape == A2.shape == (2 * math.comb(9, 4), 5)
    assert np.allclose(A1, A2, atol=1e-12) and np.allclose(b2, scale * b1, rtol=1e-10)


def test_dependent_choices_are_skipped():
    """In R^4, the choice {e1, e2, e1 + e2} spans no facet; the others do."""
    G = np.array([[1, 0, 1, 0, 0], [0, 1, 1, 0, 0], [0, 0, 0, 1, 0], [0, 0, 0, 0, 1]], dtype=float)
    Z = Zonotope(np.zeros(4), G)
    A, b = Z.halfspaces()
    pts = np.random.default_rng(0).uniform(-3, 3, (2000, 4))
    by_h = (pts @ A.T - b).max(axis=1) <= 1e-12
    by_lp = np.array([Z.norm(p) <= 1 + 1e-9 for p in pts[:200]])
    assert np.array_equal(by_h[:200], by_lp)
    # a hexagon (e1, e2, e1 + e2) times a square (e3, e4): 3 + 2 facet pairs; the
    # dependent choice would add a normal made of round-off
    assert A.shape[0] == 2 * (3 + 2)


def test_contraction_rules_are_exact_or_upper_bounds():
    rng = np.random.default_rng(7)
    n = 4
    A_cl = 0.8 * rng.standard_normal((n, n))
    A_cl *= 0.8 / np.max(np.abs(np.linalg.eigvals(A_cl)))
    Hs = 0.1 * rng.standard_normal((n, n))                 # square: exact by the inverse
    Hw = 0.1 * rng.standard_normal((n, 9))                 # wide: facets exact, pseudo-inverse bound
    for H in (Hs, Hw):
        W = Zonotope(np.zeros(n), H)
        Ah, bh = W.halfspaces()
        AsH = np.linalg.matrix_power(A_cl, 3) @ H
        exact = _contraction_full_dim(AsH, Ah, bh)
        name, rule = _contraction_rule(W)
        assert name == "facets" and rule(AsH) == pytest.approx(exact, rel=1e-12)
        M = np.linalg.inv(H) if H.shape[1] == n else np.linalg.pinv(H)
        bound = float(np.abs(M @ AsH).sum(axis=1).max())
        if H.shape[1] == n:
            assert bound == pytest.approx(exact, rel=1e-9)
        else:
            assert bound >= exact * (1 - 1e-12)
    big = Zonotope(np.zeros(60), rng.standard_normal((60, 62)))       # C(62, 59) = 37820 choices
    assert _contraction_rule(big)[0] == "pseudo-inverse"
    assert _contraction_rule(Zonotope(np.zeros(60), rng.standard_normal((60, 60))))[0] in ("facets", "inverse")


def _bench_large():
    """benchmarks/bench_large.py, the one generator of these random systems."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_large.py"
    spec = importlib.util.spec_from_file_location("bench_large", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def big_scenario(n: int, n_wz: int | None = None, seed: int | None = None) -> str:
    """A random stable system with n states, two outputs, two actuator and two sensor faults."""
    return _bench_large().scenario(n, n_wz, seed)


def _mdf_json(tmp_path, capsys, text):
    import json

    path = tmp_path / "big.toml"
    path.write_text(text, encoding="utf-8")
    rc = main(["mdf", str(path), "--json", "--out", str(tmp_path / "out")])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    return json.loads(cap.out)


@pytest.mark.parametrize("n, n_wz", [(60, 60), (50, 98)], ids=["n60", "n50-wide-W"])
def test_mdf_of_a_larger_system(tmp_path, capsys, n, n_wz):
    doc = _mdf_json(tmp_path, capsys, big_scenario(n, n_wz))
    assert doc["mrpi"]["converged"]
    for f in doc["faults"]:
        assert f["detectable"] and f["mdf"] > 0
        assert f["rel_diff"] is not None and f["rel_diff"] < 1e-6       # facets and LP agree in the plane


@pytest.mark.slow
def test_mdf_of_200_states(tmp_path, capsys):
    doc = _mdf_json(tmp_path, capsys, big_scenario(200))
    assert doc["mrpi"]["converged"] and all(f["mdf"] > 0 for f in doc["faults"])
