"""Model mismatch: what the simulator draws when it differs from what the analysis assumes.

A robustness study asks what happens when the real noise is not the noise the
detector was designed for ("the sensor noise is twice what the design assumed").
A :class:`Truth` holds the model the simulator draws from; the sets ``R``, the
faulty sets and every MDF stay those of the nominal model.  It is given by the
optional ``[truth]`` table of a scenario and by ``fdsim run --truth KEY=VALUE``.

Keys (each optional; a key and its ``_scale`` form exclude each other):

``Q_w``, ``Q_v``
    replacement covariance (``n x n``, symmetric positive semidefinite);
``Q_w_scale``, ``Q_v_scale``
    factor ``c >= 0`` on the covariance (variance ``x c``, standard deviation ``x sqrt(c)``);
``w_mean``, ``v_mean``
    replacement mean;
``w_mean_scale``, ``v_mean_scale``
    factor on a non-zero nominal mean;
``W_z``, ``V_z``
    replacement set, ``{radius = r}`` or ``{center = ..., generators = ...}`` as in ``[bounded]``;
``W_z_scale``, ``V_z_scale``
    factor ``c >= 0`` on the generators about the centre (radius ``x c``).

The dynamics (``A``, ``B``, ``C``, ``L``, ``E_z``, ``F_z``, ``E_g``, ``F_g``) are
never changed: the mismatch is in the uncertainty only.
"""
from __future__ import annotations

import tomllib
from dataclasses import dataclass, replace

import numpy as np

from fdsim import tolerances as tol
from fdsim.errors import ScenarioError
from fdsim.model.checks import as_float, as_matrix, as_set, as_vector, check_covariance, check_keys, suggest
from fdsim.sets.zonotope import Zonotope

#: The uncertainty parameters a truth may change, with the dimension they live in.
TRUTH_PARAMETERS = ("Q_w", "Q_v", "w_mean", "v_mean", "W_z", "V_z")
SCALE = "_scale"
TRUTH_KEYS = tuple(k for p in TRUTH_PARAMETERS for k in (p, p + SCALE))


@dataclass(frozen=True, eq=False)
class Truth:
    """A validated mismatch: the ``entries`` as given (key, value) and the
    ``model`` the simulator draws from (the nominal one with those changes).

    Made by :func:`truth_from_table` from the keys of ``[truth]`` / ``--truth``;
    :func:`fdsim.validate` also takes those keys as a dict.

    Examples
    --------
    >>> import fdsim
    >>> s = fdsim.load_scenario("vehicle").system
    >>> t = truth_from_table({"Q_v_scale": 16}, s)
    >>> t.describe(), float(t.model.Q_v[0, 0] / s.Q_v[0, 0])
    ('Q_v x16', 16.0)
    """

    entries: tuple[tuple[str, object], ...]
    model: object

    def describe(self) -> str:
        """One line, e.g. ``"Q_v x4, V_z = {radius = 0.02}"``."""
        parts = []
        for k, v in self.entries:
            if k.endswith(SCALE):
                parts.append(f"{k[:-len(SCALE)]} x{v:g}")
            else:
                parts.append(f"{k} = {_toml(v)}")
        return ", ".join(parts)

    def to_dict(self) -> dict:
        """The entries as a JSON-ready dict."""
        return {k: v for k, v in self.entries}


def _toml(v) -> str:
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml(x)}" for k, x in v.items()) + "}"
    if isinstance(v, list):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    return f"{v:g}" if isinstance(v, float) else str(v)


def _plain(v):
    """A TOML value as plain Python (lists of floats), for the summary."""
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, bool):
        return v
    if isinstance(v, (int, float)):
        return float(v)
    return v


def truth_from_table(table, nominal, where: str = "truth") -> Truth | None:
    """Validate a ``[truth]`` table against the nominal model; ``None`` when empty.

    Errors name the key (``truth.Q_v``), what was expected and what was found.
    """
    if table is None:
        return None
    if not isinstance(table, dict):
        raise ScenarioError(f"{where} must be a table, got {type(table).__name__}")
    check_keys(table, TRUTH_KEYS, where)
    if not table:
        return None
    m = nominal
    changes: dict = {}
    entries = []
    for p in TRUTH_PARAMETERS:
        if p in table and p + SCALE in table:
            raise ScenarioError(f"{where} must give either {p} or {p}{SCALE}, got both")
    for key, value in table.items():
        p = key[:-len(SCALE)] if key.endswith(SCALE) else key
        name = f"{where}.{key}"
        cur = getattr(m, p)
        if key.endswith(SCALE):
            c = as_float(value, name)
            if c < 0:
                raise ScenarioError(f"{name} must be a factor >= 0, got {value!r}")
            if p in ("w_mean", "v_mean") and not np.any(cur):
                raise ScenarioError(f"{name} changes nothing: the nominal gaussian.{p} is zero; give {where}.{p} "
                                    f"instead")
            if p in ("W_z", "V_z"):
                new = Zonotope(cur.center, c * cur.generators)
            else:
                new = c * cur
            entries.append((key, c))
        else:
            if p in ("Q_w", "Q_v"):
                n = cur.shape[0]
                Q = as_matrix(value, name, (n, n), f"n x n, n = {n} as gaussian.{p}")
                new = check_covariance(Q, name, tol.COV_PSD_ATOL, tol.COV_SYM_RTOL)
            elif p in ("w_mean", "v_mean"):
                new = as_vector(value, name, cur.size)
            else:
                new = as_set(value, name, cur.dim)   # in the space of the nominal set
            entries.append((key, _plain(value)))
        if isinstance(new, np.ndarray):
            new = np.array(new, dtype=float)
            new.setflags(write=False)
        changes[p] = new
    return Truth(tuple(entries), replace(m, **changes))


def parse_truth_option(text: str, option: str = "--truth") -> tuple[str, object]:
    """``KEY=VALUE`` with ``VALUE`` a TOML value: ``Q_v_scale=4``, ``v_mean=[0.1, 0]``,
    ``V_z={radius = 0.02}``.  Returns ``(key, value)``."""
    key, eq, value = str(text).partition("=")
    key = key.strip()
    if not eq or not key or not value.strip():
        raise ScenarioError(f"{option} must be KEY=VALUE (e.g. Q_v_scale=4), got {text!r}")
    if key not in TRUTH_KEYS:
        raise ScenarioError(f"{option} key must be one of {', '.join(TRUTH_KEYS)}, got {key!r}{suggest(key, TRUTH_KEYS)}")
    try:
        parsed = tomllib.loads(f"v = {value.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        raise ScenarioError(f"{option} {key}: VALUE must be a number, an array or an inline table in TOML syntax, "
                            f"got {value.strip()!r}") from None
    return key, parsed


def merge_truth(base: Truth | None, options, nominal) -> Truth | None:
    """The scenario's truth with the ``--truth`` options on top: an option for a
    parameter replaces both forms of that parameter from the file."""
    if not options:
        return base
    table = dict(base.entries) if base is not None else {}
    for text in options:
        key, value = parse_truth_option(text)
        p = key[:-len(SCALE)] if key.endswith(SCALE) else key
        table.pop(p, None)
        table.pop(p + SCALE, None)
        table[key] = value
    return truth_from_table(table, nominal, where="--truth")
