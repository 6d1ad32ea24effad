"""The Dask backend: same numbers and files as a local run, a worker killed
mid-run, workers that keep dying, Ctrl-C.  Loopback-only clusters of two
workers; skipped when the optional extra ``fdsim[dask]`` is not installed."""
from __future__ import annotations

import os
import signal
import types
import time

import numpy as np
import pytest

distributed = pytest.importorskip("distributed")
pytestmark = pytest.mark.filterwarnings("ignore:Port 8787 is already in use")

from fdsim.cli.main import main  # noqa: E402
from fdsim.errors import SimulationError  # noqa: E402
from fdsim.simulation import cluster as fcluster  # noqa: E402
from fdsim.simulation.detectors import SetDetector  # noqa: E402
from fdsim.simulation.engine import block_seeds, make_plan, map_blocks, run, simulate_block  # noqa: E402
from fdsim.simulation.rare import estimate_false_alarm  # noqa: E402

COUNT_FIELDS = ("alarms", "first_alarm", "first_detection", "first_isolation", "final_decision",
                "vertex_alarms", "vertex_runs")


@pytest.fixture(scope="module")
def threads_client():
    """Two single-threaded workers in this process, on tcp loopback (so the CLI can reach it)."""
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, host="127.0.0.1",
                                  protocol="tcp://", dashboard_address=None) as cl, distributed.Client(cl) as c:
        yield c


@pytest.fixture(scope="module")
def process_cluster():
    """Two worker processes with nannies (a killed worker is restarted)."""
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None, silence_logs=50) as cl, distributed.Client(cl) as c:
        yield c


@pytest.fixture(scope="module")
def vplan(vehicle, vehicle_analysis):
    det = SetDetector.from_sets("hybrid", vehicle_analysis.R, vehicle_analysis.faults)
    return make_plan(vehicle.model, vehicle_analysis, steps=20, disturbance="worst"), det


def _same_counts(a, b):
    assert a.keys() == b.keys()
    for k in a:
        assert a[k].runs == b[k].runs
        for f in COUNT_FIELDS:
            assert np.array_equal(getattr(a[k], f), getattr(b[k], f)), f


def test_counts_identical_to_a_local_run(threads_client, vplan):
    plan, det = vplan
    local = run(plan, [det], 70000, 3, jobs=2)
    remote = run(plan, [det], 70000, 3, client=threads_client)
    _same_counts(local, remote)
    other = run(plan, [det], 70000, 4, client=threads_client)
    assert not np.array_equal(other["hybrid"].alarms, local["hybrid"].alarms)


def test_importance_sampling_identical_to_a_local_run(threads_client, vehicle, vehicle_analysis):
    from fdsim.analysis import analyse

    an = analyse(vehicle.model, 1e-5)
    det = SetDetector.from_sets("hybrid", an.R, an.faults)
    plan = make_plan(vehicle.model, an, steps=20, disturbance="uniform")
    a = estimate_false_alarm(plan, det, 50000, 1, analysis=an, alpha=1e-5)
    b = estimate_false_alarm(plan, det, 50000, 1, analysis=an, alpha=1e-5, client=threads_client)
    assert a.rate == b.rate and a.ci_high == b.ci_high and a.ess_alarm == b.ess_alarm


def _files(d):
    return {p.name: p.read_bytes() for p in sorted(d.iterdir())}


@pytest.mark.parametrize("extra", [[], ["--estimator", "is", "--alpha", "1e-6"]])
def test_cli_files_identical_with_a_scheduler(threads_client, tmp_path, capsys, extra):
    args = ["run", "scenarios/vehicle.toml", "--runs", "20000", "--steps", "20",
            "--methods", "hybrid", "--no-power", *extra]
    assert main([*args, "--out", str(tmp_path / "local")]) == 0
    assert main([*args, "--out", str(tmp_path / "dask"), "--scheduler", threads_client.scheduler.address]) == 0
    capsys.readouterr()
    local, dask = _files(tmp_path / "local" / "vehicle"), _files(tmp_path / "dask" / "vehicle")
    assert local.keys() == dask.keys() and len(local) >= 2
    assert local == dask


def test_cli_local_cluster(tmp_path, capsys):
    """--dask starts (and stops) a LocalCluster of --jobs workers."""
    args = ["run", "scenarios/vehicle.toml", "--runs", "20000", "--steps", "20", "--disturbance", "worst",
            "--estimator", "is", "--alpha", "1e-6"]
    assert main([*args, "--out", str(tmp_path / "a")]) == 0
    assert main([*args, "--out", str(tmp_path / "b"), "--dask", "--jobs", "2"]) == 0
    assert "holds" in capsys.readouterr().out
    assert _files(tmp_path / "a" / "vehicle") == _files(tmp_path / "b" / "vehicle")


def test_worker_killed_mid_run_is_retried(process_cluster, vplan):
    """SIGKILL one worker after the first block has come back: the scheduler reruns
    its blocks elsewhere (the nanny restarts it) and the counts are those of a local run."""
    plan, det = vplan
    runs = 6 * 16384
    local = run(plan, [det], runs, 8, jobs=2)
    pids = list(process_cluster.run(os.getpid).values())
    totals = {}
    killed = []

    def on_result(part):
        for name, cnt in part.items():
            if name in totals:
                totals[name].add(cnt)
            else:
                totals[name] = cnt
        if not killed:
            os.kill(pids[0], signal.SIGKILL)
            killed.append(pids[0])

    map_blocks(lambda ss, first, n: simulate_block(plan, [det], ss, n, first), block_seeds(8, runs), 2,
               on_result, client=process_cluster)
    assert killed
    _same_counts(local, totals)


def test_workers_that_keep_dying_give_a_clear_error_and_no_files(threads_client, tmp_path, capsys, monkeypatch):
    """When the scheduler gives up on a block (KilledWorker: it killed every worker it
    ran on) the CLI exits 2 with one line and leaves no output folder.  The task
    raises the scheduler's own exception so that the test needs no dying processes."""
    def killed(fn, *a):
        raise distributed.KilledWorker("fdsim-block-0", types.SimpleNamespace(address="tcp://127.0.0.1:1"), 3)

    monkeypatch.setattr(fcluster, "_run_block", killed)
    out = tmp_path / "res"
    code = main(["run", "scenarios/vehicle.toml", "--runs", "100", "--steps", "20", "--no-power",
                 "--methods", "hybrid", "--out", str(out), "--scheduler", threads_client.scheduler.address])
    err = capsys.readouterr().err
    assert code == 2
    assert "Dask workers kept dying" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_ctrl_c_cancels_the_blocks(threads_client, vplan, tmp_path):
    """KeyboardInterrupt while waiting: it propagates, the queued blocks are cancelled
    (only the few already running finish) and none stays on the scheduler."""
    plan, det = vplan
    log = tmp_path / "blocks"
    log.write_text("")
    seen = []

    def block(ss, first, n):                  # the block function travels serialised: count in a file
        with open(log, "a") as f:
            f.write("x")
        return simulate_block(plan, [det], ss, n, first)

    def on_result(part):
        seen.append(part)
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt) as info:     # info keeps the futures referenced
        map_blocks(block, block_seeds(1, 40 * 16384), 2, on_result, client=threads_client)
    time.sleep(2.0)
    assert len(seen) == 1
    ran = len(log.read_text())
    assert 1 <= ran <= 8, ran                  # of 40
    assert not any(threads_client.processing().values())
    tasks = threads_client.run_on_scheduler(lambda dask_scheduler: [k for k in dask_scheduler.tasks
                                                                    if str(k).startswith("fdsim-block")])
    assert tasks == []
    del info


def test_ctrl_c_in_the_cli_leaves_no_files(threads_client, tmp_path, capsys, monkeypatch):
    from fdsim.study import progress

    def interrupt(self, label, done, total):
        raise KeyboardInterrupt

    monkeypatch.setattr(progress.ProgressBar, "__call__", interrupt)
    out = tmp_path / "res"
    code = main(["run", "scenarios/vehicle.toml", "--runs", "40000", "--steps", "20", "--estimator", "is",
                 "--out", str(out), "--scheduler", threads_client.scheduler.address])
    err = capsys.readouterr().err
    assert code != 0 and "interrupted" in err
    assert not out.exists()


@pytest.mark.parametrize("argv,match", [
    (["--dask", "--scheduler", "tcp://127.0.0.1:1"], "exclude each other"),
    (["--scheduler", "tcp://127.0.0.1:1"], "cannot connect"),
    (["--estimator", "fast"], "--estimator must be one of"),
    (["--alpha", "2"], "--alpha"),
])
def test_bad_options_are_one_line_errors(tmp_path, capsys, argv, match, monkeypatch):
    monkeypatch.setattr(fcluster, "CONNECT_TIMEOUT", 1.0)
    out = tmp_path / "res"
    code = main(["run", "scenarios/vehicle.toml", "--runs", "100", "--steps", "20", "--out", str(out), *argv])
    err = capsys.readouterr().err
    assert code == 2 and match in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_missing_extra_is_a_clear_error(monkeypatch):
    import builtins

    real = builtins.__import__

    def fake(name, *a, **k):
        if name == "distributed":
            raise ModuleNotFoundError(name)
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", fake)
    with pytest.raises(SimulationError, match=r"fdsim\[dask\]"):
        with fcluster.dask_client(local=True):
            pass


def _fake_service(answer: bytes | None):
    """A loopback server that accepts and stays silent (``None``) or sends ``answer``."""
    import socket
    import threading

    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(4)
    held = []

    def serve():
        while True:
            try:
                conn, _ = srv.accept()
            except OSError:
                return
            held.append(conn)
            if answer is not None:
                conn.sendall(answer)

    threading.Thread(target=serve, daemon=True).start()
    return srv, f"tcp://127.0.0.1:{srv.getsockname()[1]}"


@pytest.mark.parametrize("answer, match", [
    (None, "accepted the connection but sent no Dask handshake within 1 s"),
    (b"HTTP/1.1 400 Bad Request\r\n\r\n", "answered with bytes that are not a Dask handshake"),
    (b"SSH-2.0-OpenSSH_9.6\r\n", "answered with bytes that are not a Dask handshake"),
])
def test_a_service_that_is_not_a_scheduler_is_named_within_the_timeout(tmp_path, capsys, monkeypatch, answer,
                                                                       match):
    import time

    monkeypatch.setattr(fcluster, "CONNECT_TIMEOUT", 1.0)
    srv, address = _fake_service(answer)
    try:
        t0 = time.monotonic()
        code = main(["run", "scenarios/vehicle.toml", "--runs", "20", "--steps", "15", "--out", str(tmp_path / "o"),
                     "--scheduler", address])
        took = time.monotonic() - t0
    finally:
        srv.close()
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and match in err[0] and took < 30
    assert not (tmp_path / "o").exists()


def test_the_probe_passes_a_real_scheduler(threads_client):
    fcluster.probe_scheduler(threads_client.scheduler.address, 5.0)
