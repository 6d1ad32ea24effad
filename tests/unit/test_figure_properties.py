"""Every figure the report draws is fit for a journal page.

One checker, :func:`problems`, looks at a :class:`matplotlib.figure.Figure`
as a reviewer would: no suptitle (the caption goes beside the figure), a
width of one column (3.5 in) or of the text (7 in) and at most 9 in tall, no
text under 7 pt at print size, every text inside the figure, no empty axes,
and a unit in brackets on every axis label (or the label declared
dimensionless).  It runs over every figure of both shipped scenarios at both
widths (two of the four pairs with ``-m slow``); negative controls show that it fails figures with each fault.
"""
from __future__ import annotations

import pickle
import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402
from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402
from matplotlib.collections import Collection  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.text import Text  # noqa: E402

from fdsim.analysis.transient import scenario_delay_mdf  # noqa: E402
from fdsim.cli.main import main  # noqa: E402
from fdsim.errors import FdsimError  # noqa: E402
from fdsim.report import figures as pl  # noqa: E402
from fdsim.report.detect_figure import figure_detection  # noqa: E402
from fdsim.report import transient_figures as tf  # noqa: E402
from fdsim.report.pipeline import draw_figures  # noqa: E402

UNIT = re.compile(r"\[[^\]]+\]")
TOL = 1e-6


def _has_data(artist) -> bool:
    if not artist.get_visible():
        return False
    if hasattr(artist, "get_xydata"):                       # Line2D
        return len(artist.get_xydata()) > 0
    if isinstance(artist, Collection):
        return len(artist.get_offsets()) > 0 or len(artist.get_paths()) > 0
    return True                                             # patches, images


def problems(fig: Figure) -> list[str]:
    """What keeps ``fig`` from a journal page (empty when nothing)."""
    out = []
    st = fig._suptitle
    if st is not None and st.get_text().strip():
        out.append(f"suptitle {st.get_text()!r}")
    w, h = fig.get_size_inches()
    if not any(abs(w - x) < TOL for x in pl.WIDTHS.values()):
        out.append(f"width {w:g} in")
    if h > pl.MAX_HEIGHT + TOL:
        out.append(f"height {h:g} in")
    if not hasattr(fig.canvas, "get_renderer"):
        FigureCanvasAgg(fig)
    fig.canvas.draw()                                       # lays out and creates the tick labels, at 100 dpi
    renderer = fig.canvas.get_renderer()
    box = fig.bbox
    ticks = {id(t) for ax in fig.axes for axis in (ax.xaxis, ax.yaxis)
             for tick in axis.get_major_ticks() + axis.get_minor_ticks() for t in (tick.label1, tick.label2)}
    for t in fig.findobj(Text):
        if not t.get_visible() or not t.get_text().strip():
            continue
        if t.get_fontsize() < pl.MIN_FONT - TOL:
            out.append(f"{t.get_fontsize():g} pt text {t.get_text()!r}")
        if id(t) not in ticks:             # tick labels are placed by matplotlib, only where drawn
            e = t.get_window_extent(renderer)
            if e.x0 < box.x0 - 2 or e.x1 > box.x1 + 2 or e.y0 < box.y0 - 2 or e.y1 > box.y1 + 2:
                out.append(f"text outside the figure {t.get_text()!r}")
    for ax in fig.axes:
        if not ax.get_visible():
            continue
        colorbar = hasattr(ax, "_colorbar")
        artists = ax.lines + ax.collections + ax.patches + ax.images
        if not any(_has_data(a) for a in artists):
            out.append(f"empty axes {ax.get_title()!r}")
        labels = [ax.xaxis.label, ax.yaxis.label]
        if not colorbar and not ax.yaxis.label.get_text().strip():
            out.append(f"no y label on {ax.get_title(loc='left') or ax.get_title()!r}")
        for lab in labels:
            text = lab.get_text()
            if text.strip() and not UNIT.search(text) and lab.get_gid() != pl.DIMENSIONLESS:
                out.append(f"no unit in the axis label {text!r}")
    return out


# ------------------------------------------------------------ the report's figures
class Capture:
    """A figure writer that keeps the figures instead of writing them."""

    def __init__(self):
        self.figures = {}
        self.captions = {}

    def save(self, fig, out_dir, name, formats=("png", "pdf"), caption=None):
        self.figures[name] = fig
        self.captions[name] = caption
        return [out_dir / f"{name}.{f}" for f in formats] + [out_dir / f"{name}.txt"]


def _tables(sc, an):
    """Result tables of the shape ``fdsim run`` writes, with made-up rates."""
    steps, onset = sc.simulation.steps, sc.simulation.onset
    labels = [f.label for f in an.faults]
    k = np.arange(1, steps + 1)
    rows = []
    for m in ("hybrid", "bounded", "chi2"):
        for dist, base in (("uniform", 0.005), ("vertex", 0.01), ("worst", 0.02)):
            for fault in ["none", *labels]:
                mdf = next((f.mdf for f in an.faults if f.label == fault), 0.0)
                rate = np.full(steps, base) if fault == "none" else np.where(k > onset + 3, 0.99, base)
                if fault == "none" and dist == "worst":
                    rate = rate.copy()
                    rate[-1] = 0.4                          # the adversary's jump at k = K
                rows.append(pd.DataFrame({"method": m, "disturbance": dist, "fault": fault, "k": k, "rate": rate,
                                          "ci_low": rate * 0.5, "ci_high": np.minimum(1, rate * 1.5 + 0.002),
                                          "magnitude": mdf, "magnitude_mdf": 1.0 if fault != "none" else 0.0,
                                          "level": 0.99}))
    per_step = pd.concat(rows, ignore_index=True)
    mags = [0.25, 0.5, 0.75, 1.0, 1.5, 2.0]
    power = pd.DataFrame([{"method": m, "disturbance": "uniform", "fault": f, "magnitude_mdf": x,
                           "rate": min(1.0, x), "ci_low": max(0.0, x - 0.1), "ci_high": min(1.0, x + 0.1),
                           "runs": 100, "level": 0.99} for m in ("hybrid", "bounded", "chi2") for f in labels
                          for x in mags])
    own = power[power["method"] == "bounded"].assign(mdf=1.0)
    # a transient window of the first fault under worst (the made-up rates miss it for 3 steps after the onset)
    window = {"method": "hybrid", "disturbance": "worst", "fault": labels[0], "k_first": onset + 1,
              "k_last": onset + 3, "d_first": 1, "d_last": 3}
    summary = {"onset": onset, "steps": steps, "runs": 100, "level": 0.99, "transient_misses": [window]}
    return {"per_step": per_step, "power": power, "summary": summary, "power_own_mdf": own}


_CACHE: dict = {}


def _report_figures(sc, an, width):
    key = (sc.name, width)
    if key not in _CACHE:
        cap = Capture()
        draw_figures(sc, an, _tables(sc, an), Path("unused"), writer=cap, width=width)
        frame = scenario_delay_mdf(sc, an, 20).to_frame()
        cap.figures["mdf_delay"] = tf.figure_delay_mdf(frame, fault_units=sc.fault_units, width=width)
        labels = [f.label for f in an.faults]
        trade = pd.DataFrame([{"fault": f, "rho_max": r, "mdf_ratio": 1 + r, "mdf_d5_ratio": 2 - r}
                              for f in labels for r in (0.5, 0.7, 0.9)])
        cap.figures["tradeoff"] = tf.figure_tradeoff(trade, width=width)
        _CACHE[key] = cap
    return _CACHE[key]


NAMES = ("mdf_actuator", "mdf_sensor", "separation_actuator", "separation_sensor", "fdi", "coverage_hybrid",
         "coverage_bounded", "coverage_chi2", "power", "mdf_delay", "tradeoff")


# Both scenarios and both widths in the default run; the other two pairs, the same checks on
# the same figures drawn at the other width, with -m slow.
@pytest.mark.parametrize("scenario, width", [
    ("vehicle", "single"), ("manipulator", "double"),
    pytest.param("vehicle", "double", marks=pytest.mark.slow),
    pytest.param("manipulator", "single", marks=pytest.mark.slow),
])
def test_every_report_figure_is_fit_for_a_journal(scenario, width, request):
    sc = request.getfixturevalue(scenario)
    an = request.getfixturevalue("vehicle_analysis" if scenario == "vehicle" else "manip_analysis")
    cap = _report_figures(sc, an, width)
    assert set(cap.figures) == set(NAMES)                   # every figure the report draws is checked
    found = {name: problems(fig) for name, fig in cap.figures.items()}
    assert {n: p for n, p in found.items() if p} == {}
    for name, fig in cap.figures.items():
        assert fig.get_size_inches()[0] == pytest.approx(pl.WIDTHS[width]), name
        pickle.dumps(fig)                                   # the figure workers receive them pickled


@pytest.mark.parametrize("scenario", ["vehicle", "manipulator"])
def test_every_report_figure_has_a_caption(scenario, request):
    sc = request.getfixturevalue(scenario)
    an = request.getfixturevalue("vehicle_analysis" if scenario == "vehicle" else "manip_analysis")
    cap = _report_figures(sc, an, "double")
    drawn = {n for n in cap.captions}
    assert drawn == set(NAMES) - {"mdf_delay", "tradeoff"}
    for name, text in cap.captions.items():
        assert text and text.strip().endswith("."), name


def test_shipped_scenarios_declare_units(vehicle, manipulator, vehicle_analysis, manip_analysis):
    for sc, an in ((vehicle, vehicle_analysis), (manipulator, manip_analysis)):
        assert sc.output_units is not None and all(sc.output_units)
        assert set(sc.fault_units) == {f.label for f in an.faults}


def test_the_manipulator_caption_explains_its_loop(manipulator, manip_analysis):
    cap = _report_figures(manipulator, manip_analysis, "double")
    assert "complex" in cap.captions["separation_actuator"] and "loop" in cap.captions["separation_actuator"]


def test_sensor_faults_are_written_sigma_s(vehicle_analysis):
    fig, arts = pl.figure_mdf("vehicle", vehicle_analysis, "sensor")
    legend = " ".join(t.get_text() for t in fig.legends[0].get_texts())
    assert r"\bar{\sigma}" in legend and r"\lambda" not in legend
    fig, _ = pl.figure_mdf("vehicle", vehicle_analysis, "actuator")
    assert r"\bar{\lambda}" in " ".join(t.get_text() for t in fig.legends[0].get_texts())


def test_separation_colour_bar_counts_steps_after_the_fault(vehicle, vehicle_analysis):
    cap = _report_figures(vehicle, vehicle_analysis, "double")
    fig = cap.figures["separation_actuator"]
    cbar = next(ax for ax in fig.axes if hasattr(ax, "_colorbar"))._colorbar
    onset = vehicle.simulation.onset
    assert cbar.norm.vmin == 1 and cbar.norm.vmax == vehicle.simulation.steps - onset
    assert f"k - {onset}" in cbar.ax.get_ylabel()


def test_coverage_without_alpha_draws_no_alpha_line(vehicle, vehicle_analysis):
    per_step = _tables(vehicle, vehicle_analysis)["per_step"]
    _, out = pl.figure_coverage("vehicle", per_step, 0.05, method="bounded")
    assert out["healthy"]["alpha"] is None
    assert all(d["one_minus_alpha"] is None for d in out["detection"].values())
    _, out = pl.figure_coverage("vehicle", per_step, 0.05, method="hybrid")
    assert out["healthy"]["alpha"] is not None
    # The adversary's target is a vertical line, not in the rate legend; its jump is written off the scale.
    assert np.allclose(out["target"].get_xdata(), vehicle.simulation.steps)
    assert [t.get_text() for t in out["healthy"]["off_scale"]] == [f"worst: 0.4 at $k = {vehicle.simulation.steps}$"]
    fig = out["axes"][0].figure
    assert not any("target" in t.get_text() for t in fig.legends[0].get_texts())


def test_coverage_titles_give_the_magnitude_in_mdf_units(vehicle, vehicle_analysis):
    per_step = _tables(vehicle, vehicle_analysis)["per_step"]
    _, out = pl.figure_coverage("vehicle", per_step, 0.05, fault_units=vehicle.fault_units)
    f = vehicle_analysis.faults[0]
    title = out["axes"][1].get_title(loc="left")
    assert rf"1 \times \mathrm{{MDF}} = {f.mdf:.3g}" in title and "a.u." in title
    assert "magnitude" not in title


def test_coverage_shades_the_transient_windows_of_its_method(vehicle, vehicle_analysis):
    from fdsim.stats import miss_windows

    per_step = _tables(vehicle, vehicle_analysis)["per_step"]
    onset, runs = vehicle.simulation.onset, 1000
    # the windows of fdsim.stats.miss_windows on counts missed at d = 2..4 and d = 9 (every run missed)
    alarms = np.full(vehicle.simulation.steps, runs)
    alarms[[onset + 1, onset + 2, onset + 3, onset + 8]] = 0
    found = miss_windows(alarms, runs, onset, 0.05)
    assert [(w["k_first"], w["k_last"]) for w in found] == [(onset + 2, onset + 4), (onset + 9, onset + 9)]
    windows = [{**w, "method": "hybrid", "disturbance": "worst", "fault": "f2"} for w in found]
    windows.append({**found[0], "method": "chi2", "disturbance": "worst", "fault": "f1"})   # another method's
    fig, out = pl.figure_coverage("vehicle", per_step, 0.05, method="hybrid", onset=onset, transient=windows)
    spans = out["transient"]
    assert set(spans) == {f.label for f in vehicle_analysis.faults}
    assert [len(spans[f]) for f in ("f1", "f2", "s1", "s2")] == [0, 2, 0, 0]
    panel = next(ax for ax in out["axes"][1:] if "f_{2}" in ax.get_title(loc="left") or "f_2" in
                 ax.get_title(loc="left"))
    assert all(p.axes is panel for p in spans["f2"])
    xs = [[p.get_x(), p.get_x() + p.get_width()] if hasattr(p, "get_width") else
          sorted({float(x) for x in np.asarray(p.get_xy())[:, 0]}) for p in spans["f2"]]
    assert np.allclose(xs, [[onset + 1.5, onset + 4.5], [onset + 8.5, onset + 9.5]])
    assert any("transient" in t.get_text() for t in fig.legends[0].get_texts())
    assert problems(fig) == []
    caption = pl.caption_coverage("hybrid", 100, 0.99, windows)
    assert "2 windows; f2" in caption and "MDF-within-d figure, mdf_delay" in caption
    # negative control: without windows nothing is shaded and the caption says nothing of them
    fig, out = pl.figure_coverage("vehicle", per_step, 0.05, method="hybrid", onset=onset)
    assert not any(out["transient"].values()) and "Shaded" not in pl.caption_coverage("hybrid", 100, 0.99)
    assert not any("transient" in t.get_text() for t in fig.legends[0].get_texts())
    assert "Shaded" not in pl.caption_coverage("bounded", 100, 0.99, windows)
    # The panels' magnitudes are the hybrid MDF's for every method, and the caption says so.
    assert "in units of the hybrid MDF (not of this detector's own MDF" in pl.caption_coverage("bounded", 100)
    assert "in units of the hybrid MDF." in pl.caption_coverage("hybrid", 100)


# ------------------------------------------------------------ negative controls
def _good():
    fig = Figure(figsize=(7.0, 3.0), layout="constrained")
    ax = fig.subplots()
    ax.plot([0, 1], [0, 1])
    ax.set_xlabel("$r_1$ [rad]")
    ax.set_ylabel("rate")
    pl.dimensionless(ax.yaxis.label)
    return fig, ax


def test_the_checker_passes_a_good_figure():
    assert problems(_good()[0]) == []


@pytest.mark.parametrize("spoil, expected", [
    (lambda fig, ax: fig.suptitle("a title"), "suptitle"),
    (lambda fig, ax: ax.set_xlabel("$r_1$ [rad]", fontsize=6), "6 pt text"),
    (lambda fig, ax: ax.text(0.5, 0.5, "note", fontsize=6.5), "6.5 pt text"),
    (lambda fig, ax: ax.set_xlabel("$r_1$"), "no unit"),
    (lambda fig, ax: ax.set_ylabel(""), "no y label"),
    (lambda fig, ax: fig.add_subplot(2, 2, 4).set_ylabel("x [m]"), "empty axes"),
    (lambda fig, ax: fig.set_size_inches(6.0, 3.0), "width 6"),
    (lambda fig, ax: fig.set_size_inches(7.0, 9.5), "height 9.5"),
    (lambda fig, ax: fig.text(1.05, 0.5, "outside"), "text outside the figure"),
])
def test_the_checker_fails_a_spoilt_figure(spoil, expected):
    fig, ax = _good()
    spoil(fig, ax)
    assert any(p.startswith(expected) for p in problems(fig)), problems(fig)


@pytest.mark.parametrize("width", ["double", "single"])
@pytest.mark.parametrize("scenario", ["vehicle", "manipulator"])
def test_the_detect_figure_is_fit_for_a_journal(scenario, width, request):
    sc = request.getfixturevalue(scenario)
    an = request.getfixturevalue("vehicle_analysis" if scenario == "vehicle" else "manip_analysis")
    rng = np.random.default_rng(0)
    lo, hi = an.R.interval_hull()
    r = rng.uniform(1.5 * np.asarray(lo), 1.5 * np.asarray(hi), size=(200, 2))
    det = pd.DataFrame({"k": np.arange(1, 201), "r1": r[:, 0], "r2": r[:, 1],
                        "alarm": ~np.asarray(an.R.contains(r), dtype=bool)})
    fig = figure_detection(det, an.R, title="unused", units=sc.output_units, width=width)
    assert problems(fig) == []


@pytest.mark.parametrize("command", ["plot", "reproduce"])
def test_a_bad_width_is_one_line_and_exit_2(command, capsys, tmp_path):
    argv = [command, "vehicle"] if command == "plot" else [command, "--scenarios", "vehicle"]
    rc = main([*argv, "--width", "double2", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2
    assert len(err.strip().splitlines()) == 1
    assert "--width" in err and "double2" in err and "single" in err and "double" in err
    assert not any(tmp_path.iterdir())                       # nothing was computed


def test_a_bad_width_is_refused_by_the_library(vehicle_analysis):
    with pytest.raises(FdsimError, match=r"^width must be one of single, double, got 'wide'$"):
        pl.figure_mdf("vehicle", vehicle_analysis, "actuator", width="wide")


def test_save_figure_writes_the_caption_beside_the_figure(tmp_path, vehicle_analysis):
    fig, _ = pl.figure_mdf("vehicle", vehicle_analysis, "actuator")
    paths = pl.save_figure(fig, tmp_path, "mdf", caption="The MDF   geometry.\nOf the vehicle.")
    assert [p.name for p in paths] == ["mdf.png", "mdf.pdf", "mdf.txt"]
    assert (tmp_path / "mdf.txt").read_text(encoding="utf-8") == "The MDF geometry. Of the vehicle.\n"
    other = tmp_path / "other"
    other.mkdir()
    fig, _ = pl.figure_mdf("vehicle", vehicle_analysis, "actuator")
    assert [p.name for p in pl.save_figure(fig, other, "mdf")] == ["mdf.png", "mdf.pdf"]
    assert not (other / "mdf.txt").exists()                  # no caption, no file


def test_each_power_panel_marks_its_own_mdf(vehicle, vehicle_analysis):
    t = _tables(vehicle, vehicle_analysis)
    _, arts = pl.figure_power("vehicle", t["power"], 0.05, own_mdf=t["power_own_mdf"])
    assert arts["hybrid"]["mdf"].get_label() == "hybrid MDF"
    assert arts["bounded"]["mdf"].get_label() == "bounded MDF"      # the middle panel: its own MDF
    assert arts["bounded"]["one_minus_alpha"] is None                # no alpha of its own
    assert arts["chi2"]["one_minus_alpha"] is not None


def _delay_frame(peak):
    d = np.arange(1, 21)
    rows = [{"fault": f, "d": int(x), "mdf_d": s * (1 + (peak - 1) * np.exp(-(x - 1))), "steady_mdf": s,
             "sets": "steady"} for f, s in (("f1", 0.2), ("s1", 0.3)) for x in d]
    return pd.DataFrame(rows)


def test_mdf_delay_axis_is_linear_unless_the_range_is_wide():
    fig = tf.figure_delay_mdf(_delay_frame(2.0), fault_units={"f1": "N", "s1": "N"})
    a, b = fig.axes
    assert a.get_yscale() == "linear" and b.get_yscale() == "linear"
    assert a.get_ylabel() == r"$\mathrm{MDF}_d$ [N]"
    lines = [a.get_lines()[0], a.get_lines()[2]]                      # the two curves (each with its steady line)
    assert lines[0].get_marker() != lines[1].get_marker() and lines[0].get_linestyle() != lines[1].get_linestyle()
    fig = tf.figure_delay_mdf(_delay_frame(100.0))
    assert fig.axes[0].get_yscale() == "log"


@pytest.mark.parametrize("width", ["double", "single"])
def test_mission_figure_is_fit_for_a_journal_at_both_widths(width):
    from fdsim.report.mission import SET_COLORS, MissionCurves, figure_mission

    Ts = (10, 20, 50, 100, 200)
    g = pd.DataFrame([{"T": T, "set": s, "gaussian_rate": min(1.0, 0.004 * T * (i + 1)), "mdf_ratio": 1 + 0.02 * i * T
                       / 10} for T in Ts for i, s in enumerate(SET_COLORS)])
    sim = pd.DataFrame([{"T": T, "set": s, "disturbance": d, "rate": 0.03, "ci_low": 0.01, "ci_high": 0.06}
                        for T in (20, 100) for s in SET_COLORS for d in ("uniform", "worst")])
    fig = figure_mission(MissionCurves(0.05, g, sim, pd.DataFrame(), 10_000, 300), width)
    assert problems(fig) == []
    assert fig.get_size_inches()[0] == pytest.approx(pl.WIDTHS[width])
    ax, bx = fig.axes[:2]
    # single: the panels stacked; double: side by side
    pa, pb = ax.get_position(), bx.get_position()
    assert (pb.y1 <= pa.y0) if width == "single" else (pb.x0 >= pa.x1)
    sizes = [t.get_fontsize() for t in fig.findobj(Text) if t.get_text().strip()]
    assert min(sizes) >= pl.MIN_FONT
