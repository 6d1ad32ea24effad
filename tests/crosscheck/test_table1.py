"""Table 1 of the paper against the computed MDFs (Case I)."""
import numpy as np
import pytest

from fdsim.analysis.core import analyse
from fdsim.model.scenario import load_scenario


@pytest.fixture(scope="module")
def case1():
    return load_scenario("scenarios/manipulator.toml")


def _ratios(sc, alpha, conf):
    an = analyse(sc.model, alpha, conf, sc.mrpi_rtol)
    return np.array([f.mdf / sc.reference_mdf[f.label] for f in an.faults])


#: Computed MDF / Table 1, per fault (alpha = 0.05, the paper's confidence box).
EXPECTED_RATIOS = {"f1": 3.61, "f2": 4.18, "f3": 3.61, "f4": 3.61, "s1": 4.10, "s2": 3.98}


def test_reference_is_table1(case1):
    assert case1.reference_mdf == {"f1": 0.4592, "f2": 1.6880, "f3": 0.4178, "f4": 0.6558,
                                   "s1": 0.1306, "s2": 0.4230}


def test_computed_mdfs_differ_from_table1_by_3_6_to_4_2(case1):
    an = analyse(case1.model, 0.05, "paper", case1.mrpi_rtol)
    assert [f.label for f in an.faults] == list(EXPECTED_RATIOS)
    for f in an.faults:
        ratio = f.mdf / case1.reference_mdf[f.label]
        assert ratio == pytest.approx(EXPECTED_RATIOS[f.label], abs=0.01), (f.label, ratio)
    # Both MDF computations ran, and they agree.
    assert all(f.mdf_facets is not None and f.mdf_lp is not None for f in an.faults)
    rel = [abs(f.mdf_facets - f.mdf_lp) / abs(f.mdf_lp) for f in an.faults]
    assert max(rel) < 3e-7, rel


@pytest.mark.parametrize("alpha", [0.01, 0.05, 0.1, 0.3])
@pytest.mark.parametrize("conf", ["paper", "exact-box"])
def test_no_uniform_rescaling_closes_the_gap(case1, alpha, conf):
    """Changing alpha or the box scales every MDF alike, but the ratios to Table 1
    spread by more than 10% across faults: no such change reproduces the table."""
    r = _ratios(case1, alpha, conf)
    assert r.max() / r.min() > 1.1
