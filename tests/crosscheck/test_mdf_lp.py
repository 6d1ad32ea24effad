"""The LP path never under-reports an MDF, and agrees with the facets on every
shipped scenario; facets are enumerated in 3-D up to ``MAX_FACETS_3D``."""
from __future__ import annotations

from math import comb

import numpy as np
import pytest

from fdsim import tolerances as tol
from fdsim.analysis import analyse_scenario
from fdsim.analysis.mdf import difference_facets, mdf_facets, mdf_lp_certified
from fdsim.model.scenario import load_scenario
from fdsim.sets.zonotope import Zonotope


@pytest.fixture(scope="module")
def shipped():
    return {n: analyse_scenario(load_scenario(f"scenarios/{n}.toml")) for n in ("vehicle", "manipulator", "tri3")}


@pytest.mark.parametrize("name", ["vehicle", "manipulator", "tri3"])
def test_facets_and_lp_agree_and_lp_is_never_below(shipped, name):
    an = shipped[name]
    assert an.facets_used, "every shipped scenario has two methods"
    for f in an.faults:
        assert f.method == "facets+lp"
        assert f.agreement <= 1e-9, (f.label, f.agreement)
        assert f.mdf_lp >= f.mdf_facets * (1 - 1e-14), (f.label, f.mdf_lp, f.mdf_facets)


def test_raw_highs_value_is_below_the_mdf_on_the_manipulator(shipped):
    """Negative control: HiGHS's own optimum (entries under 1e-9 dropped) is too small;
    only the certificate makes the LP value safe."""
    an = shipped["manipulator"]
    D = Zonotope(np.zeros(2), 2.0 * an.R.generators)
    worst = min((mdf_lp_certified(D, f.direction).raw - f.mdf_facets) / f.mdf_facets for f in an.faults)
    assert worst < -1e-8


def test_certificate_is_an_upper_bound_for_any_direction():
    rng = np.random.default_rng(3)
    G = rng.standard_normal((3, 40)) * np.r_[1.0, 1e-3, 1e-6][:, None]     # badly scaled rows
    D = Zonotope(np.zeros(3), G)
    A, b = D.halfspaces()
    for _ in range(20):
        lam = rng.standard_normal(3)
        exact, _ = mdf_facets(lam, A, b)
        cert = mdf_lp_certified(D, lam)
        assert cert.mdf >= exact * (1 - 1e-14)
        assert cert.mdf <= exact * (1 + 1e-9)


def test_three_dimensional_facets_beyond_the_general_limit():
    rng = np.random.default_rng(4)
    m = 700
    R = Zonotope(np.zeros(3), rng.standard_normal((3, m)))
    count = 2 * comb(m, 2)
    assert tol.MAX_FACETS < count <= tol.MAX_FACETS_3D
    facets, got = difference_facets(R)
    assert facets is not None and got == count
    A, b = facets
    D = Zonotope(np.zeros(3), 2.0 * R.generators)
    for _ in range(3):
        lam = rng.standard_normal(3)
        f_fac, _ = mdf_facets(lam, A, b)
        f_lp = mdf_lp_certified(D, lam).mdf
        assert abs(f_lp - f_fac) <= 1e-9 * f_fac
    # the general limit still applies in other dimensions
    R4 = Zonotope(np.zeros(4), rng.standard_normal((4, 80)))
    assert difference_facets(R4)[0] is None
