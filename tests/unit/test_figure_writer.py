"""The figure writer of ``fdsim reproduce``: figures rendered on worker
processes are the bytes :func:`save_figure` writes in this process."""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import pytest  # noqa: E402

from fdsim.errors import FdsimError  # noqa: E402
from fdsim.report import figures as pl  # noqa: E402


def _figure(analysis):
    fig, _ = pl.figure_mdf("vehicle", analysis, "actuator")
    return fig


def test_workers_write_the_same_bytes(tmp_path, vehicle_analysis):
    here, there = tmp_path / "here", tmp_path / "there"
    here.mkdir()
    there.mkdir()
    pl.save_figure(_figure(vehicle_analysis), here, "mdf")
    with pl.FigureWriter(jobs=2) as w:
        paths = w.save(_figure(vehicle_analysis), there, "mdf")
        assert paths == [there / "mdf.png", there / "mdf.pdf"]
    for name in ("mdf.png", "mdf.pdf"):
        assert (there / name).read_bytes() == (here / name).read_bytes(), name


def test_workers_write_the_caption_as_save_figure_does(tmp_path, vehicle_analysis):
    here, there = tmp_path / "here", tmp_path / "there"
    here.mkdir()
    there.mkdir()
    pl.save_figure(_figure(vehicle_analysis), here, "mdf", caption="The MDF geometry.")
    with pl.FigureWriter(jobs=2) as w:
        paths = w.save(_figure(vehicle_analysis), there, "mdf", caption="The MDF geometry.")
        assert paths == [there / "mdf.png", there / "mdf.pdf", there / "mdf.txt"]
    for name in ("mdf.png", "mdf.pdf", "mdf.txt"):
        assert (there / name).read_bytes() == (here / name).read_bytes(), name
    assert (there / "mdf.txt").read_text(encoding="utf-8") == "The MDF geometry.\n"


def test_workers_write_another_figure_differently(tmp_path, vehicle_analysis):
    # Negative control: the byte comparison above can fail.
    with pl.FigureWriter(jobs=2) as w:
        w.save(_figure(vehicle_analysis), tmp_path, "a")
        w.save(pl.figure_mdf("vehicle", vehicle_analysis, "sensor")[0], tmp_path, "b")
    assert (tmp_path / "a.png").read_bytes() != (tmp_path / "b.png").read_bytes()


def test_a_bad_name_is_refused_before_any_work(tmp_path, vehicle_analysis):
    with pl.FigureWriter(jobs=2) as w:
        with pytest.raises(FdsimError, match="plain file name"):
            w.save(_figure(vehicle_analysis), tmp_path, "../escape")
        assert w._pool is None                       # no worker was started for it
    assert list(tmp_path.iterdir()) == []


def test_leaving_on_an_error_writes_nothing_more(tmp_path, vehicle_analysis):
    with pytest.raises(RuntimeError):
        with pl.FigureWriter(jobs=2) as w:
            w.save(_figure(vehicle_analysis), tmp_path, "first")
            raise RuntimeError("the study failed")
    assert w._pool is None


class _Names:
    """A figure writer that records the names it is given, in order, and writes nothing."""

    def __init__(self):
        self.names = []

    def save(self, fig, out_dir, name, formats=("png", "pdf"), caption=None):
        import matplotlib.pyplot as plt

        self.names.append(name)
        plt.close(fig)
        return [out_dir / f"{name}.{f}" for f in formats] + [out_dir / f"{name}.txt"]


def test_reproduce_hands_over_the_analysis_figures_before_its_study(tmp_path, vehicle, monkeypatch):
    # The figures that need no study go to the workers first, so that they render while the
    # study runs; the scenario's figure list keeps the order of draw_figures.
    import fdsim.report.reproduce as rp
    from fdsim.report.pipeline import draw_analysis_figures, draw_figures, read_study_tables

    writer = _Names()
    before_study = []
    real_run = rp.run

    def run(*args, **kwargs):
        before_study.append(list(writer.names))
        return real_run(*args, **kwargs)

    monkeypatch.setattr(rp, "run", run)
    res = rp.reproduce_scenario(vehicle, tmp_path, runs=64, power_runs=16, progress=False, writer=writer)
    an = res.analysis
    early = _Names()
    draw_analysis_figures(vehicle, an, tmp_path, steps=vehicle.simulation.steps, onset=vehicle.simulation.onset,
                          writer=early)
    assert early.names == ["mdf_actuator", "mdf_sensor", "separation_actuator", "separation_sensor", "fdi"]
    assert before_study == [["mdf_delay", *early.names]]
    # The rest after it, in the order draw_figures gives them from the files written.
    whole = _Names()
    draw_figures(vehicle, an, read_study_tables(tmp_path / "vehicle"), tmp_path, writer=whole)
    got = [f.name for f in res.figures]
    assert got[:len(whole.names)] == whole.names
    assert "coverage_hybrid" in got and got.index("coverage_hybrid") > got.index("fdi")
