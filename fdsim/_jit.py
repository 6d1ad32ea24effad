"""Compiled kernels (numba) of the engine's two hot loops.

The Monte Carlo engine runs its blocks on threads.  A numpy step is about two
dozen small array calls of a few microseconds each, and every call takes the
interpreter lock back when it ends; two threads then spend their time waiting
for the lock instead of computing (measured: a 5-microsecond ufunc runs slower
on two threads than on one).  The kernels here do one such chain of calls in a
single call that releases the lock for its whole length:

* :func:`angular_contains`: the planar angular membership of
  :meth:`fdsim.sets.membership.MembershipOracle._kernel_angular`;
* :func:`advance_pending`: the first-event tally of the engine's tracker
  (:class:`fdsim.simulation.engine._Tracker`).

Each kernel performs the same floating-point operations, in the same order, as
its numpy reference, with no fast-math and numpy's division semantics, so the
answers are bit-identical (``tests/test_jit.py`` checks this on millions of
points, the boundary and non-finite ones included).  The numpy references stay
as the readable definition and the fallback.

``FDSIM_JIT=0`` in the environment turns the kernels off (``1``, the default,
uses them when numba is installed).  :data:`ENABLED` is read at call time, so
a test may switch it.
"""
from __future__ import annotations

import importlib.util
import math
import os
import threading

from fdsim.errors import ScenarioError


def _enabled_from_env() -> bool:
    raw = os.environ.get("FDSIM_JIT", "1").strip()
    if raw not in ("0", "1", ""):
        raise ScenarioError(f"FDSIM_JIT must be 0 or 1, got {raw!r}")
    return raw != "0" and importlib.util.find_spec("numba") is not None


#: Whether the compiled kernels are used (``FDSIM_JIT`` and numba installed).
#: numba itself is imported, and a kernel compiled (or loaded from its cache),
#: on the first use of that kernel, not with this module.
ENABLED: bool = _enabled_from_env()

_SOURCES = ("angular_contains", "advance_pending")


_COMPILE_LOCK = threading.Lock()


def __getattr__(name: str):
    # The first use of a kernel compiles it (once, whatever the number of threads).
    if name not in _SOURCES:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    with _COMPILE_LOCK:
        if name not in globals():
            from numba import njit

            globals()[name] = njit(nogil=True, cache=True, error_model="numpy")(globals()[f"_{name}"])
    return globals()[name]


def numba_version() -> str | None:
    """The numba version in use, or ``None`` when the kernels are off."""
    if not ENABLED:
        return None
    from importlib.metadata import version

    return version("numba")


def _angular_contains(x, y, cx, cy, keys, tx, ty, bucket, n_buckets, out):  # pragma: no cover - compiled
    """``out[j] = (x_j, y_j) in T`` for the angular tables of a planar oracle.

    The steps of the numpy reference, per point: shift by the centre, fold to
    the upper half-plane, pseudo-angle key ``c = x / (|x| + y)``, its bucket
    ``floor(((c + 3) / 2 - 1) * n_buckets)`` (the top mantissa bits of
    ``c + 3`` in ``[2, 4]``: the same integer; NaN keys take the last slot), a
    binary search of ``keys`` in buckets that hold a vertex, and the scaled
    edge test ``tx * x + ty * y <= 1``.
    """
    n = x.shape[0]
    nk = keys.shape[0]
    for j in range(n):
        px = x[j] - cx
        py = y[j] - cy
        a = math.copysign(px, px * py)
        b = abs(py)
        c = a / (abs(a) + b)
        v = c + 3.0
        if v != v:
            t = n_buckets + 1
        else:
            t = int((v * 0.5 - 1.0) * n_buckets)
        idx = bucket[t]
        if idx < 0:                           # np.searchsorted(keys, c), side "left"
            lo = 0
            hi = nk
            while lo < hi:
                mid = (lo + hi) >> 1
                if keys[mid] < c:
                    lo = mid + 1
                else:
                    hi = mid
            idx = lo
        out[j] = tx[idx] * a + ty[idx] * b <= 1.0


def _advance_pending(inside, pending):  # pragma: no cover - compiled
    """``pending &= inside`` in place; returns ``(count of inside, count of pending)``.

    A run still waiting for its first event stays pending while it is inside.
    """
    n_in = 0
    left = 0
    for j in range(inside.shape[0]):
        s = inside[j]
        if s:
            n_in += 1
        p = pending[j] and s
        pending[j] = p
        if p:
            left += 1
    return n_in, left
