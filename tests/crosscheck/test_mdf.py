"""Minimal detectable faults: Theorem 5.3 (facets) against the zonotope-norm LP,
and the geometric meaning of the MDF (the faulty set touches R)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import linprog

from fdsim.analysis.core import analyse
from fdsim.cli.main import main
from fdsim.analysis.mdf import compute_mdf, difference_facets
from fdsim.sets.zonotope import Zonotope

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"

ALPHA = 0.05
# (n_y, n_x, seed); small generator counts keep the facet enumeration feasible
SYSTEMS = [(n_y, n_y + extra, 100 + 10 * n_y + extra) for n_y in (1, 2, 3, 4) for extra in (1, 2)]
IDS = [f"ny{a}-nx{b}" for a, b, _ in SYSTEMS]


def small_analysis(make_random_model, n_y, n_x, seed, **kw):
    rng = np.random.default_rng(seed)
    model = make_random_model(rng, n_x, n_y, rho=0.4, n_wz=1, n_vz=1, n_f=3, n_s=2)
    return analyse(model, ALPHA, mrpi_rtol=1e-3, mdf_method="auto", **kw)


@pytest.fixture(params=SYSTEMS, ids=IDS, scope="module")
def an(request, make_random_model):
    n_y, n_x, seed = request.param
    return small_analysis(make_random_model, n_y, n_x, seed)


def intersect(Z1: Zonotope, Z2: Zonotope) -> bool:
    """Whether two zonotopes meet: an LP feasibility problem
    ``c1 + H1 x1 = c2 + H2 x2``, ``|x| <= 1``, solved directly (independent of
    Zonotope.norm)."""
    H = np.hstack([Z1.generators, -Z2.generators])
    res = linprog(np.zeros(H.shape[1]), A_eq=H, b_eq=Z2.center - Z1.center,
                  bounds=[(-1, 1)] * H.shape[1], method="highs")
    assert res.status in (0, 2), res.message
    return res.status == 0


def test_facets_and_lp_agree(an):
    assert an.facets_used
    assert an.mrpi.converged
    for f in an.faults:
        assert f.method == "facets+lp"
        assert np.isfinite(f.mdf) and f.mdf > 0
        assert f.mdf_facets == pytest.approx(f.mdf_lp, rel=1e-6)
        assert f.agreement <= 1e-6
        assert f.mdf == f.mdf_facets


def test_mdf_point_on_boundary_of_difference_set(an):
    D = Zonotope(np.zeros(an.R.dim), 2.0 * an.R.generators)       # R + (-R)
    for f in an.faults:
        p = f.direction * f.mdf
        assert D.norm(p) == pytest.approx(1.0, abs=1e-6)
        for method in ("halfspace", "lp"):
            assert D.contains(p * (1 - 1e-4), method=method)
            assert not D.contains(p * (1 + 1e-4), method=method)
        # the facet of Theorem 5.3 that is hit
        assert f.facet_normal @ p == pytest.approx(f.facet_offset, rel=1e-9)
        assert f.facet_normal @ f.direction > 0
        assert np.linalg.norm(f.facet_normal) == pytest.approx(1.0, rel=1e-12)


def test_faulty_set_touches_R(an):
    R = an.R
    D = Zonotope(np.zeros(R.dim), 2.0 * R.generators)
    for f in an.faults:
        F = f.faulty_set
        np.testing.assert_allclose(F.center, R.center + f.direction * f.mdf, rtol=1e-12, atol=1e-15)
        np.testing.assert_array_equal(F.generators, R.generators)
        for s, meet in ((1 + 1e-3, False), (1 - 1e-3, True)):
            shifted = Zonotope(R.center + s * f.direction * f.mdf, R.generators)
            # two translates of R meet iff the difference of centres is in <0, 2 H_R>
            assert (D.norm(shifted.center - R.center) <= 1) == meet
            assert intersect(R, shifted) == meet, (f.label, s)


def test_sign_and_scale_of_direction(an):
    facets, _ = difference_facets(an.R)
    for f in an.faults:
        neg = compute_mdf(an.R, -f.direction, f.kind, f.index, facets=facets)
        assert neg.mdf == pytest.approx(f.mdf, rel=1e-12)
        dbl = compute_mdf(an.R, 2 * f.direction, f.kind, f.index, facets=facets)
        assert dbl.mdf == pytest.approx(f.mdf / 2, rel=1e-12)


def test_too_many_facets_uses_lp(make_random_model):
    full = small_analysis(make_random_model, 3, 4, 7)
    lp = small_analysis(make_random_model, 3, 4, 7, max_facets=10)
    assert full.facets_used and not lp.facets_used
    assert lp.facet_count > 10
    for f_full, f in zip(full.faults, lp.faults):
        assert f.method == "lp"
        assert f.mdf_facets is None and f.facet_normal is None and f.n_facets == 0
        assert f.mdf == f.mdf_lp
        assert f.mdf == pytest.approx(f_full.mdf, rel=1e-6)
    _, count = difference_facets(full.R, max_facets=10)
    assert count == lp.facet_count


def test_explicit_methods(make_random_model):
    rng = np.random.default_rng(8)
    model = make_random_model(rng, 3, 2, rho=0.4, n_wz=1, n_vz=1)
    a_lp = analyse(model, ALPHA, mrpi_rtol=1e-3, mdf_method="lp")
    a_fac = analyse(model, ALPHA, mrpi_rtol=1e-3, mdf_method="facets")
    for f_lp, f_fac in zip(a_lp.faults, a_fac.faults):
        assert f_lp.method == "lp" and f_fac.method == "facets"
        assert f_fac.mdf_lp is None and f_lp.mdf_facets is None
        assert f_fac.mdf == pytest.approx(f_lp.mdf, rel=1e-6)


def test_manipulator_mdfs(manip_analysis):
    an = manip_analysis
    assert an.facets_used
    assert [f.label for f in an.faults] == ["f1", "f2", "f3", "f4", "s1", "s2"]
    for f in an.faults:
        assert np.isfinite(f.mdf) and f.mdf > 0
        assert f.method == "facets+lp"
        assert f.mdf_facets == pytest.approx(f.mdf_lp, rel=1e-6)


def test_vehicle_mdfs(vehicle_analysis):
    D = Zonotope(np.zeros(2), 2.0 * vehicle_analysis.R.generators)
    for f in vehicle_analysis.faults:
        assert np.isfinite(f.mdf) and f.mdf > 0
        assert f.mdf_facets == pytest.approx(f.mdf_lp, rel=1e-9)
        assert D.norm(f.direction * f.mdf) == pytest.approx(1.0, abs=1e-9)


def _cli_json(capsys, name, tmp_path):
    assert main(["mdf", str(SCENARIOS / f"{name}.toml"), "--json", "--out", str(tmp_path)]) == 0
    return json.loads(capsys.readouterr().out)


def test_cli_reports_table1_ratio_for_manipulator(capsys, tmp_path, manipulator, manip_analysis):
    doc = _cli_json(capsys, "manipulator", tmp_path)
    assert len(doc["faults"]) == 6
    for row in doc["faults"]:
        assert row["reference"] == manipulator.reference_mdf[row["fault"]]
        assert row["ratio"] == pytest.approx(row["mdf"] / row["reference"], rel=1e-12)
        assert row["mdf"] == pytest.approx(manip_analysis.fault(row["kind"], row["index"]).mdf, rel=1e-12)
    # Table 1 of the paper
    assert {r["fault"]: r["reference"] for r in doc["faults"]} == {
        "f1": 0.4592, "f2": 1.6880, "f3": 0.4178, "f4": 0.6558, "s1": 0.1306, "s2": 0.4230}


def test_cli_has_no_reference_for_vehicle(capsys, tmp_path):
    doc = _cli_json(capsys, "vehicle", tmp_path)
    assert len(doc["faults"]) == 4
    for row in doc["faults"]:
        assert "reference" in row and "ratio" in row
        assert row["reference"] is None and row["ratio"] is None


def test_a_radius_sweep_gives_the_lp_checked_mdfs_at_the_analysis_radius(an):
    # with_radius takes the facet MDFs alone; at the analysis's own radius they are the
    # MDFs the analysis cross-checked against the LP.
    from fdsim.analysis.core import with_radius

    same = with_radius(an, an.confidence.radius, "paper", alpha=an.alpha)
    for f, g in zip(an.faults, same.faults):
        assert g.method in ("facets", "none", "degenerate")
        if np.isfinite(f.mdf):
            assert g.mdf == pytest.approx(f.mdf, rel=1e-9, abs=1e-12)
    wider = with_radius(an, 1.5 * an.confidence.radius, "wider")        # control: a larger set, larger MDFs
    assert all(g.mdf > f.mdf for f, g in zip(an.faults, wider.faults) if np.isfinite(f.mdf) and f.mdf > 0)
