"""Simulation blocks on a Dask cluster (the optional extra ``fdsim[dask]``).

The unit of work is the engine's block: ``BLOCK_RUNS`` runs with their own
:class:`numpy.random.SeedSequence` child.  :func:`map_blocks_dask` sends the
block function to every worker once (``Client.scatter``), submits one task per
block and hands the results, which are only counts and sums, to the caller as
they complete.  Counts add exactly and the importance-sampling sums are added in
block order, so a cluster run gives the same numbers, and byte-identical result
files, as a local run with the same seed.

A worker that dies is replaced by the scheduler and its blocks are run again
(the blocks are pure functions of their seed); a block that keeps killing
workers ends the run with :class:`~fdsim.errors.SimulationError`.  Ctrl-C
cancels every block still queued or running.
"""
from __future__ import annotations

import contextlib
import re
import socket
import struct
import time
import warnings

from threadpoolctl import threadpool_limits

from fdsim.errors import SimulationError

#: How long to wait for a scheduler to answer, in seconds.
CONNECT_TIMEOUT = 10.0
#: ``--dask`` starts its workers as threads of this process: they start in well under a
#: second, need no pickling and scale like processes because the engine's numpy
#: kernels release the GIL.  A cluster of worker processes or machines is reached
#: with ``--scheduler``.
LOCAL_PROCESSES = False


def _require_distributed():
    try:
        import distributed  # deferred: dask, the optional extra fdsim[dask]
    except ModuleNotFoundError:
        raise SimulationError("the Dask backend needs the optional extra: pip install 'fdsim[dask]'") from None
    return distributed


def _run_block(fn, *args):
    """One block on a worker, its BLAS on one thread (the worker's threads are the parallelism)."""

    with threadpool_limits(limits=1, user_api="blas"):
        return fn(*args)


def map_blocks_dask(fn, blocks, client, on_result) -> None:
    """Apply ``fn(seed, first_run, n)`` to every block on the Dask ``client``;
    ``on_result`` is called in the calling thread as blocks complete."""
    distributed = _require_distributed()
    remote_fn = client.scatter(fn, broadcast=True, hash=False)
    futs = [client.submit(_run_block, remote_fn, *b, pure=False, key=f"fdsim-block-{b[1]}-{id(fn):x}")
            for b in blocks]
    try:
        for fut in distributed.as_completed(futs):
            try:
                res = fut.result()
            except distributed.KilledWorker as exc:
                task = exc.args[0] if exc.args else "?"
                raise SimulationError(f"Dask workers kept dying while running simulation block {task}; "
                                      "the run was stopped and no result was kept") from None
            on_result(res)
    except BaseException:
        client.cancel(futs, force=True)
        raise
    finally:
        client.cancel([remote_fn], force=True)


#: A Dask message starts with its number of frames (a little-endian uint64): a few.
MAX_HANDSHAKE_FRAMES = 64


def probe_scheduler(address: str, timeout: float) -> None:
    """Check, within ``timeout`` seconds in all, that ``address`` (``tcp://host:port``)
    speaks first as a Dask scheduler does: it sends its handshake on connection.
    A service that stays silent (an HTTP server, a dashboard port) or answers with
    other bytes is refused by name, instead of hanging the Dask handshake."""
    m = re.fullmatch(r"tcp://\[?([^\]/]+?)\]?:(\d+)/?", address.strip())
    if m is None:                     # tls:// (the client speaks first) and in-process addresses: Dask's own check
        return
    host, port = m.group(1), int(m.group(2))
    deadline = time.monotonic() + timeout
    try:
        with socket.create_connection((host, port), timeout=timeout) as sock:
            first = b""
            while len(first) < 8:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError
                sock.settimeout(left)
                chunk = sock.recv(8 - len(first))
                if not chunk:
                    break
                first += chunk
    except TimeoutError:
        raise SimulationError(f"--scheduler: {address} accepted the connection but sent no Dask handshake within "
                              f"{timeout:g} s (is it a dashboard, an HTTP server or another service?)") from None
    except OSError as exc:
        raise SimulationError(f"--scheduler: cannot connect to {address!r} ({exc.strerror or exc})") from None
    if len(first) < 8:
        raise SimulationError(f"--scheduler: {address} closed the connection without a Dask handshake "
                              f"(got {first!r})")
    frames = struct.unpack("<Q", first)[0]
    if not 1 <= frames <= MAX_HANDSHAKE_FRAMES:
        raise SimulationError(f"--scheduler: {address} answered with bytes that are not a Dask handshake "
                              f"({first!r}); is it a Dask scheduler?")


@contextlib.contextmanager
def dask_client(*, local: bool = False, scheduler: str | None = None, workers: int = 2):
    """A Dask client for the command line: ``scheduler`` (``tcp://host:port``) for a
    running cluster, ``local`` for a LocalCluster of ``workers`` single-threaded
    workers on the loopback interface, neither for no client (``None``)."""
    if local and scheduler:
        raise SimulationError("--dask and --scheduler exclude each other: --dask starts a local cluster, "
                              "--scheduler uses a running one")
    if not local and not scheduler:
        yield None
        return
    distributed = _require_distributed()
    if scheduler:
        probe_scheduler(scheduler, CONNECT_TIMEOUT)
        try:
            client = distributed.Client(scheduler, timeout=CONNECT_TIMEOUT)
        except (OSError, TimeoutError, ValueError, MemoryError) as exc:
            raise SimulationError(f"--scheduler: cannot connect to {scheduler!r} ({type(exc).__name__}: "
                                  f"{' '.join(str(exc).split())})"[:300]) from None
        with client:
            yield client
        return
    with warnings.catch_warnings():
        # The scheduler's health endpoint falls back to a free port when 8787 is taken.
        warnings.filterwarnings("ignore", message="Port 8787 is already in use")
        cluster = distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=LOCAL_PROCESSES,
                                           host="127.0.0.1", protocol="tcp://", dashboard_address=None,
                                           silence_logs=50)
    with cluster, distributed.Client(cluster) as client:
        yield client
