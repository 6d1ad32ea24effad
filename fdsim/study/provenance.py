"""Provenance of a result: what produced it, so that it can be produced again.

Recorded in ``summary.json`` (key ``provenance``) and in ``REPORT.md``: the
fdsim version, the Python, numpy and scipy versions, the version of HiGHS's
binding ``highspy`` (which solves the LPs), the numba version of the compiled
kernels (``None`` when they are off, :mod:`fdsim._jit`), the SHA-256 of the
scenario file (or of the system's matrices when it was defined in code), the
seed and the command line.
"""
from __future__ import annotations

import hashlib
import platform
import shlex
import sys
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import scipy

from fdsim import __version__, _jit

__all__ = ["provenance", "file_sha256", "system_sha256", "command_line"]


def file_sha256(path: str | Path) -> str:
    """SHA-256 of a file's bytes, in hex.

    Examples
    --------
    >>> from fdsim.model.shipped import resolve_scenario
    >>> len(file_sha256(resolve_scenario("vehicle")))
    64
    """
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def system_sha256(model: Any) -> str:
    """SHA-256 of a model's matrices and sets (shapes and float64 bytes, in a
    fixed order): the same system gives the same digest on every platform.

    Examples
    --------
    >>> import fdsim
    >>> a = fdsim.load_scenario("vehicle").system
    >>> system_sha256(a) == system_sha256(fdsim.load_scenario("vehicle").model)
    True
    """
    h = hashlib.sha256()
    for name in ("A", "B", "C", "G", "P", "L", "E_z", "F_z", "E_g", "F_g", "w_mean", "Q_w", "v_mean", "Q_v", "K"):
        v = getattr(model, name, None)
        _feed(h, name, v)
    for name in ("W_z", "V_z"):
        Z = getattr(model, name)
        _feed(h, name + ".center", Z.center)
        _feed(h, name + ".generators", Z.generators)
    return h.hexdigest()


def _feed(h, name: str, v) -> None:
    h.update(name.encode())
    if v is None:
        h.update(b"none")
        return
    a = np.ascontiguousarray(np.asarray(v, dtype="<f8"))
    h.update(repr(a.shape).encode())
    h.update(a.tobytes())


def command_line(argv: list[str] | None = None) -> str:
    """The command line as typed, program name first (``fdsim run vehicle``),
    quoted for a POSIX shell."""
    argv = sys.argv if argv is None else argv
    prog = Path(argv[0]).name if argv else "python"
    if prog in ("__main__.py", "-m"):
        prog = "python -m fdsim"
    return " ".join([prog, *(shlex.quote(a) for a in argv[1:])])


def provenance(*, scenario_path: str | Path | None = None, model: Any = None, seed: int | None = None,
               command: str | None = None) -> dict:
    """The provenance record of a result.

    Parameters
    ----------
    scenario_path : path, optional
        The scenario file; its SHA-256 is recorded.
    model : Model, optional
        The system; the SHA-256 of its matrices is recorded.
    seed : int, optional
        The study's seed.
    command : str, optional
        The command line (``None``: a library call, recorded as such).

    Examples
    --------
    >>> p = provenance(seed=1)
    >>> sorted(p)
    ['command', 'fdsim', 'highspy', 'numba', 'numpy', 'platform', 'python', 'scenario_sha256', 'scipy', 'seed', 'system_sha256']
    """


    return {
        "fdsim": __version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "highspy": metadata.version("highspy"),
        "numba": _jit.numba_version(),
        "platform": f"{platform.system()} {platform.machine()}",
        "scenario_sha256": None if scenario_path is None else file_sha256(scenario_path),
        "system_sha256": None if model is None else system_sha256(model),
        "seed": seed,
        "command": command,
    }
