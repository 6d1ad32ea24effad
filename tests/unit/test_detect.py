"""The detector on recorded data: ``fdsim simulate`` writes a log, ``fdsim detect``
and ``fdsim.detect`` run the observer on it; the streaming ``Monitor`` gives the
same detections; bad data is one line naming the row and the column."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import fdsim
from fdsim.cli.main import main
from fdsim.simulation.detectors import SetDetector
from fdsim.study.recorded import burn_in_steps

VEH = "scenarios/vehicle.toml"


def _main(capsys, argv):
    rc = main(argv)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


@pytest.fixture(scope="module")
def vehicle_log():
    sc = fdsim.load_scenario(VEH)
    return sc, fdsim.simulate_log(sc, steps=400, fault="s1", magnitude=1.0, fault_onset=200, seed=5)


def test_the_log_has_the_shape_of_a_recording(vehicle_log):
    sc, log = vehicle_log
    assert list(log.columns) == ["k", "u1", "y1", "y2", "fault", "magnitude"]
    assert (log["k"] == np.arange(1, 401)).all()
    assert (log.loc[log["k"] <= 200, "fault"] == "none").all() and (log.loc[log["k"] > 200, "fault"] == "s1").all()
    mdf = next(f.mdf for f in fdsim.analyse(sc).faults if f.label == "s1")
    assert log["magnitude"].iloc[-1] == pytest.approx(mdf)


def test_detect_gives_the_membership_of_the_residuals_step_for_step(vehicle_log):
    # The residuals recomputed from the log by an independent observer loop, and the
    # engine's own membership oracle on them.
    sc, log = vehicle_log
    res = fdsim.detect(sc, log)
    m = sc.model
    x = np.zeros(m.n_x)
    R = []
    for _, row in log.iterrows():
        y, u = row[["y1", "y2"]].to_numpy(float), row[["u1"]].to_numpy(float)
        r = y - m.C @ x
        R.append(r)
        x = m.A @ x + m.B @ u + m.L @ r
    R = np.array(R)
    np.testing.assert_allclose(res.detections[["r1", "r2"]].to_numpy(), R, rtol=0, atol=1e-12)
    an = fdsim.analyse(sc)
    inside = SetDetector.from_sets("hybrid", an.R, an.faults).inside(np.ascontiguousarray(R.T))
    np.testing.assert_array_equal(res.detections["inside"].to_numpy(), inside)


def test_the_fault_is_found_and_isolated(vehicle_log):
    sc, log = vehicle_log
    s = fdsim.detect(sc, log).summary
    after = [a for a, b in s["alarm_steps"] if b > 200]
    assert after and 200 < max(after[0], 201) <= 205            # alarmed within a few steps of the onset
    assert sum(b - a + 1 for a, b in s["alarm_steps"] if b <= 200) <= 3    # before it: at the healthy rate
    assert s["isolated"] == "ambiguous" and s["burn_in"] == burn_in_steps(sc.model) == 10
    assert s["alarm_steps"][-1][1] == 400


@pytest.mark.parametrize("fault", ["f1", "f2", "s1", "s2"])
def test_isolation_is_the_studys_rule(fault):
    # The decision named in most alarms of a log equals the study's most frequent decision at K
    # for the same fault at its MDF (f1, f2 isolated; s1, s2 in several faulty sets on the vehicle).
    sc = fdsim.load_scenario(VEH)
    log = fdsim.simulate_log(sc, steps=400, fault=fault, magnitude=1.0, fault_onset=200, seed=5)
    got = fdsim.detect(sc, log).summary["isolated"]
    study = fdsim.validate(sc, runs=300, disturbances=("uniform",), methods=("hybrid",), power=False,
                           progress=False).confusion.set_index("true")
    row = study.loc[fault, [c for c in study.columns if c.startswith("decided_")]]
    assert got == row.astype(int).idxmax().removeprefix("decided_")


def test_a_healthy_log_read_with_the_wrong_model_raises_alarms():
    # Negative control: the same healthy log with its outputs wired the wrong way round.
    sc = fdsim.load_scenario(VEH)
    log = fdsim.simulate_log(sc, steps=3000, seed=6)
    right = fdsim.detect(sc, log).summary["alarms"]
    wrong = fdsim.detect(sc, log, columns={"y1": "y2", "y2": "y1"}).summary["alarms"]
    assert right <= 20 and wrong > 500


def test_the_monitor_gives_the_same_detections_as_detect(vehicle_log):
    sc, log = vehicle_log
    res = fdsim.detect(sc, log)
    mon = fdsim.Monitor(sc)
    recs = [mon.update(r[["y1", "y2"]].to_numpy(float), u=r[["u1"]].to_numpy(float)) for _, r in log.iterrows()]
    d = res.detections
    assert np.array_equal(np.array([r["residual"] for r in recs]), d[["r1", "r2"]].to_numpy())
    assert [r["alarm"] for r in recs] == d["alarm"].tolist()
    assert [r["candidates"] for r in recs] == d["candidates"].tolist()
    # run() continues from the monitor's state: two halves give the whole
    mon = fdsim.Monitor(sc)
    halves = pd.concat([mon.run(log.iloc[:150]), mon.run(log.iloc[150:])], ignore_index=True)
    assert np.array_equal(halves[["r1", "r2"]].to_numpy(), d[["r1", "r2"]].to_numpy())
    assert halves["alarm"].tolist() == d["alarm"].tolist()


def test_the_command_line_and_the_api_agree(tmp_path, capsys, vehicle_log):
    sc, log = vehicle_log
    rc, out, err = _main(capsys, ["simulate", VEH, "--fault", "s1", "--magnitude", "1", "--fault-onset", "200",
                                  "--steps", "400", "--seed", "5", "--out", str(tmp_path / "log.csv")])
    assert rc == 0, err
    written = pd.read_csv(tmp_path / "log.csv")
    np.testing.assert_array_equal(written[["u1", "y1", "y2"]].to_numpy(), log[["u1", "y1", "y2"]].to_numpy())
    rc, out, err = _main(capsys, ["detect", VEH, str(tmp_path / "log.csv"), "--out", str(tmp_path / "r"), "--json",
                                  "--fail-on-alarm"])
    assert rc == 1, err
    doc = json.loads(out)
    api = fdsim.detect(sc, log).summary
    for key in ("first_alarm", "alarms", "alarm_steps", "isolated", "burn_in"):
        assert doc[key] == api[key]
    folder = tmp_path / "r" / "vehicle" / "detect"
    cli = pd.read_csv(folder / "detections.csv", keep_default_na=False)
    assert cli["alarm"].tolist() == fdsim.detect(sc, log).detections["alarm"].tolist()
    assert (folder / "figures" / "detect.png").stat().st_size > 10_000
    # without --fail-on-alarm the data were processed: 0
    assert _main(capsys, ["detect", VEH, str(tmp_path / "log.csv"), "--out", str(tmp_path / "r")])[0] == 0


def test_detect_streams_a_csv_in_chunks(tmp_path, monkeypatch, vehicle_log):
    from fdsim.study import recorded

    sc, log = vehicle_log
    log.to_csv(tmp_path / "log.csv", index=False)
    whole = fdsim.detect(sc, tmp_path / "log.csv")
    monkeypatch.setattr(recorded, "CHUNK_ROWS", 37)
    chunked = fdsim.detect(sc, tmp_path / "log.csv")
    assert chunked.detections.equals(whole.detections)


def test_named_columns_extra_columns_and_missing_samples(vehicle_log):
    sc, log = vehicle_log
    renamed = log.rename(columns={"y1": "position", "u1": "torque"}).assign(temperature=20.0)
    res = fdsim.detect(sc, renamed, columns={"y1": "position", "u1": "torque"})
    assert res.summary["extra_columns"] == ["temperature"]
    assert res.detections["alarm"].tolist() == fdsim.detect(sc, log).detections["alarm"].tolist()
    holes = log.copy()
    holes.loc[[50, 51], "y2"] = np.nan
    skip = fdsim.detect(sc, holes, missing="skip")
    assert skip.summary["missing"] == 2 and skip.detections["skipped"].sum() == 2
    hold = fdsim.detect(sc, holes, missing="hold")
    assert hold.summary["missing"] == 2 and not hold.detections["skipped"].any()


def _bad(tmp_path, text: str) -> Path:
    p = tmp_path / "bad.csv"
    p.write_text(text, encoding="utf-8")
    return p


GOOD = "k,u1,y1,y2\n" + "".join(f"{k},0,0,0\n" for k in range(1, 41))


@pytest.mark.parametrize("name, text, args, message", [
    ("missing-column", "k,u1,y1\n1,0,0\n", [], "the log lacks the columns y2; expected u1, y1, y2"),
    ("mapped-missing", GOOD, ["--columns", "y2=level"], "the log lacks the columns y2 (column 'level')"),
    ("unknown-signal", GOOD, ["--columns", "y3=a"], "--columns: unknown signal 'y3'"),
    ("bad-pair", GOOD, ["--columns", "y2"], "--columns must be NAME=COLUMN pairs"),
    ("not-a-number", GOOD.replace("\n5,0,0,0\n", "\n5,0,abc,0\n"), [], "row 6, column y1: not a number, got 'abc'"),
    ("nan-cell", GOOD.replace("\n5,0,0,0\n", "\n5,0,NaN,0\n"), [], "row 6, column y1: empty or NaN"),
    ("empty-cell", GOOD.replace("\n5,0,0,0\n", "\n5,0,,0\n"), [], "row 6, column y1: empty or NaN"),
    ("k-gap", GOOD.replace("\n5,0,0,0\n", "\n7,0,0,0\n"), [], "row 6, column k: k must increase by one"),
    ("k-repeat", GOOD.replace("\n5,0,0,0\n", "\n4,0,0,0\n"), [], "row 6, column k: k must increase by one"),
    ("too-short", "k,u1,y1,y2\n1,0,0,0\n2,0,0,0\n", [], "not more than the burn-in of 10 steps"),
    ("empty-file", "", [], "is empty"),
    ("header-only", "k,u1,y1,y2\n", [], "has no rows"),
    ("infinite", GOOD.replace("\n5,0,0,0\n", "\n5,0,inf,0\n"), [], "row 6, column y1: must be finite"),
    ("hold-at-start", GOOD.replace("1,0,0,0\n", "1,0,,0\n", 1), ["--missing", "hold"],
     "row 2, column y1: empty or NaN with no earlier sample to hold"),
    ("spaced-nan", GOOD.replace("\n5,0,0,0\n", "\n5,0, NaN,0\n"), [], "row 6, column y1: empty or NaN"),
    ("spaced-blank", GOOD.replace("\n5,0,0,0\n", "\n5,0,  ,0\n"), [], "row 6, column y1: empty or NaN"),
    ("spaced-text", GOOD.replace("\n5,0,0,0\n", "\n5,0, abc,0\n"), [], "row 6, column y1: not a number"),
])
def test_bad_data_is_one_line_exit_2_nothing_written(tmp_path, capsys, name, text, args, message):
    path = _bad(tmp_path, text)
    rc, out, err = _main(capsys, ["detect", VEH, str(path), "--out", str(tmp_path / "r"), *args])
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and message in lines[0], err
    assert not (tmp_path / "r").exists()


def test_spaces_after_the_commas_read_as_without(tmp_path, vehicle_log):
    # A log written with ", " between the cells (and in the header) gives the same detections.
    sc, log = vehicle_log
    plain, spaced = tmp_path / "plain.csv", tmp_path / "spaced.csv"
    log.to_csv(plain, index=False)
    spaced.write_text(plain.read_text(encoding="utf-8").replace(",", ", "), encoding="utf-8")
    a, b = fdsim.detect(sc, str(plain)).detections, fdsim.detect(sc, str(spaced)).detections
    assert len(a) == len(log) and a["alarm"].any()
    pd.testing.assert_frame_equal(a, b)


def test_good_data_of_the_table_passes(tmp_path, capsys):
    # Negative control for the table: the unmodified file is accepted.
    rc, out, err = _main(capsys, ["detect", VEH, str(_bad(tmp_path, GOOD)), "--out", str(tmp_path / "r")])
    assert rc == 0, err


def test_simulate_refuses_to_replace_a_users_file(tmp_path, capsys):
    target = tmp_path / "notes.csv"
    target.write_text("my,own\n1,2\n")
    rc, out, err = _main(capsys, ["simulate", VEH, "--steps", "30", "--out", str(target)])
    assert rc == 2 and "is not a log fdsim simulate wrote" in err and target.read_text() == "my,own\n1,2\n"
    assert _main(capsys, ["simulate", VEH, "--steps", "30", "--out", str(tmp_path / "log.csv")])[0] == 0
    assert _main(capsys, ["simulate", VEH, "--steps", "40", "--out", str(tmp_path / "log.csv")])[0] == 0


def test_the_burn_in_from_a_bound_on_the_initial_error():
    # A larger initial error needs more steps; the start-up transient of a log whose
    # observer starts far from the plant raises no alarm within that burn-in.
    sc = fdsim.load_scenario(VEH)
    an = fdsim.analyse(sc)
    small, large = burn_in_steps(sc.model, 0.01, an.R), burn_in_steps(sc.model, 10.0, an.R)
    assert 0 <= small < large
    log = fdsim.simulate_log(sc, steps=400, seed=8)
    far = fdsim.detect(sc, log, x0=[5.0, -5.0], e0_radius=5.0).summary
    assert far["burn_in"] == burn_in_steps(sc.model, 5.0, an.R) and far["alarms"] <= 3
    # Negative control: no burn-in, and the transient is flagged.
    assert fdsim.detect(sc, log, x0=[5.0, -5.0], burn_in=0).summary["first_alarm"] == 1


def test_no_alarm_inside_the_burn_in_and_one_right_after():
    # An observer started far from the plant: the transient is outside R for many steps,
    # so the first alarm is the first step after the burn-in, whatever the burn-in.
    sc = fdsim.load_scenario(VEH)
    log = fdsim.simulate_log(sc, steps=100, seed=8)
    for b in (0, 5, 9):
        s = fdsim.detect(sc, log, x0=[50.0, -50.0], burn_in=b).summary
        assert s["first_alarm"] == b + 1 and s["burn_in"] == b


def test_hold_carries_the_last_sample_across_chunks(tmp_path, monkeypatch, vehicle_log):
    from fdsim.study import recorded

    sc, log = vehicle_log
    holes = log.copy()
    holes.loc[[37, 38], "y1"] = np.nan                # the first rows of the second chunk of 37
    holes.to_csv(tmp_path / "holes.csv", index=False)
    whole = fdsim.detect(sc, holes, missing="hold")
    monkeypatch.setattr(recorded, "CHUNK_ROWS", 37)
    chunked = fdsim.detect(sc, tmp_path / "holes.csv", missing="hold")
    assert chunked.summary["missing"] == 2
    assert chunked.detections.equals(whole.detections)


def test_an_analysis_of_another_system_is_refused(vehicle_log):
    sc, log = vehicle_log
    other = fdsim.analyse(fdsim.load_scenario("manipulator"))
    with pytest.raises(fdsim.FdsimError, match="^analysis was made for another system"):
        fdsim.detect(sc, log, analysis=other)
    with pytest.raises(fdsim.FdsimError, match="^analysis was made for another system"):
        fdsim.Monitor(sc, analysis=other)


def test_simulate_refuses_inputs_of_the_wrong_size(tmp_path, capsys):
    (tmp_path / "u.csv").write_text("u1\n" + "0\n" * 5)
    rc, out, err = _main(capsys, ["simulate", VEH, "--steps", "30", "--inputs", str(tmp_path / "u.csv"),
                                  "--out", str(tmp_path / "log.csv")])
    assert rc == 2 and "inputs must be 30 rows of 1 finite numbers" in err and not (tmp_path / "log.csv").exists()


def test_detections_csv_is_the_table_as_arrows_csv_writer_writes_it(tmp_path):
    # The vectorised writer against Arrow's own CSV writer on the same table: every
    # combination of the flags, each label, residuals of every magnitude and sign.
    import pyarrow as pa
    import pyarrow.csv as pacsv

    from fdsim.study.recorded import DetectionChunk, DetectionsWriter

    rng = np.random.default_rng(3)
    n, labels = 2000, ("", "f1", "s2", "unknown", "ambiguous")
    R = rng.standard_normal((n, 3)) * 10.0 ** rng.integers(-12, 12, (n, 3))
    R[:5] = [[0.0, -0.0, 1.0], [1e-300, 5e-324, 1e300], [0.1, 0.2, 0.3], [np.pi, -np.e, 1 / 3], [2.0, 1e16, 123.0]]
    inside, alarm, skipped = (rng.random((3, n)) < 0.5)
    code = rng.integers(0, len(labels), n)
    parts = [DetectionChunk(np.arange(a, b) + 1, R[a:b], inside[a:b], alarm[a:b], code[a:b], skipped[a:b], labels)
             for a, b in ((0, 700), (700, 701), (701, n))]
    with DetectionsWriter(tmp_path / "det.csv") as w:
        for p in parts:
            w.write(p)
    table = pa.Table.from_pandas(pd.concat([p.frame() for p in parts], ignore_index=True), preserve_index=False)
    pacsv.write_csv(table, tmp_path / "ref.csv", write_options=pacsv.WriteOptions(quoting_style="needed"))
    assert (tmp_path / "det.csv").read_bytes() == (tmp_path / "ref.csv").read_bytes()
    back = pd.read_csv(tmp_path / "det.csv", keep_default_na=False)
    assert np.array_equal(back[["r1", "r2", "r3"]].to_numpy(), R)     # the residuals exactly


def test_a_long_log_is_read_in_chunks_with_the_same_detections(tmp_path, monkeypatch, vehicle_log):
    from fdsim.study import recorded

    sc, log = vehicle_log
    log.to_csv(tmp_path / "log.csv", index=False, float_format="%.17g")
    whole = fdsim.detect(sc, log)
    seen = []
    monkeypatch.setattr(recorded, "CHUNK_ROWS", 37)
    with recorded.DetectionsWriter(tmp_path / "det.csv") as w:
        streamed = fdsim.detect(sc, tmp_path / "log.csv", sink=lambda p: (seen.append(len(p)), w.write(p)))
    assert seen == [37] * 10 + [30]
    written = pd.read_csv(tmp_path / "det.csv", keep_default_na=False)
    pd.testing.assert_frame_equal(written, whole.detections, check_dtype=False)
    assert streamed.summary["alarm_steps"] == whole.summary["alarm_steps"]


@pytest.mark.parametrize("y, u, message", [
    ([0.0, np.nan], [0.0], "y must be 2 finite numbers"),
    ([0.0, np.inf], [0.0], "y must be 2 finite numbers"),
    ([0.0], [0.0], "y must be 2 finite numbers"),
    (0.0, [0.0], "y must be 2 finite numbers"),
    (["a", "b"], [0.0], "y must be 2 numbers"),
    ([0.0, 0.0], [np.nan], "u must be 1 finite numbers"),
    ([0.0, 0.0], [0.0, 1.0], "u must be 1 finite numbers"),
])
def test_the_monitor_refuses_a_bad_sample_and_keeps_its_state(y, u, message):
    mon = fdsim.Monitor(fdsim.load_scenario(VEH))
    mon.update([0.01, 0.02], u=[0.1])
    x = mon.x_hat.copy()
    with pytest.raises(fdsim.FdsimError, match=message):
        mon.update(y, u=u)
    assert mon.k == 1 and np.array_equal(mon.x_hat, x)
    assert mon.update(np.array([0.01, 0.02]), u=np.array([0.1]))["k"] == 2      # the good sample still goes


def _residuals(model, log):
    """The observer (2) along a log, an independent loop."""
    x, R = np.zeros(model.n_x), []
    ys, us = [c for c in log.columns if c.startswith("y")], [c for c in log.columns if c.startswith("u")]
    for y, u in zip(log[ys].to_numpy(float), log[us].to_numpy(float)):
        r = y - model.C @ x
        R.append(r)
        x = model.A @ x + model.B @ u + model.L @ r
    return np.array(R)


@pytest.mark.parametrize("name", ["vehicle", "manipulator", "scenarios/tri3.toml"])
def test_the_steady_push_is_the_best_constant_input(name):
    # Against every vertex of the disturbance and noise boxes: none moves the steady
    # residual further along d.
    import itertools

    from fdsim.simulation.adversary import healthy_target, steady_push

    sc = fdsim.load_scenario(name)
    m, an = sc.model, fdsim.analyse(sc)
    d = healthy_target(an).direction
    S = np.linalg.solve(np.eye(m.n_x) - m.A_cl, an.mrpi.H_W)
    n_w = m.W_z.n_generators

    def along(xi):
        return d @ (m.C @ S @ xi + m.F_z @ m.V_z.generators @ xi[n_w:])

    best = max(along(np.array(s)) for s in itertools.product((-1.0, 1.0), repeat=S.shape[1]))
    xi_w, xi_v = steady_push(m, an, d)
    assert along(np.r_[xi_w, xi_v]) == pytest.approx(best, rel=1e-12) and best > 0


def test_a_worst_log_is_pushed_toward_the_boundary_and_detect_still_agrees():
    # Seeded healthy logs of 20000 steps: the worst adversary holds the residual along d at
    # more than half of R_z's support (the uniform draws: near the centre) and raises
    # several times the per-step alarm rate of the uniform log.
    from fdsim.simulation.adversary import healthy_target

    sc = fdsim.load_scenario(VEH)
    an = fdsim.analyse(sc)
    d = healthy_target(an).direction
    support = np.abs(d @ an.R_z.generators).sum()
    rate, along = {}, {}
    for kind in ("uniform", "worst"):
        log = fdsim.simulate_log(sc, steps=20_000, disturbance=kind, seed=3)
        res = fdsim.detect(sc, log)
        rate[kind] = res.summary["alarms"] / 20_000
        along[kind] = float(np.mean(_residuals(sc.model, log)[100:] @ d)) / support
    assert along["worst"] > 0.5 and abs(along["uniform"]) < 0.05
    assert rate["uniform"] < 0.003 and rate["worst"] > 0.004 and rate["worst"] > 3 * rate["uniform"]
    # detect's membership on the worst log is the engine's, step for step
    log = fdsim.simulate_log(sc, steps=2000, disturbance="worst", seed=4)
    R = _residuals(sc.model, log)
    det = fdsim.detect(sc, log).detections
    np.testing.assert_allclose(det[["r1", "r2"]].to_numpy(), R, rtol=0, atol=1e-12)
    inside = SetDetector.from_sets("hybrid", an.R, an.faults).inside(np.ascontiguousarray(R.T))
    assert np.array_equal(det["inside"].to_numpy(), inside) and not inside.all()


def test_simulate_offers_the_worst_disturbance(tmp_path, capsys):
    rc, out, err = _main(capsys, ["simulate", VEH, "--disturbance", "worst", "--steps", "50", "--out",
                                  str(tmp_path / "log.csv")])
    assert rc == 0, err
    written = pd.read_csv(tmp_path / "log.csv")
    api = fdsim.simulate_log(fdsim.load_scenario(VEH), steps=50, disturbance="worst")
    np.testing.assert_array_equal(written[["y1", "y2"]].to_numpy(), api[["y1", "y2"]].to_numpy())
    rc, _, err = _main(capsys, ["simulate", VEH, "--disturbance", "hardest", "--out", str(tmp_path / "b.csv")])
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "disturbance" in err and "worst" in err
    assert not (tmp_path / "b.csv").exists()


def _named_scenario(tmp_path=None, **signals):
    """The vehicle scenario with a ``[signals]`` table (a file in ``tmp_path``, else the scenario)."""
    import tomllib

    signals = signals or {"inputs": ["steer"], "outputs": ["lateral_velocity", "yaw_rate"]}
    text = Path(VEH).read_text(encoding="utf-8") + "\n[signals]\n" + "".join(
        f"{k} = {json.dumps(v)}\n" for k, v in signals.items())
    if tmp_path is None:
        from fdsim.model.scenario import scenario_from_dict

        return scenario_from_dict(tomllib.loads(text), name="vehicle")
    (tmp_path / "named.toml").write_text(text, encoding="utf-8")
    return tmp_path / "named.toml"


def test_the_scenarios_signal_names_are_the_logs_columns():
    named, plain = _named_scenario(), fdsim.load_scenario(VEH)
    log = fdsim.simulate_log(named, steps=300, fault="f1", magnitude=2, fault_onset=150, seed=2)
    assert list(log.columns) == ["k", "steer", "lateral_velocity", "yaw_rate", "fault", "magnitude"]
    generic = fdsim.simulate_log(plain, steps=300, fault="f1", magnitude=2, fault_onset=150, seed=2)
    assert np.array_equal(log.iloc[:, 1:4].to_numpy(), generic.iloc[:, 1:4].to_numpy())
    want = fdsim.detect(plain, generic).detections
    assert fdsim.detect(named, log).detections.equals(want)                   # the names by default
    assert fdsim.detect(named, generic).detections.equals(want)               # u1, y1, ... still accepted
    swapped = log.rename(columns={"yaw_rate": "r", "lateral_velocity": "v"})
    assert fdsim.detect(named, swapped, columns={"yaw_rate": "r", "y1": "v"}).detections.equals(want)
    with pytest.raises(fdsim.FdsimError, match="the log lacks the columns yaw_rate; expected steer, "
                                               "lateral_velocity, yaw_rate"):
        fdsim.detect(named, log.drop(columns=["yaw_rate"]))


@pytest.mark.parametrize("signals, message", [
    ({"outputs": ["a"]}, "signals.outputs must be a list of 2 names"),
    ({"outputs": ["a", 3]}, "signals.outputs must be a list of 2 names"),
    ({"outputs": "a,b"}, "signals.outputs must be a list of 2 names"),
    ({"outputs": ["a", "a"]}, "got 'a' (also in signals.outputs)"),
    ({"inputs": ["a"], "outputs": ["a", "b"]}, "got 'a' (also in signals.inputs)"),
    ({"outputs": ["k", "b"]}, "got 'k'"),
    ({"outputs": ["a,b", "c"]}, "got 'a,b'"),
    ({"outputs": [" a", "c"]}, "got ' a'"),
    ({"outputs": ["", "c"]}, "got ''"),
    ({"inputs": ["a", "b"]}, "signals.inputs must be a list of 1 names"),
    ({"names": ["a"]}, "unknown key signals.names"),
])
def test_bad_signal_names_are_one_line_naming_the_field(signals, message):
    with pytest.raises(fdsim.ScenarioError) as exc:
        _named_scenario(**signals)
    assert message in str(exc.value) and "\n" not in str(exc.value)


def test_simulate_and_detect_use_the_names_of_a_scenario_file(tmp_path, capsys):
    path = str(_named_scenario(tmp_path))
    rc, out, err = _main(capsys, ["simulate", path, "--steps", "60", "--out", str(tmp_path / "log.csv")])
    assert rc == 0, err
    assert (tmp_path / "log.csv").read_text().splitlines()[0] == "k,steer,lateral_velocity,yaw_rate,fault,magnitude"
    rc, out, err = _main(capsys, ["detect", path, str(tmp_path / "log.csv"), "--out", str(tmp_path / "r"), "--json"])
    assert rc == 0, err
    assert json.loads(out)["steps"] == 60 and json.loads(out)["extra_columns"] == []
