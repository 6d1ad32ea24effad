"""The figures the README quotes from `fdsim reproduce` at its default size.

This reruns the whole reproduction (about 2 minutes), so it is marked slow:
``python -m pytest -m slow tests/unit/test_readme_figures.py``.
"""
from __future__ import annotations

import pandas as pd
import pytest

from fdsim import cli


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    assert cli.main(["reproduce", "--out", str(out)]) == 0
    return out


def _fa(out, name):
    return pd.read_csv(out / name / "false_alarm.csv").set_index(["method", "disturbance"])


@pytest.mark.slow
def test_readme_false_alarm_figures(reproduced):
    m, v = _fa(reproduced, "manipulator"), _fa(reproduced, "vehicle")
    assert m.loc[("hybrid", "worst"), "ci_high"] == pytest.approx(0.0351, abs=5e-5)
    assert v.loc[("hybrid", "worst"), "ci_high"] == pytest.approx(0.0266, abs=5e-5)
    assert m.loc[("hybrid", "worst"), "pooled_ci_high"] == pytest.approx(0.0127, abs=5e-5)
    assert v.loc[("hybrid", "worst"), "pooled_ci_high"] == pytest.approx(0.0109, abs=5e-5)
    assert m.loc[("hybrid", "worst"), "groups"] == 20 and v.loc[("hybrid", "worst"), "vertices_per_group"] == 1
    for t in (m, v):
        h = t.loc["hybrid"]
        assert (h["verdict"] == "holds").all()
        assert h.loc["worst", "pooled_rate"] > max(h.loc["uniform", "rate"], h.loc["vertex", "rate"])
    assert m.loc[("chi2", "uniform"), "rate"] == pytest.approx(0.052, abs=5e-4)
    assert v.loc[("chi2", "uniform"), "rate"] == pytest.approx(0.050, abs=5e-4)
    # Matched to each model: under vertex the test has the variance-1 moments.
    assert m.loc[("chi2", "vertex"), "rate"] == pytest.approx(0.048, abs=5e-4)
    assert v.loc[("chi2", "vertex"), "rate"] == pytest.approx(0.051, abs=5e-4)
    assert m.loc[("chi2", "worst"), "rate"] == pytest.approx(0.127, abs=5e-4)
    assert v.loc[("chi2", "worst"), "rate"] == pytest.approx(0.156, abs=5e-4)
    assert m.loc[("chi2", "worst"), "pooled_rate"] == pytest.approx(0.090, abs=5e-4)
    assert v.loc[("chi2", "worst"), "pooled_rate"] == pytest.approx(0.108, abs=5e-4)


@pytest.mark.slow
def test_readme_detection_and_comparison_figures(reproduced):
    for name, n in (("manipulator", 18), ("vehicle", 12)):
        d = pd.read_csv(reproduced / name / "detection.csv")
        h = d[d["method"] == "hybrid"]
        assert len(h) == n and (h["verdict"] == "holds").all()
        c = pd.read_csv(reproduced / name / "comparison.csv")
        hyb = c[(c["method"] == "hybrid") & (c["magnitude_basis"] == "hybrid_mdf")].set_index("fault")["mdf"]
        bnd = c[(c["method"] == "bounded") & (c["magnitude_basis"] == "hybrid_mdf")].set_index("fault")["mdf"]
        ratio = hyb / bnd
        lo, hi = {"manipulator": (0.089, 0.115), "vehicle": (0.345, 0.463)}[name]
        assert ratio.min() == pytest.approx(lo, abs=1e-3) and ratio.max() == pytest.approx(hi, abs=1e-3)
