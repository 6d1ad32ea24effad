"""Exception hierarchy.

Every error fdsim raises on bad input derives from :class:`FdsimError`, and also
from the matching built-in, so that ``except ValueError`` keeps working.  The
command line turns these into a one-line message and exit status 2.
"""
import contextlib


class FdsimError(Exception):
    """Base class of every error fdsim raises deliberately."""


class ScenarioError(FdsimError, ValueError):
    """A scenario file, or a value in it, is malformed or inconsistent."""


class ShapeError(ScenarioError):
    """A matrix has the wrong shape."""


class StabilityError(FdsimError, ValueError):
    """A matrix that must be Schur stable is not."""


class TooManyFacetsError(FdsimError, ValueError):
    """The facet enumeration of a zonotope would exceed the allowed count."""


class SimulationError(FdsimError, ValueError):
    """Simulation settings are invalid."""


class Interrupted(FdsimError):
    """The user stopped a command (Ctrl-C); the message says what was completed."""


@contextlib.contextmanager
def step(name: str):
    """Name the step of a command that an unexpected error comes from: an exception
    that is not fdsim's own leaves with ``exc.fdsim_step = name`` (the innermost
    step wins), so that the command line can say what failed where."""
    try:
        yield
    except FdsimError:
        raise
    except Exception as exc:
        if getattr(exc, "fdsim_step", None) is None:
            try:
                exc.fdsim_step = name
            except AttributeError:
                pass
        raise


#: Exit status of a study's command (2: bad input, 4: internal error, 130: interrupted).
EXIT_OK = 0
EXIT_VIOLATED = 1
EXIT_INCONCLUSIVE = 3


def exit_status(counts: dict, strict: bool = False) -> int:
    """The exit status for verdict counts ``{"holds": n, "violated": n, "inconclusive": n}``:
    1 when one is violated, 3 with ``strict`` when one is inconclusive, else 0."""
    if counts.get("violated", 0):
        return EXIT_VIOLATED
    if strict and counts.get("inconclusive", 0):
        return EXIT_INCONCLUSIVE
    return EXIT_OK
