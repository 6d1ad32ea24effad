"""Figures: what is drawn equals what was computed.

The polygons are the zonotopes' vertices, the arrows end at lambda f*, the
Fig. 7 axes mark the injection step, colours follow the Okabe-Ito palette, and
every figure file is a non-empty PNG and PDF.  Agg backend, no files but in
``tmp_path``.
"""
from __future__ import annotations

from types import SimpleNamespace

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402
from matplotlib import colors as mcolors  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from fdsim.report import figures as pl  # noqa: E402
from fdsim.analysis.core import analyse  # noqa: E402
from fdsim.cli.plot import decision_traces, fault_trajectory, fdi_detectors  # noqa: E402
from fdsim.sets.zonotope import Zonotope  # noqa: E402

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
PDF_MAGIC = b"%PDF-"


@pytest.fixture(params=["vehicle", "manipulator"])
def case(request, vehicle, vehicle_analysis, manipulator, manip_analysis):
    return (vehicle, vehicle_analysis) if request.param == "vehicle" else (manipulator, manip_analysis)


@pytest.fixture(scope="module")
def three_outputs(make_random_model):
    """A random stable model with three outputs (set figures become projections)."""
    model = make_random_model(np.random.default_rng(3), 4, 3, n_f=2, n_s=1)
    return analyse(model, 0.05)


def _ax():
    return Figure().add_subplot()


def _open(poly):
    """The polygon's vertices without the closing repeat of the first one."""
    xy = poly.get_xy()
    return xy[:-1] if np.allclose(xy[0], xy[-1]) and len(xy) > 1 else xy


# ----------------------------------------------------------- set geometry
def test_polygon_vertices_are_the_zonotope_vertices(case):
    _, an = case
    poly = pl.plot_zonotope(an.R, _ax())
    np.testing.assert_array_equal(_open(poly), an.R.vertices_2d())


def test_polygon_is_a_patch_of_the_axes_and_inside_the_view(case):
    _, an = case
    ax = _ax()
    poly = pl.plot_zonotope(an.R, ax)
    assert poly in ax.patches and poly.get_clip_box() is not None          # clipped to the axes, as add_patch does
    lo, hi = an.R.vertices_2d().min(axis=0), an.R.vertices_2d().max(axis=0)
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    assert x0 <= lo[0] and x1 >= hi[0] and y0 <= lo[1] and y1 >= hi[1]
    np.testing.assert_allclose(ax.dataLim.get_points(), [lo, hi])     # the data limits are the set's extent


def test_mdf_geometry_draws_h_tilde_and_arrow_to_lambda_f_star(case):
    _, an = case
    D = Zonotope(np.zeros(2), 2.0 * an.R.generators)                     # <0, H~> = R + (-R)
    for f in an.faults:
        art = pl.plot_mdf_geometry(an, f, _ax())
        np.testing.assert_array_equal(_open(art.set), D.vertices_2d())
        tip = f.direction * f.mdf
        np.testing.assert_allclose(art.arrow.xy, tip, rtol=1e-12)        # the arrow ends at lambda f*
        np.testing.assert_allclose(art.arrow.xyann, [0.0, 0.0])          # ... and starts at the origin
        np.testing.assert_allclose(np.ravel(art.point.get_data()), tip, rtol=1e-12)
        assert D.norm(tip) == pytest.approx(1.0, rel=1e-6)               # on the boundary of <0, H~>
        assert f"{f.mdf:.4g}" in art.label.get_text()                    # f* written beside it
        assert f.label[1:] in art.label.get_text()


def test_separation_draws_both_sets_and_arrow_between_centres(case):
    sc, an = case
    f = an.faults[0]
    r = fault_trajectory(sc, an, f, steps=40)
    art = pl.plot_set_separation(an, f, _ax(), trajectory=r, onset=10)
    np.testing.assert_array_equal(_open(art.healthy_set), an.R.vertices_2d())
    np.testing.assert_array_equal(_open(art.faulty_set), f.faulty_set.vertices_2d())
    np.testing.assert_allclose(art.arrow.xyann, an.R.center)
    np.testing.assert_allclose(art.arrow.xy, f.faulty_set.center)
    np.testing.assert_allclose(np.subtract(art.arrow.xy, art.arrow.xyann), f.direction * f.mdf, rtol=1e-9,
                               atol=1e-12)
    # Healthy circles k = 1..10, faulty triangles after, coloured by d = k - onset.
    np.testing.assert_allclose(art.healthy_points.get_offsets(), r[:10])
    np.testing.assert_allclose(art.faulty_points.get_offsets(), r[10:])
    # One colour scale, over the faulty steps only: the healthy points carry no colour value.
    assert art.healthy_points.get_array() is None
    np.testing.assert_array_equal(art.faulty_points.get_array(), np.arange(1, 31))
    assert art.faulty_points.norm.vmin == 1 and art.faulty_points.norm.vmax == 30


def test_separation_thins_long_trajectories_and_rings_the_first_alarm(case):
    sc, an = case
    f = next(x for x in an.faults if np.isfinite(x.mdf))
    r = fault_trajectory(sc, an, f, steps=300, onset=10, seed=5)
    art = pl.plot_set_separation(an, f, _ax(), trajectory=r, onset=10, first_alarm=14)
    stride = int(np.ceil(290 / pl.MAX_MARKED_STEPS))
    np.testing.assert_allclose(art.faulty_points.get_offsets(), r[10::stride][:, list(art.pair)])
    np.testing.assert_allclose(art.path.get_xydata(), r[:, list(art.pair)])      # the path stays whole
    np.testing.assert_allclose(art.first_alarm.get_xydata(), r[13:14, list(art.pair)])


def test_palette_is_okabe_ito(case):
    _, an = case
    art = pl.plot_set_separation(an, an.faults[0], _ax())
    assert mcolors.to_hex(art.healthy_set.get_edgecolor()).upper() == pl.OKABE_ITO["vermillion"]
    assert mcolors.to_hex(art.faulty_set.get_edgecolor()).upper() == pl.OKABE_ITO["blue"]
    assert set(pl.METHOD_COLORS.values()) <= set(pl.OKABE_ITO.values())
    assert set(pl.FAULT_COLORS) <= set(pl.OKABE_ITO.values())


def test_axes_carry_symbols_and_titles_name_the_fault(vehicle_analysis):
    f = vehicle_analysis.faults[2]
    ax = _ax()
    pl.plot_mdf_geometry(vehicle_analysis, f, ax)
    assert ax.get_xlabel() == "$r_{1}$" and ax.get_ylabel() == "$r_{2}$"
    assert "sensor fault" in ax.get_title() and "s_{1}" in ax.get_title()
    assert "projection" not in ax.get_title()


def test_projections_when_more_than_two_outputs(three_outputs):
    an = three_outputs
    D = Zonotope(np.zeros(3), 2.0 * an.R.generators)
    for f in an.faults:
        pair = pl.default_pair(an, f)
        M = pl.projector(3, pair)
        ax = _ax()
        art = pl.plot_mdf_geometry(an, f, ax)
        assert art.pair == pair
        np.testing.assert_array_equal(_open(art.set), (M @ D).vertices_2d())
        np.testing.assert_allclose(art.arrow.xy, M @ (f.direction * f.mdf), rtol=1e-12)
        assert "projection onto" in ax.get_title()
        assert ax.get_xlabel() == f"$r_{{{pair[0] + 1}}}$" and ax.get_ylabel() == f"$r_{{{pair[1] + 1}}}$"
        sep = pl.plot_set_separation(an, f, _ax())
        np.testing.assert_array_equal(_open(sep.faulty_set), (M @ f.faulty_set).vertices_2d())
    fig, _ = pl.figure_mdf("random", an)
    assert not fig.get_suptitle()                      # the projection is said in the caption instead
    assert "2-D projection" in pl.caption_mdf(an, "actuator")
    assert "2-D projection" in pl.caption_separation(an, "actuator")


def _pair(R, direction):
    return pl.default_pair(SimpleNamespace(R=R), SimpleNamespace(direction=np.asarray(direction, dtype=float)))


def test_default_pair_follows_the_fault_direction_relative_to_R():
    """Four outputs; R's interval hull has half-widths 1, 10, 0.1, 1 (the fourth
    generator moves outputs 1, 2 and 4 together), so the pair is known by hand."""
    R = Zonotope([5.0, -3.0, 0.0, 2.0], [[0.5, 0.0, 0.0, 0.5],
                                         [0.0, 9.5, 0.0, -0.5],
                                         [0.0, 0.0, 0.1, 0.0],
                                         [0.0, 0.0, 0.0, 1.0]])
    lo, hi = R.interval_hull()
    np.testing.assert_allclose(np.subtract(hi, lo) / 2, [1.0, 10.0, 0.1, 1.0])
    # Direction relative to the half-widths: 0.5, 0.3, 2, 0.3 -> outputs 3 and 1,
    # although output 2 has the largest component of the direction.
    assert _pair(R, [0.5, 3.0, 0.2, 0.3]) == (0, 2)
    # The sign does not matter, and the pair comes sorted.
    assert _pair(R, [-0.5, -3.0, -0.2, 0.3]) == (0, 2)
    # Relative scores 0, 0.5, 0.1, 1 -> outputs 2 and 4; raising the component
    # along the narrow output 3 to 0.1 (score 1) replaces output 2.
    assert _pair(R, [0.0, 5.0, 0.01, 1.0]) == (1, 3)
    assert _pair(R, [0.0, 5.0, 0.1, 1.0]) == (2, 3)
    # A fault moving along output 4 only: it and the next best output (here the
    # first of the tied zeros) are shown.
    assert _pair(R, [0.0, 0.0, 0.0, 1.0])[1] == 3


def test_default_pair_in_the_plane_is_the_plane():
    R = Zonotope(np.zeros(2), [[1.0, 0.0], [0.0, 100.0]])
    assert _pair(R, [0.0, 1.0]) == (0, 1) and _pair(R, [1.0, 0.0]) == (0, 1)


def test_projector_rejects_bad_pairs():
    with pytest.raises(ValueError, match="two different outputs"):
        pl.projector(3, (1, 1))
    with pytest.raises(ValueError, match="two different outputs"):
        pl.projector(2, (0, 2))


def test_ax_none_draws_on_the_current_axes(vehicle_analysis):
    fig = plt.figure()
    try:
        art = pl.plot_mdf_geometry(vehicle_analysis, vehicle_analysis.faults[0])
        assert art.set.axes is fig.axes[0]
    finally:
        plt.close(fig)


# ----------------------------------------------------------- Fig. 7
def test_decision_trace_times_by_hand():
    detected = np.array([0, 1, 0, 0, 1, 1, 1, 0], dtype=bool)          # k = 1..8; alarm at k = 2 is pre-onset
    label = np.array([0, 3, 0, 0, 3, 1, 1, 0])
    tr = pl.DecisionTrace.from_decisions("hybrid", detected, label, ("healthy", "f1", "f2", "unknown"), "f1", 3)
    assert tr.detection_time == 5 and tr.isolation_time == 6 and tr.steps == 8
    assert tr.sustained_isolation_time is None                         # f1 at k = 6, 7 but not at k = 8
    settled = pl.DecisionTrace.from_decisions("hybrid", detected, np.array([0, 3, 0, 0, 1, 3, 1, 1]),
                                              ("healthy", "f1", "f2", "unknown"), "f1", 3)
    assert settled.isolation_time == 5 and settled.sustained_isolation_time == 7
    assert pl.diagnosis_summary([settled, tr], "isolation") == "hybrid $k \\geq 7$, hybrid none"
    never = pl.DecisionTrace.from_decisions("bounded", np.zeros(8, bool), np.zeros(8, int),
                                            ("healthy", "f1", "unknown"), "f1", 3)
    assert never.detection_time is None and never.isolation_time is None
    assert pl.diagnosis_summary([tr, never], "detection") == "hybrid $k = 5$, bounded never"


@pytest.fixture(scope="module")
def vehicle_traces(vehicle, vehicle_analysis):
    sc, an = vehicle, vehicle_analysis
    dets, methods = fdi_detectors(sc, an)
    out = {}
    for f in an.faults:
        r = fault_trajectory(sc, an, f)
        out[f.label] = decision_traces(dets, r, f.label, sc.simulation.onset)
    return out, methods


def test_fdi_traces_match_the_detectors(vehicle, vehicle_analysis, vehicle_traces):
    traces, methods = vehicle_traces
    assert methods[0] == "hybrid"
    hybrid = traces["f1"][0]
    r = fault_trajectory(vehicle, vehicle_analysis, vehicle_analysis.faults[0])
    inside = vehicle_analysis.R.contains(r)
    np.testing.assert_array_equal(hybrid.detected, ~inside)
    assert hybrid.detection_time is not None and hybrid.detection_time > vehicle.simulation.onset
    assert not hybrid.detected[:hybrid.detection_time - 1][vehicle.simulation.onset:].any()


def test_fdi_axes_mark_the_injection_step(vehicle, vehicle_traces):
    traces, methods = vehicle_traces
    onset = vehicle.simulation.onset
    fig, arts = pl.figure_fdi("vehicle", traces)
    axes = [ax for ax in fig.axes]
    assert len(axes) == 2 * len(traces)
    for ax in axes:
        vertical = [ln for ln in ax.lines if len(ln.get_xdata()) == 2
                    and np.allclose(ln.get_xdata(), [onset, onset]) and ln.get_linestyle() == "--"]
        assert len(vertical) == 1, ax.get_title()
        assert ax.get_xlabel() in ("step $k$", "")
        assert ax.get_xlim() == (max(0, onset - 5) + 0.5, onset + 50 + 0.5)     # the 50 steps after the onset
    for (a, b), lab in zip(arts, traces):
        assert a.onset.get_xdata()[0] == onset and b.onset.get_xdata()[0] == onset
        for tr in traces[lab]:
            line = a.diagnosis[tr.method]
            if tr.detection_time is None:
                assert line is None
            else:
                assert line.get_xdata()[0] == tr.detection_time
            k, y = a.traces[tr.method].get_data()
            np.testing.assert_array_equal(k, np.arange(1, tr.steps + 1))
    assert axes[-1].get_xlabel() == "step $k$"
    assert set(methods) <= {"hybrid", "bounded"}


def test_fdi_rejects_bad_input(vehicle_traces):
    traces, _ = vehicle_traces
    with pytest.raises(ValueError, match="detection"):
        pl.plot_fdi(traces["f1"], _ax(), what="delay")
    with pytest.raises(ValueError, match="no decision traces"):
        pl.plot_fdi([], _ax())


# ----------------------------------------------------------- coverage, power
def _per_step(alpha=0.05, K=30, onset=10):
    rows = []
    for dist, base in (("uniform", 0.01), ("worst", 0.03)):
        for k in range(1, K + 1):
            rows.append({"method": "hybrid", "disturbance": dist, "fault": "none", "k": k, "rate": base,
                         "ci_low": base / 2, "ci_high": base * 1.5})
            rows.append({"method": "hybrid", "disturbance": dist, "fault": "f1", "k": k,
                         "rate": 0.0 if k <= onset else 1.0, "ci_low": 0.0, "ci_high": 1.0})
    return pd.DataFrame(rows)


def test_coverage_lines_band_and_alpha():
    ps = _per_step()
    ax = _ax()
    out = pl.plot_healthy_coverage(ps, 0.05, ax)
    assert set(out) == {"uniform", "worst", "alpha", "off_scale"}
    assert out["off_scale"] == []                                      # every rate within the zoomed axis
    np.testing.assert_allclose(out["alpha"].get_ydata(), [0.05, 0.05])
    np.testing.assert_allclose(out["worst"].get_ydata(), 0.03)
    np.testing.assert_array_equal(out["worst"].get_xdata(), np.arange(1, 31))
    assert len(ax.collections) == 2                                    # one band per disturbance
    assert ax.get_xlabel() == "step $k$"
    assert ax.get_ylim()[1] == pytest.approx(0.1)                      # zoomed: 2 alpha, not 1
    det = pl.plot_detection_rate(ps, 0.05, _ax(), onset=10)
    np.testing.assert_allclose(det["one_minus_alpha"].get_ydata(), [0.95, 0.95])
    np.testing.assert_allclose(det["onset"].get_xdata(), [10, 10])


def test_power_marks_mdf_and_one_minus_alpha():
    power = pd.DataFrame([{"method": "hybrid", "fault": f, "magnitude_mdf": m, "rate": min(1.0, m),
                           "ci_low": max(0.0, m - 0.1), "ci_high": min(1.0, m + 0.1), "runs": 100, "disturbance": "uniform"}
                          for f in ("f1", "s1") for m in (0.5, 1.0, 1.5)])
    out = pl.plot_power(power, 0.05, _ax())
    np.testing.assert_allclose(out["mdf"].get_xdata(), [1.0, 1.0])
    np.testing.assert_allclose(out["one_minus_alpha"].get_ydata(), [0.95, 0.95])
    # Each fault's points are set a little apart (at most 12 % of the spacing) so that the bars stay visible.
    x1, x2 = out["f1"].lines[0].get_xdata(), out["s1"].lines[0].get_xdata()
    np.testing.assert_allclose(x1, [0.5, 1.0, 1.5], atol=0.12 * 0.5 + 1e-12)
    np.testing.assert_allclose(x2, [0.5, 1.0, 1.5], atol=0.12 * 0.5 + 1e-12)
    assert np.all(x2 - x1 > 0.05)
    assert out["f1"].lines[0].get_marker() != out["s1"].lines[0].get_marker()      # not told apart by colour alone


# ----------------------------------------------------------- files
def test_save_figure_writes_png_and_pdf(tmp_path, vehicle_analysis):
    fig, _ = pl.figure_mdf("vehicle", vehicle_analysis, "actuator")
    paths = pl.save_figure(fig, tmp_path / "figures", "mdf_actuator")
    assert [p.name for p in paths] == ["mdf_actuator.png", "mdf_actuator.pdf"]
    png, pdf = (p.read_bytes() for p in paths)
    assert png.startswith(PNG_MAGIC) and len(png) > 10_000
    assert pdf.startswith(PDF_MAGIC) and len(pdf) > 5_000
    # 300 dpi: the PNG is the figure size in inches times 300 pixels.
    width = int.from_bytes(png[16:20], "big")
    assert width == round(fig.get_figwidth() * pl.DPI)


def test_undetectable_fault_has_no_faulty_set(make_random_model, rebuild_model):
    model = make_random_model(np.random.default_rng(5), 3, 2, n_f=2, n_s=1)
    G = np.array(model.G)
    G[:, 1] = 0.0                                                      # f2 never moves the residual
    an = analyse(rebuild_model(model, G=G), 0.05)
    f2 = an.fault("actuator", 2)
    assert not np.isfinite(f2.mdf)
    ax = _ax()
    sep = pl.plot_set_separation(an, f2, ax)
    assert sep.faulty_set is None and sep.arrow is None
    assert any("not detectable" in t.get_text() for t in ax.texts)
    art = pl.plot_mdf_geometry(an, f2, _ax())
    assert "not detectable" in art.label.get_text()
    fig, arts = pl.figure_separation("zero", an, None, {})
    assert len(arts) == 3
