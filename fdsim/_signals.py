"""SIGINT and SIGTERM as one kind of interruption.

The command line installs :func:`install` first thing, before the numerical
modules load, so that a Ctrl-C (SIGINT) or a ``kill`` (SIGTERM) at any moment
unwinds the stack like a ``KeyboardInterrupt``: result sets being written are
discarded, nothing existing is changed, and the process exits with 130 (SIGINT)
or 143 (SIGTERM) and one line on stderr.

A signal is also recorded, so that an interruption swallowed somewhere (an
exception raised inside a finaliser is only printed as "Exception ignored") still
stops the command before it replaces any result: :func:`received`.
"""
from __future__ import annotations

import contextlib
import signal
import threading

SIGNALS = (signal.SIGINT, signal.SIGTERM)
EXIT_CODES = {signal.SIGINT: 130, signal.SIGTERM: 143}

_received: list[int] = []
_state = {"defer": 0, "committed": False, "redelivered": False}
#: Seconds after which a signal that arrived inside a finaliser is delivered again.
REDELIVERY_DELAY = 0.02


class Interruption(KeyboardInterrupt):
    """Raised by the handler of SIGINT or SIGTERM; ``signum`` says which."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _in_finaliser(frame, depth: int = 6) -> bool:
    """Whether ``frame`` (or one of its ``depth`` callers) runs a finaliser: an
    exception raised there is printed as "Exception ignored" and lost."""
    while frame is not None and depth > 0:
        code = frame.f_code
        if code.co_name == "__del__" or (code.co_name == "__call__" and code.co_filename.endswith("weakref.py")):
            return True
        frame, depth = frame.f_back, depth - 1
    return False


def _redeliver(signum: int) -> None:
    _state["redelivered"] = True
    signal.raise_signal(signum)


def _handler(signum, frame):
    if _state["redelivered"]:           # the same signal again, after a finaliser: already counted
        _state["redelivered"] = False
    else:
        _received.append(signum)
    if _state["defer"] or _state["committed"]:
        # Inside the swap of a result set the signal only counts (the swap checks
        # and undoes itself); after it, the work is done.
        return
    # The first signal unwinds the stack.  A second one while the clean-up runs
    # is only recorded, so that the clean-up (removing a staged result set)
    # completes; a third insists.
    if len(_received) == 1 or len(_received) >= 3:
        if _in_finaliser(frame):
            # Raised here it would be swallowed: deliver it again once the finaliser is done.
            threading.Timer(REDELIVERY_DELAY, _redeliver, (signum,)).start()
            return
        raise Interruption(signum)


def install() -> dict | None:
    """Handle SIGINT and SIGTERM alike; returns the previous handlers (``None``
    outside the main thread, where handlers cannot be set)."""
    if threading.current_thread() is not threading.main_thread():
        return None
    _received.clear()
    _state.update(defer=0, committed=False, redelivered=False)
    previous = {s: signal.getsignal(s) for s in SIGNALS}
    for s in SIGNALS:
        signal.signal(s, _handler)
    return previous


def restore(previous: dict | None) -> None:
    """Reinstate the handlers returned by :func:`install` (nothing when ``previous`` is ``None``)."""
    if previous is None:
        return
    for s, h in previous.items():
        signal.signal(s, h if h is not None else signal.SIG_DFL)


def received() -> int | None:
    """The first signal received since :func:`install`, or ``None``."""
    return _received[0] if _received else None


def interrupted() -> bool:
    """Whether a signal arrived before the result set was swapped in."""
    return bool(_received) and not _state["committed"]


def exit_code(exc: BaseException | None = None) -> int:
    """130 for SIGINT (and a plain ``KeyboardInterrupt``), 143 for SIGTERM."""
    signum = getattr(exc, "signum", None) or received() or signal.SIGINT
    return EXIT_CODES.get(signum, 128 + int(signum))


@contextlib.contextmanager
def deferred():
    """Hold SIGINT and SIGTERM back for the duration (the few renames that swap
    a result set in): they are recorded, not raised, whichever thread receives
    them.  Yields a function telling whether one has arrived (at any point since
    :func:`install`), so that the caller can undo its step and raise
    :class:`Interruption` itself."""
    _state["defer"] += 1
    try:
        yield lambda: bool(_received)
    finally:
        _state["defer"] -= 1


def mark_committed() -> None:
    """The command's results are in place: a signal from now on changes nothing
    and no longer interrupts."""
    _state["committed"] = True
