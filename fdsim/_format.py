"""Formatting of numbers for tables and JSON, shared by every output."""
from __future__ import annotations

import math

import numpy as np


def number(x, digits: int = 4) -> str:
    """A number for a table: ``-`` for missing or NaN, ``inf``, yes/no for
    booleans, otherwise ``digits`` significant digits (scientific below 1e-3)."""
    if x is None:
        return "-"
    if isinstance(x, (bool, np.bool_)):
        return "yes" if x else "no"
    try:
        v = float(x)
    except (TypeError, ValueError):
        return str(x)
    if math.isnan(v):
        return "-"
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    if v != 0 and abs(v) < 1e-3:
        return f"{v:.{max(digits - 1, 1)}e}"
    return f"{v:.{digits}g}"


def json_value(v):
    """A value for strict JSON: numpy scalars become Python ones, NaN and
    infinities become ``None``."""
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def format_table(rows: list[dict], columns: list[str]) -> str:
    """A plain-text table of ``rows`` (dicts) in ``columns``, right-aligned."""
    cells = [[number(r.get(c)) if not isinstance(r.get(c), str) else r.get(c) for c in columns] for r in rows]
    widths = [max(len(c), *(len(row[j]) for row in cells)) if cells else len(c) for j, c in enumerate(columns)]
    line = "  ".join(c.rjust(w) for c, w in zip(columns, widths))
    out = [line, "  ".join("-" * w for w in widths)]
    out += ["  ".join(v.rjust(w) for v, w in zip(row, widths)) for row in cells]
    return "\n".join(out)


def percent(level: float) -> str:
    """A confidence level as a percentage with the digits it needs: ``0.99`` -> ``"99%"``,
    ``0.99875`` -> ``"99.875%"``.

    Examples
    --------
    >>> percent(0.99), percent(0.99875), percent(0.95)
    ('99%', '99.875%', '95%')
    """
    return f"{100.0 * level:.4f}".rstrip("0").rstrip(".") + "%"
