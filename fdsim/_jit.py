"""Compiled kernels (numba) of the engine's hot loops.

The Monte Carlo engine runs its blocks on threads.  A numpy step is about two
dozen small array calls of a few microseconds each, and every call takes the
interpreter lock back when it ends; two threads then spend their time waiting
for the lock instead of computing (``python benchmarks/bench_threads.py``
measures it: such calls scale 0.7 to 1.2 on two threads, the compiled
membership 1.9).  The kernels here do one such chain of calls in a
single call that releases the lock for its whole length:

* :func:`angular_contains`: the planar angular membership of
  :meth:`fdsim.sets.membership.MembershipOracle._kernel_angular`;
* :func:`advance_pending`: the first-event tally of the engine's tracker
  (:class:`fdsim.simulation.engine._Tracker`);
* :func:`lookup_classify`: the direction lookup of the membership in three
  and four dimensions (its undecided points still go through the bracket);
* :func:`chi2_statistic`: the chi-square statistic ``|W (r - m)|^2`` of every run
  (:meth:`fdsim.methods.compare.Chi2Detector.statistic`), which the comparison
  evaluates three times per step (the test on the residual and on two Kalman
  innovations);
* :func:`kalman_step`: one step of the comparison's Kalman predictor, its
  innovation and next state (:meth:`fdsim.methods.compare._KalmanBlock.inside`);
* :func:`swept_labels`: the isolation labels of planar residuals against every
  swept set of a detector (:meth:`fdsim.simulation.detectors.SetDetector.decide_rows`:
  per fault, :meth:`fdsim.sets.swept.SweptSetOracle.contains`, then the angular
  membership), one call for all the faults.

Each kernel performs the same floating-point operations, in the same order, as
its numpy reference, with no fast-math and numpy's division semantics, so the
answers are bit-identical (``tests/crosscheck/test_jit.py`` checks this on millions of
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
from importlib.metadata import version

import numpy as np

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

_SOURCES = ("angular_contains", "advance_pending", "lookup_classify", "observer_residuals", "chi2_statistic",
            "kalman_step", "swept_labels")


_COMPILE_LOCK = threading.Lock()


def __getattr__(name: str):
    # The first use of a kernel compiles it (once, whatever the number of threads).
    if name not in _SOURCES:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    with _COMPILE_LOCK:
        if name not in globals():
            from numba import njit  # deferred: numba, compiled on first use only

            globals()[name] = njit(nogil=True, cache=True, error_model="numpy")(globals()[f"_{name}"])
    return globals()[name]


def numba_version() -> str | None:
    """The numba version in use, or ``None`` when the kernels are off."""
    if not ENABLED:
        return None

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


def _swept_labels(x, y, lx, ly, cx, cy, nn, width, fmin, zcx, zcy, keys, tx, ty, bucket, koff, toff, boff,
                  n_buckets, out):  # pragma: no cover - compiled
    """``out[j]``: the label of the point ``(x_j, y_j)`` against the ``F`` swept sets:
    ``i + 1`` if only set ``i`` holds it, ``F + 1`` if none, ``F + 2`` if several.

    Per set ``i``, the steps of :meth:`fdsim.sets.swept.SweptSetOracle.contains`:
    ``tau = (lx (x - cx) + ly (y - cy)) / nn``, ``s = max(tau - width, fmin)`` (NaN
    kept), ``q = p - lambda s``; then those of :func:`_angular_contains` for ``q``
    against the tables of set ``i`` (``keys[koff[i]:koff[i + 1]]``, ``tx``/``ty``
    from ``toff[i]``, ``bucket`` from ``boff[i]``, centre ``(zcx[i], zcy[i])``).
    """
    F = lx.shape[0]
    for j in range(x.shape[0]):
        hits = 0
        which = 0
        for i in range(F):
            tau = (lx[i] * (x[j] - cx[i]) + ly[i] * (y[j] - cy[i])) / nn[i]
            sh = tau - width[i]
            if sh < fmin[i]:
                sh = fmin[i]
            px = (x[j] - lx[i] * sh) - zcx[i]
            py = (y[j] - ly[i] * sh) - zcy[i]
            a = math.copysign(px, px * py)
            b = abs(py)
            c = a / (abs(a) + b)
            v = c + 3.0
            nb = n_buckets[i]
            if v != v:
                t = nb + 1
            else:
                t = int((v * 0.5 - 1.0) * nb)
            idx = bucket[boff[i] + t]
            if idx < 0:                       # the search of _angular_contains, written out: the
                lo = koff[i]                  # kernels call no helper functions
                hi = koff[i + 1]
                while lo < hi:
                    mid = (lo + hi) >> 1
                    if keys[mid] < c:
                        lo = mid + 1
                    else:
                        hi = mid
                idx = lo - koff[i]
            if tx[toff[i] + idx] * a + ty[toff[i] + idx] * b <= 1.0:
                hits += 1
                which = i + 1
        if hits == 1:
            out[j] = which
        elif hits == 0:
            out[j] = F + 1
        else:
            out[j] = F + 2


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


def _lookup_classify(P, W, shift, cells, pass_s, fail_s, out, amb):  # pragma: no cover - compiled
    """The direction lookup of :meth:`fdsim.sets.membership.MembershipOracle._kernel_lookup`
    for ``n = 3, 4``: per column of ``P``, ``q = W p - shift``, its orthant and
    face cell, then ``out = s <= pass_s[cell]`` (inside), ``amb`` when neither
    that nor ``s > fail_s[cell]`` (outside) decides, ``s = |q|_1``.  Returns
    the number of undecided points, which the caller sends to the bracket.

    ``W p`` is summed term by term, ``((W_i0 p_0 + W_i1 p_1) + ...)``, in the
    reference as here.
    """
    n = P.shape[0]
    N = P.shape[1]
    d = n - 1
    base = cells ** d
    width = 512                               # columns at a time: loops the compiler vectorises
    Q = np.empty((n, width))
    S = np.empty(width)
    code = np.empty(width, np.int64)
    n_amb = 0
    for j0 in range(0, N, width):
        w = min(width, N - j0)
        code[:w] = 0
        for i in range(n):
            for jj in range(w):
                Q[i, jj] = W[i, 0] * P[0, j0 + jj]
            for m in range(1, n):
                wim = W[i, m]
                for jj in range(w):
                    Q[i, jj] = Q[i, jj] + wim * P[m, j0 + jj]
            si = shift[i]
            bit = (1 << i) * base             # orthant code sum_i 2^i [q_i < 0], times cells^d
            for jj in range(w):
                v = Q[i, jj] - si
                if math.copysign(1.0, v) < 0.0:
                    code[jj] += bit
                Q[i, jj] = abs(v)
        for jj in range(w):                   # s = |q|_1, summed as in the reference
            S[jj] = Q[0, jj] + Q[1, jj]
        for i in range(2, n):
            for jj in range(w):
                S[jj] = S[jj] + Q[i, jj]
        scale = base
        for i in range(d):                    # face coordinates |q_i| / s -> cell
            scale //= cells
            for jj in range(w):
                t = Q[i, jj] / S[jj] * cells
                f = int(math.floor(t)) if t < cells - 1 else cells - 1    # NaN too: np.fmin
                code[jj] += f * scale
        for jj in range(w):
            idx = code[jj]
            s = S[jj]
            inside = s <= pass_s[idx]
            out[j0 + jj] = inside
            undecided = (not inside) and (not s > fail_s[idx])
            amb[j0 + jj] = undecided
            n_amb += undecided
    return n_amb


def _chi2_statistic(r, W, m, out):  # pragma: no cover - compiled
    """``out[j] = sum_i (sum_l W[i, l] (r[l, j] - m[l]))^2``, the sums from 0 in
    increasing ``l`` and ``i``: the operations, in their order, of
    :func:`fdsim.methods.compare.chi2_statistic_reference`.  Row by row, so that
    the innermost loops run along the runs."""
    n_y, n = r.shape
    z = np.empty(n)
    for j in range(n):
        out[j] = 0.0
    for i in range(n_y):
        for j in range(n):
            z[j] = 0.0
        for k in range(n_y):
            rk = r[k]
            w = W[i, k]
            mk = m[k]
            for j in range(n):
                z[j] += w * (rk[j] - mk)
        for j in range(n):
            out[j] += z[j] * z[j]


def _kalman_step(r, C, A_K, G, d, e, dn):  # pragma: no cover - compiled
    """For every run: the innovation ``e = r - C d`` and the next state
    ``dn = A_K d + G r``, every sum in increasing index order, as
    :func:`fdsim.methods.compare.kalman_step_reference` does."""
    n_y, n = r.shape
    n_x = d.shape[0]
    for i in range(n_y):
        ei = e[i]
        ri = r[i]
        for j in range(n):
            ei[j] = ri[j]
        for k in range(n_x):
            c = C[i, k]
            dk = d[k]
            for j in range(n):
                ei[j] -= c * dk[j]
    for i in range(n_x):
        di = dn[i]
        for j in range(n):
            di[j] = 0.0
        for k in range(n_x):
            a = A_K[i, k]
            dk = d[k]
            for j in range(n):
                di[j] += a * dk[j]
        for k in range(n_y):
            g = G[i, k]
            rk = r[k]
            for j in range(n):
                di[j] += g * rk[j]


def _observer_residuals(A, B, C, L, U, Y, x, skip, R):  # pragma: no cover - compiled
    """The Luenberger observer (2) along a log: ``r_k = y_k - C x_k`` into ``R[k]``
    and ``x_{k+1} = A x_k + B u_k + L r_k`` (predict only where ``skip[k]``); ``x`` is
    updated in place.  Explicit sums in a fixed order, so that one step at a time
    (:class:`fdsim.study.recorded.Monitor`) and a whole log give the same bits."""
    n_x = A.shape[0]
    n_y = C.shape[0]
    n_u = B.shape[1]
    nxt = np.empty(n_x)
    r = np.empty(n_y)
    for k in range(Y.shape[0]):
        for i in range(n_y):
            acc = Y[k, i]
            for j in range(n_x):
                acc -= C[i, j] * x[j]
            r[i] = 0.0 if skip[k] else acc
            R[k, i] = r[i]
        for i in range(n_x):
            acc = 0.0
            for j in range(n_x):
                acc += A[i, j] * x[j]
            for j in range(n_u):
                acc += B[i, j] * U[k, j]
            for j in range(n_y):
                acc += L[i, j] * r[j]
            nxt[i] = acc
        for i in range(n_x):
            x[i] = nxt[i]


def observer_kernel():
    """:func:`_observer_residuals`, compiled when :data:`ENABLED` (else the same loop in
    Python); for a caller that steps many times (:class:`fdsim.study.recorded.Monitor`)."""
    return globals()["__getattr__"]("observer_residuals") if ENABLED else _observer_residuals


def observer(A, B, C, L, U, Y, x, skip, R) -> None:
    """:func:`_observer_residuals` on ``Y``, compiled when :data:`ENABLED`."""
    observer_kernel()(A, B, C, L, U, Y, x, skip, R)
