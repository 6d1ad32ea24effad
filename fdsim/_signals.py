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


class Interruption(KeyboardInterrupt):
    """Raised by the handler of SIGINT or SIGTERM; ``signum`` says which."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _handler(signum, frame):
    _received.append(signum)
    # The first signal unwinds the stack.  A second one while the clean-up runs
    # is only recorded, so that the clean-up (removing a staged result set)
    # completes; a third insists.
    if len(_received) == 1 or len(_received) >= 3:
        raise Interruption(signum)


def install() -> dict | None:
    """Handle SIGINT and SIGTERM alike; returns the previous handlers (``None``
    outside the main thread, where handlers cannot be set)."""
    if threading.current_thread() is not threading.main_thread():
        return None
    _received.clear()
    previous = {s: signal.getsignal(s) for s in SIGNALS}
    for s in SIGNALS:
        signal.signal(s, _handler)
    return previous


def restore(previous: dict | None) -> None:
    if previous is None:
        return
    for s, h in previous.items():
        signal.signal(s, h if h is not None else signal.SIG_DFL)


def received() -> int | None:
    """The first signal received since :func:`install`, or ``None``."""
    return _received[0] if _received else None


def exit_code(exc: BaseException | None = None) -> int:
    """130 for SIGINT (and a plain ``KeyboardInterrupt``), 143 for SIGTERM."""
    signum = getattr(exc, "signum", None) or received() or signal.SIGINT
    return EXIT_CODES.get(signum, 128 + int(signum))


@contextlib.contextmanager
def deferred():
    """Hold SIGINT and SIGTERM back for the duration (the few renames that swap a
    result set in).  Yields a function telling whether one arrived meanwhile; it
    is delivered when the block ends."""
    main = threading.current_thread() is threading.main_thread()
    if main:
        old = signal.pthread_sigmask(signal.SIG_BLOCK, SIGNALS)
    try:
        yield (lambda: bool(_received) or bool(main and set(signal.sigpending()) & set(SIGNALS)))
    finally:
        if main:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)
