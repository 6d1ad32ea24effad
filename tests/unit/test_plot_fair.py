"""`fdsim plot` draws the fair comparison's figures from fair_comparison.csv and
roc.csv when a run wrote them, from the numbers in those files."""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import pandas as pd  # noqa: E402
import pytest  # noqa: E402

from fdsim import cli  # noqa: E402
from fdsim.model.scenario import load_scenario  # noqa: E402
from fdsim.report.pipeline import FAIR_FILES, read_fair_comparison  # noqa: E402

from conftest import SCENARIOS  # noqa: E402

VEH = str(SCENARIOS / "vehicle.toml")
FAIR_FIGURES = ("sets_hybrid_bounded", "mdf_delay_by_method", "roc")


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("fair")
    rc = cli.main(["run", VEH, "--runs", "200", "--steps", "30", "--methods", "hybrid,bounded,chi2",
                   "--disturbance", "uniform", "--no-power", "--out", str(out)])
    assert rc == 0
    return out


class Capture:
    """Keeps the figures ``save_figure`` would write (rendering them takes long on a loaded machine)."""

    def __init__(self):
        self.figures, self.captions = {}, {}

    def __call__(self, fig, out_dir, name, formats=("png", "pdf"), caption=None):
        self.figures[name], self.captions[name] = fig, caption
        return [out_dir / f"{name}.{f}" for f in formats] + [out_dir / f"{name}.txt"]


@pytest.mark.parametrize("width", ["double", "single"])
def test_plot_draws_the_fair_figures_from_the_files(run_dir, capsys, monkeypatch, width):
    import fdsim.report.figures as pl
    import fdsim.report.pipeline as pipeline
    from test_figure_properties import problems

    d = run_dir / "vehicle"
    assert all((d / f).is_file() for f in FAIR_FILES)
    cap = Capture()
    monkeypatch.setattr(pl, "save_figure", cap)
    monkeypatch.setattr(pipeline, "draw_figures", lambda *a, **k: [])       # the study's figures: tested elsewhere
    assert cli.main(["plot", VEH, "--out", str(run_dir), "--width", width]) == 0
    printed = capsys.readouterr().out
    assert set(cap.figures) == set(FAIR_FIGURES)
    for name in FAIR_FIGURES:
        assert f"{name}.png" in printed and cap.captions[name].strip().endswith("."), name
        assert cap.figures[name].get_size_inches()[0] == pytest.approx(pl.WIDTHS[width]), name   # --width is kept
        assert problems(cap.figures[name]) == [], (name, problems(cap.figures[name]))
    # The ROC figure is drawn from the numbers of roc.csv: each nominal point is the file's.
    roc = pd.read_csv(d / "roc.csv")
    fair = read_fair_comparison(load_scenario(VEH), d)
    assert fair.bounded.kappa == float(roc.loc[(roc["method"] == "bounded") & roc["nominal"], "value"].iloc[0])
    drawn = {(round(float(x), 12), round(float(y), 12)) for ax in cap.figures["roc"].axes for line in ax.lines
             for x, y in line.get_xydata()}
    want = roc[roc["nominal"] & roc["magnitude_basis"].isin(["hybrid_mdf", "half_hybrid_mdf"])
               & (roc["false_alarm_rate"] > 0)]
    assert len(want) and all((round(r.false_alarm_rate, 12), round(r.detection_rate, 12)) in drawn
                             for r in want.itertuples())


def test_without_the_fair_files_there_is_no_fair_comparison(run_dir, tmp_path):
    """Negative control: the same results without roc.csv (or without
    fair_comparison.csv) give no fair comparison to draw."""
    sc = load_scenario(VEH)
    for f in FAIR_FILES:
        d = tmp_path / f.split(".")[0] / "vehicle"
        d.mkdir(parents=True)
        other = next(x for x in FAIR_FILES if x != f)
        (d / other).write_bytes((run_dir / "vehicle" / other).read_bytes())
        assert read_fair_comparison(sc, d) is None
    assert read_fair_comparison(sc, run_dir / "vehicle") is not None


def test_stale_fair_files_are_refused(run_dir, tmp_path, capsys):
    d = tmp_path / "vehicle"
    d.mkdir()
    for f in FAIR_FILES:
        frame = pd.read_csv(run_dir / "vehicle" / f)
        frame.loc[0, "fault"] = "f9"
        frame.to_csv(d / f, index=False)
    with pytest.raises(Exception, match="f9.*out of date"):
        read_fair_comparison(load_scenario(VEH), d)


def test_labels_of_nearby_directions_are_spread_apart():
    import math

    from fdsim.report.comparison_figures import LABEL_SPREAD, label_angles

    deg = math.radians
    pts = [(math.cos(deg(a)), math.sin(deg(a))) for a in (-57, -46, 60, 150)]   # s1, s2 10 degrees apart
    out = label_angles(pts)
    assert out[1] - out[0] == pytest.approx(LABEL_SPREAD)
    assert (out[0] + out[1]) / 2 == pytest.approx(deg(-51.5))                     # around their mean
    assert out[2:] == pytest.approx([deg(60), deg(150)])                          # the others outward, as they are
