"""Conversion of user input into validated arrays.

Every matrix enters fdsim through :func:`as_matrix` or :func:`as_vector`, whose
errors name the field and the expected shape.  Past this boundary the numerical
code assumes valid arrays.
"""
from __future__ import annotations

import difflib
from collections.abc import Iterable, Mapping

import numpy as np

from fdsim.errors import ScenarioError, ShapeError
from fdsim.sets.zonotope import Zonotope


def _shape_str(shape) -> str:
    return "x".join(str(s) for s in shape) if len(shape) else "a scalar"


#: Largest magnitude of an input number.  Products of a few such numbers (a
#: covariance E Q E^T, a Riccati or Lyapunov solution) must stay far from the
#: double-precision overflow at 1.8e308; past 1e15 a sum with an O(1) entry also
#: has no significant digit of the O(1) entry left.
MAX_MAGNITUDE = 1e15
#: Smallest magnitude of a non-zero input number: the square of anything smaller
#: is below the normal double-precision range (2.2e-308) and silently becomes 0.
MIN_MAGNITUDE = 1e-150


def _is_number(v) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))


def _kind(v) -> str:
    if isinstance(v, (bool, np.bool_)):
        return "a boolean"
    if isinstance(v, str):
        return "a string"
    if isinstance(v, Mapping):
        return "a table"
    if isinstance(v, (list, tuple)):
        return "a list"
    if v is None:
        return "nothing"
    return f"a {type(v).__name__}"


def _position(pos: tuple[int, ...]) -> str:
    return "(" + ", ".join(str(i + 1) for i in pos) + ")" if len(pos) > 1 else f"{pos[0] + 1}"


def _check_entries(value, name: str, pos: tuple[int, ...] = ()) -> None:
    """Every leaf of a nested list is a real number (not a string, boolean, table)."""
    if isinstance(value, np.ndarray):
        if value.dtype.kind in "iuf":
            return
        if value.dtype.kind != "O":
            raise ScenarioError(f"{name} must contain only numbers, got an array of {value.dtype}")
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            _check_entries(v, name, pos + (i,))
        return
    if not _is_number(value):
        where = f" at entry {_position(pos)}" if pos else ""
        raise ScenarioError(f"{name} must contain only numbers, got {_kind(value)} {value!r}{where}"[:300])


def check_magnitude(arr: np.ndarray, name: str) -> None:
    """Finite entries of magnitude 0 or in [MIN_MAGNITUDE, MAX_MAGNITUDE]."""
    a = np.abs(arr)
    bad = (a > MAX_MAGNITUDE) | ((a > 0) & (a < MIN_MAGNITUDE))
    if np.any(bad):
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        where = f" at entry {_position(idx)}" if idx else ""
        what = "have entries of magnitude" if arr.ndim else "be of magnitude"
        raise ScenarioError(
            f"{name} must {what} 0 or between {MIN_MAGNITUDE:g} and {MAX_MAGNITUDE:g} "
            f"(rescale the units), got {arr[idx]:g}{where}")


def _to_float_array(value, name: str) -> np.ndarray:
    if isinstance(value, (str, bytes, Mapping)) or value is None or isinstance(value, (bool, np.bool_)):
        raise ScenarioError(f"{name} must be a number or a list of numbers, got {_kind(value)} {value!r}"[:300])
    _check_entries(value, name)
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise ScenarioError(f"{name} must be a rectangular array of numbers, got {value!r}"[:300]) from None
    if arr.dtype == object:
        raise ScenarioError(f"{name} must be a rectangular array of numbers (rows of equal length)")
    return arr


def as_matrix(value, name: str, shape: tuple[int | None, int | None], meaning: str = "") -> np.ndarray:
    """Return ``value`` as a finite float matrix of ``shape`` (``None`` = any).

    A 1-D list is accepted as a column when the expected shape has one column,
    and as a row when it has one row.
    """
    arr = _to_float_array(value, name)
    rows, cols = shape
    if arr.ndim == 1:
        if cols == 1 or (rows not in (None, 1) and arr.size == rows and cols is None):
            arr = arr.reshape(-1, 1)
        elif rows == 1:
            arr = arr.reshape(1, -1)
    elif arr.ndim == 0:
        arr = arr.reshape(1, 1)
    # A free dimension (None) is shown as the size found, so that a 2x3 C for a
    # 2-state plant reads "must be 2x2, got 2x3" rather than "must be ?x2".
    extra = f" ({meaning})" if meaning else ""
    if arr.ndim != 2:
        want = f"{'rows' if rows is None else rows} x {'columns' if cols is None else cols}"
        found = f"a vector of {arr.size} entries" if arr.ndim == 1 else f"an array of shape {_shape_str(arr.shape)}"
        raise ShapeError(f"{name} must be a matrix, a list of rows ({want}{extra}), got {found}")
    want = f"{arr.shape[0] if rows is None else rows}x{arr.shape[1] if cols is None else cols}"
    if (rows is not None and arr.shape[0] != rows) or (cols is not None and arr.shape[1] != cols):
        raise ShapeError(f"{name} must be {want}{extra}, got {_shape_str(arr.shape)}")
    if arr.size and not np.all(np.isfinite(arr)):
        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(arr))[0])
        raise ScenarioError(f"{name} must be finite, got {arr[bad]} at entry ({bad[0] + 1}, {bad[1] + 1})")
    check_magnitude(arr, name)
    return arr


def as_vector(value, name: str, size: int | None, meaning: str = "") -> np.ndarray:
    """Return ``value`` as a finite float vector of length ``size`` (``None`` = any)."""
    arr = _to_float_array(value, name)
    if arr.ndim == 2 and 1 in arr.shape:
        arr = arr.ravel()
    extra = f" ({meaning})" if meaning else ""
    if arr.ndim != 1 or (size is not None and arr.size != size):
        raise ShapeError(f"{name} must be a vector of length {size}{extra}, got shape {_shape_str(arr.shape)}")
    if not np.all(np.isfinite(arr)):
        raise ScenarioError(f"{name} must be finite, got {arr[~np.isfinite(arr)][0]}")
    check_magnitude(arr, name)
    return arr


def as_float(value, name: str, *, low=None, high=None, low_open=False, high_open=False) -> float:
    """A finite real number, optionally inside an interval, of magnitude 0 or
    between :data:`MIN_MAGNITUDE` and :data:`MAX_MAGNITUDE`."""
    if not _is_number(value):
        raise ScenarioError(f"{name} must be a number, got {value!r}"[:300])
    try:
        x = float(value)
    except OverflowError:
        raise ScenarioError(f"{name} must be a number of magnitude at most {MAX_MAGNITUDE:g}, got {value}"[:300]) from None
    lo_s = "(" if low_open else "["
    hi_s = ")" if high_open else "]"
    interval = f"{lo_s}{'-inf' if low is None else low}, {'inf' if high is None else high}{hi_s}"
    if not np.isfinite(x):
        raise ScenarioError(f"{name} must be finite, got {x}")
    if low is not None and (x < low or (low_open and x == low)):
        raise ScenarioError(f"{name} must be in {interval}, got {x:g}")
    if high is not None and (x > high or (high_open and x == high)):
        raise ScenarioError(f"{name} must be in {interval}, got {x:g}")
    check_magnitude(np.array(x), name)
    return x


def as_int(value, name: str, *, low: int | None = None, high: int | None = None) -> int:
    """An integer (not a bool), optionally within ``[low, high]``; raises :class:`ScenarioError` naming ``name``."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ScenarioError(f"{name} must be an integer, got {value!r}"[:300])
    if low is not None and value < low:
        raise ScenarioError(f"{name} must be an integer >= {low}, got {value}")
    if high is not None and value > high:
        raise ScenarioError(f"{name} must be an integer <= {high}, got {value}")
    return int(value)


def as_choice(value, name: str, choices: Iterable[str]) -> str:
    """``value`` if it is one of ``choices``; otherwise raise :class:`ScenarioError` with a did-you-mean hint."""
    choices = list(choices)
    if not isinstance(value, str) or value not in choices:
        hint = suggest(value, choices) if isinstance(value, str) else ""
        raise ScenarioError(f"{name} must be one of {', '.join(choices)}, got {value!r}{hint}")
    return value


def suggest(word: str, choices: Iterable[str]) -> str:
    """A "did you mean" hint naming the closest of ``choices`` to ``word``, or ``""`` if none is close."""
    close = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def check_keys(table: Mapping, allowed: Iterable[str], where: str) -> None:
    """Reject unknown keys with a did-you-mean suggestion."""
    allowed = list(allowed)
    for key in table:
        if key not in allowed:
            prefix = f"{where}." if where else ""
            raise ScenarioError(
                f"unknown key {prefix}{key}{suggest(key, allowed)}; expected one of {', '.join(allowed)}"
            )


def check_covariance(Q: np.ndarray, name: str, atol: float, sym_rtol: float) -> np.ndarray:
    """A symmetric positive semidefinite matrix (symmetrised exactly on return)."""
    scale = max(1.0, float(np.max(np.abs(Q)))) if Q.size else 1.0
    if not np.allclose(Q, Q.T, rtol=0.0, atol=sym_rtol * scale):
        i, j = np.unravel_index(np.argmax(np.abs(Q - Q.T)), Q.shape)
        raise ScenarioError(
            f"{name} must be symmetric positive semidefinite, got {name}[{i + 1},{j + 1}]={Q[i, j]:g} "
            f"but {name}[{j + 1},{i + 1}]={Q[j, i]:g}"
        )
    Q = 0.5 * (Q + Q.T)
    if Q.size:
        lam = float(np.linalg.eigvalsh(Q).min())
        if lam < -atol * scale:
            raise ScenarioError(f"{name} must be symmetric positive semidefinite, got smallest eigenvalue {lam:.3g}")
    return Q


#: The keys of a bounded set given as a table.
SET_KEYS = ("radius", "center", "generators")


def as_set(value, name: str, dim: int):
    """A bounded set in R^dim from a table: ``{radius = r}`` (a box, ``r`` a scalar
    or a vector, with an optional ``center``) or ``{center, generators}``."""

    if not isinstance(value, dict):
        raise ScenarioError(f"{name} must be a table {{radius = ...}} or {{center = ..., generators = ...}}, got {value!r}")
    check_keys(value, SET_KEYS, name)
    if "radius" in value:
        if "generators" in value:
            raise ScenarioError(f"{name} must give either radius or generators, got both")
        r = value["radius"]
        r = np.full(dim, as_float(r, f"{name}.radius")) if np.isscalar(r) else as_vector(r, f"{name}.radius", dim)
        if np.any(r < 0):
            raise ScenarioError(f"{name}.radius must be >= 0, got {r[r < 0][0]:g}")
        c = as_vector(value.get("center", np.zeros(dim)), f"{name}.center", dim)
        return Zonotope(c, np.diag(r))
    if "generators" not in value:
        raise ScenarioError(f"{name} must give radius or generators, got neither")
    H = as_matrix(value["generators"], f"{name}.generators", (dim, None), f"{dim} x number of generators")
    c = as_vector(value.get("center", np.zeros(dim)), f"{name}.center", dim)
    return Zonotope(c, H)
