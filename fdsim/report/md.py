"""Markdown cells and tables of ``REPORT.md``, shared by its sections."""
from __future__ import annotations

from fdsim._format import number


def num(x, digits: int = 4) -> str:
    """A number for a table (see :func:`fdsim._format.number`)."""
    return number(x, digits)


def interval(lo, hi, digits: int = 3) -> str:
    """``[lo, hi]`` with each end formatted by :func:`num`."""
    return f"[{num(lo, digits)}, {num(hi, digits)}]"


def md_table(rows: list[dict], columns: list[tuple[str, str]]) -> str:
    """A Markdown table; ``columns`` are ``(key, header)`` pairs and cells are
    already strings (or are formatted with :func:`num`)."""
    head = "| " + " | ".join(h for _, h in columns) + " |"
    sep = "|" + "|".join("---" for _ in columns) + "|"
    body = ["| " + " | ".join(str(r.get(k, "-")) if isinstance(r.get(k), str) else num(r.get(k))
                              for k, _ in columns) + " |" for r in rows]
    return "\n".join([head, sep, *body])
