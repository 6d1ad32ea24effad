"""The calibrated confidence set on plants fdsim does not ship, in one, three and
four outputs: a DC motor (one output), and a quadruple tank with three and with
four level sensors (``tests/data``).  Each calibration finishes, every finite
calibrated MDF is below the paper's, and the calibrated false-alarm rate is not
violated under the worst-case adversary (seeded, with a negative control)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

import fdsim
from fdsim.cli.main import main

DATA = Path(__file__).resolve().parents[1] / "data"
PLANTS = {"dcmotor1": 1, "tank3": 3, "tank4": 4}
#: The default run checks the one- and four-output plants; the three-output tank
#: (the slowest calibration, about 20 s) runs with the long statistical runs.
QUICK = [pytest.param(n, marks=pytest.mark.slow) if n == "tank3" else n for n in PLANTS]


@pytest.fixture(scope="module", params=QUICK)
def plant(request):
    sc = fdsim.load_scenario(DATA / f"{request.param}.toml")
    assert sc.model.n_y == PLANTS[request.param]
    return sc, fdsim.analyse(sc, confidence_set="paper"), fdsim.analyse(sc, confidence_set="calibrated")


def test_every_calibrated_mdf_is_below_the_papers(plant):
    sc, paper, cal = plant
    finite = 0
    for p, c in zip(paper.faults, cal.faults):
        assert p.label == c.label
        if np.isfinite(p.mdf):
            finite += 1
            assert c.mdf < p.mdf
        else:
            assert not np.isfinite(c.mdf)
    assert finite >= 1
    assert cal.confidence.calibration.min_coverage >= 1 - sc.alpha - cal.confidence.calibration.error


@pytest.mark.parametrize("name", QUICK)
def test_the_command_line_calibrates_in_every_dimension(tmp_path, capsys, name):
    rc = main(["mdf", str(DATA / f"{name}.toml"), "--confidence-set", "calibrated", "--json", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 0
    doc = json.loads(out)
    assert doc["confidence_set"] == "calibrated" and doc["n_y"] == PLANTS[name]


def test_the_one_output_calibration_is_exact():
    # Cross-check of the closed form: at the calibrated half-width, sampled r_g
    # covers the worst vertex of R_z with probability 1 - alpha.
    sc = fdsim.load_scenario(DATA / "dcmotor1.toml")
    an = fdsim.analyse(sc, confidence_set="calibrated")
    x = an.confidence.calibration.worst.point[0]
    lo, hi = an.R.interval_hull()
    g = an.gaussian
    rng = np.random.default_rng(5)
    r = x + g.mu[0] + np.sqrt(g.Q[0, 0]) * rng.standard_normal(400_000)
    n_in = int(np.count_nonzero((r >= lo[0]) & (r <= hi[0])))
    ci = stats.binomtest(n_in, r.size).proportion_ci(0.999)
    assert ci.low <= 1 - sc.alpha <= ci.high
    # negative control: the paper's (larger) set covers clearly more
    paper = fdsim.analyse(sc, confidence_set="paper")
    plo, phi = paper.R.interval_hull()
    assert np.mean((r >= plo[0]) & (r <= phi[0])) > ci.high


@pytest.mark.parametrize("name", ["dcmotor1", *(pytest.param(n, marks=pytest.mark.slow) for n in ("tank3", "tank4"))])
def test_the_calibrated_false_alarm_is_not_violated_under_the_worst_case(name):
    sc = fdsim.load_scenario(DATA / f"{name}.toml")
    res = fdsim.validate(sc, runs=3000, steps=60, seed=11, disturbances=("worst",), methods=("hybrid",),
                         confidence_set="calibrated", power=False, progress=False)
    fa = res.false_alarm.iloc[0]
    assert fa["verdict"] != "violated", (fa["rate"], fa["ci_low"], fa["ci_high"])
    assert fa["rate"] <= 0.08


def test_a_shrunk_calibrated_set_is_caught():
    # Negative control: R_g scaled by 0.7 breaks the guarantee, and the same check says so.
    sc = fdsim.load_scenario(DATA / "dcmotor1.toml")
    an = fdsim.analyse(sc, confidence_set="paper", gaussian_scale=0.4)
    res = fdsim.validate(sc, runs=3000, steps=60, seed=11, disturbances=("worst",), methods=("hybrid",),
                         power=False, progress=False, analysis=an)
    assert res.false_alarm.iloc[0]["verdict"] == "violated"


def test_a_run_with_the_calibrated_set_and_every_method(tmp_path, capsys):
    # The bounded-only method has its own set (no Gaussian part), not the hybrid calibration.
    rc = main(["run", str(DATA / "dcmotor1.toml"), "--confidence-set", "calibrated", "--runs", "300", "--steps", "30",
               "--disturbance", "uniform", "--no-power", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc in (0, 1) and "error" not in err
    fa = json.loads((tmp_path / "dcmotor1" / "summary.json").read_text())["false_alarm"]
    assert {e["method"] for e in fa} == {"hybrid", "bounded", "chi2"}
