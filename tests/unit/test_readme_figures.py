"""The figures the README quotes from `fdsim reproduce` at its default size.

Each scenario's study is run here as reproduce runs it: its configuration
(:func:`fdsim.report.reproduce.reproduce_config`) through the one pipeline
(:func:`fdsim.study.pipeline.run`), whose files are reproduce's byte for byte
(``tests/unit/test_reproduce.py``); the figures, which these numbers do not need,
are not drawn.  One test per scenario, so that two test workers share the work.
Under a minute each (the manipulator's is the longer), so marked slow:
``python -m pytest -m slow tests/unit/test_readme_figures.py``.
"""
from __future__ import annotations

import pandas as pd
import pytest

from fdsim.model.scenario import load_scenario
from fdsim.report.reproduce import reproduce_config
from fdsim.study.pipeline import run

from conftest import SCENARIOS

#: The README's figures, by scenario: the hybrid set's worst-case Clopper-Pearson upper
#: bounds (per vertex group and pooled), the chi2 test's rates under each disturbance
#: model, the number of hybrid detection rows, and the range of hybrid/bounded MDF.
README = {
    "manipulator": dict(worst_ci_high=0.0351, worst_pooled_ci_high=0.0127, groups=20,
                        chi2={"uniform": 0.052, "vertex": 0.048, "worst": 0.127}, chi2_worst_pooled=0.090,
                        detection_rows=18, ratio=(0.089, 0.115)),
    "vehicle": dict(worst_ci_high=0.0266, worst_pooled_ci_high=0.0109, vertices_per_group=1,
                    chi2={"uniform": 0.050, "vertex": 0.051, "worst": 0.156}, chi2_worst_pooled=0.108,
                    detection_rows=12, ratio=(0.345, 0.463)),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", list(README))
def test_readme_figures(tmp_path, name):
    sc = load_scenario(SCENARIOS / f"{name}.toml")
    cfg, _ = reproduce_config(sc)
    run(sc, cfg, progress=False).write_into(tmp_path)
    want = README[name]

    fa = pd.read_csv(tmp_path / "false_alarm.csv").set_index(["method", "disturbance"])
    worst = fa.loc[("hybrid", "worst")]
    assert worst["ci_high"] == pytest.approx(want["worst_ci_high"], abs=5e-5)
    assert worst["pooled_ci_high"] == pytest.approx(want["worst_pooled_ci_high"], abs=5e-5)
    if "groups" in want:
        assert worst["groups"] == want["groups"]
    if "vertices_per_group" in want:
        assert worst["vertices_per_group"] == want["vertices_per_group"]
    h = fa.loc["hybrid"]
    assert (h["verdict"] == "holds").all()
    assert h.loc["worst", "pooled_rate"] > max(h.loc["uniform", "rate"], h.loc["vertex", "rate"])
    # Matched to each model: under vertex the chi2 test has the variance-1 moments.
    for model, rate in want["chi2"].items():
        assert fa.loc[("chi2", model), "rate"] == pytest.approx(rate, abs=5e-4)
    assert fa.loc[("chi2", "worst"), "pooled_rate"] == pytest.approx(want["chi2_worst_pooled"], abs=5e-4)

    d = pd.read_csv(tmp_path / "detection.csv")
    hd = d[d["method"] == "hybrid"]
    assert len(hd) == want["detection_rows"] and (hd["verdict"] == "holds").all()
    c = pd.read_csv(tmp_path / "comparison.csv")
    on_hybrid = c[c["magnitude_basis"] == "hybrid_mdf"]
    hyb = on_hybrid[on_hybrid["method"] == "hybrid"].set_index("fault")["mdf"]
    bnd = on_hybrid[on_hybrid["method"] == "bounded"].set_index("fault")["mdf"]
    ratio = hyb / bnd
    lo, hi = want["ratio"]
    assert ratio.min() == pytest.approx(lo, abs=1e-3) and ratio.max() == pytest.approx(hi, abs=1e-3)
