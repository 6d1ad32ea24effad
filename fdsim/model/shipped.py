"""The scenarios shipped with fdsim, found by name.

An installed fdsim carries them as package data (``fdsim/scenarios/*.toml``,
copied there when the wheel is built); a source checkout has them in the
repository's ``scenarios/`` folder beside the package.  A scenario argument is
a path when that file exists, and otherwise the name of a shipped scenario
(``"vehicle"`` or ``"vehicle.toml"``).
"""
from __future__ import annotations

import os
from pathlib import Path

from fdsim.errors import ScenarioError

__all__ = ["SHIPPED", "shipped_dir", "shipped_scenarios", "resolve_scenario"]

#: The scenarios of the paper, in the order of its Section 6 (``fdsim reproduce``
#: runs these; any other TOML file shipped beside them is found by name too).
SHIPPED = ("manipulator", "vehicle")

_PACKAGE = Path(__file__).resolve().parents[1]   # the fdsim package folder


def shipped_dir() -> Path | None:
    """The folder that holds the shipped scenario files, or ``None``.

    Examples
    --------
    >>> {"manipulator.toml", "vehicle.toml"} <= {p.name for p in shipped_dir().glob("*.toml")}
    True
    """
    for d in (_PACKAGE / "scenarios", _PACKAGE.parent / "scenarios"):
        if all((d / f"{n}.toml").is_file() for n in SHIPPED):
            return d
    return None


def shipped_scenarios() -> dict[str, Path]:
    """Name -> file of every shipped scenario.

    Examples
    --------
    >>> list(shipped_scenarios())
    ['manipulator', 'vehicle']
    """
    d = shipped_dir()
    if d is None:
        raise ScenarioError("the shipped scenarios are missing from this installation "
                            f"(expected {', '.join(f'{n}.toml' for n in SHIPPED)})")
    return {n: d / f"{n}.toml" for n in SHIPPED}


def resolve_scenario(spec: str | Path) -> Path:
    """The file of a scenario given as a path or as a shipped name.

    Parameters
    ----------
    spec : str or Path
        An existing file, or ``"manipulator"`` / ``"vehicle"`` (with or without
        ``.toml``).

    Returns
    -------
    Path
        ``spec`` itself when it names an existing file or is not a bare name
        (or a ``.toml`` name that is not shipped); otherwise the shipped file.

    Raises
    ------
    ScenarioError
        A bare name that is neither a file nor a shipped scenario.

    Examples
    --------
    >>> resolve_scenario("vehicle").name
    'vehicle.toml'
    >>> resolve_scenario("lorry")
    Traceback (most recent call last):
    ...
    fdsim.errors.ScenarioError: cannot read scenario lorry: neither a file nor a shipped scenario (manipulator, vehicle)
    """
    if not isinstance(spec, (str, os.PathLike)) or not str(spec).strip():
        raise ScenarioError(f"scenario must be a file path or a shipped name ({', '.join(SHIPPED)}), got "
                            f"{spec!r}"[:300])
    p = Path(spec)
    if p.is_dir() and len(p.parts) == 1 and p.name in SHIPPED:
        return shipped_scenarios()[p.name]     # a folder of results named like it: the shipped scenario wins
    if p.exists() or len(p.parts) != 1 or p.suffix not in ("", ".toml"):
        return p
    stem = p.stem if p.suffix == ".toml" else p.name
    if stem in SHIPPED:
        return shipped_scenarios()[stem]
    d = shipped_dir()
    if d is not None and (d / f"{stem}.toml").is_file():      # another scenario shipped beside them
        return d / f"{stem}.toml"
    if p.suffix:
        return p            # a missing file: the loader says it cannot read it
    raise ScenarioError(f"cannot read scenario {spec}: neither a file nor a shipped scenario "
                        f"({', '.join(SHIPPED)})")
