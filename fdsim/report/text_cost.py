"""Two text costs that matplotlib pays again for every figure, paid once.

:func:`fdsim.report.figure_files.save_figure` lays a figure out and writes it as PNG
and PDF.  Much of that time goes on text, in two places, and :func:`lean_text`
removes the part of each that repeats from figure to figure
(``python benchmarks/bench_figures.py --compare`` measures it):

* **Mathtext parses.**  Matplotlib caches a parsed expression (``$f_{1}$``,
  ``$\\mathdefault{10^{-2}}$``) per parser, in one cache of 50 entries, and
  every renderer has a parser of its own.  So each figure, and each format of
  it, parses its labels again, and a figure with more than 50 distinct
  expressions evicts its own.  Inside :func:`lean_text` a parse is cached per
  output type (vector or raster) instead, keyed by everything it depends on:
  the expression, the resolution, the font properties, the antialiasing and
  hinting flags and the ``mathtext.*`` settings.  A result comes from the same
  parser code on the same inputs, so the bytes written are the same.
* **Font subsets.**  A PDF with ``pdf.fonttype = 42`` embeds, for each font, a
  subset of its TrueType file, cut by fontTools.  fontTools also subsets the
  OpenType layout tables (GSUB, GPOS, GDEF), and first decompiles them.  Those
  tables drive text shaping, which matplotlib has already done when it places
  each glyph, and a PDF viewer draws an embedded TrueType font's glyphs from its
  ``glyf`` table by glyph index.  Inside
  :func:`lean_text` they are dropped from the subsets.  The PDF's bytes then
  differ; every glyph's outline and advance are those of the full subset, and
  a page renders to the same pixels (``tests/unit/test_text_cost.py``).

Both rely on matplotlib and fontTools internals (``MathTextParser._parse_cached``
and ``fontTools.subset.Options._drop_tables_default``).  When either is not as
expected, its half of :func:`lean_text` does nothing, and the figures are
written as matplotlib writes them.  Both are undone when the outermost context
ends, so a user's own figures drawn afterwards are matplotlib's own.
"""
from __future__ import annotations

import functools
import threading
from contextlib import contextmanager

import matplotlib as mpl
from matplotlib import mathtext

__all__ = ["lean_text", "active", "LAYOUT_TABLES", "PARSE_CACHE_SIZE"]

#: The OpenType layout tables left out of embedded font subsets.
LAYOUT_TABLES = ("GSUB", "GPOS", "GDEF")
#: Parsed expressions kept, per process (the 14 figures of the manipulator parse 204).
PARSE_CACHE_SIZE = 2048

_LOCK = threading.RLock()
_depth = 0
_saved: dict = {}
# Matplotlib's own cached parse (a functools.lru_cache around the parser's method).
_ORIGINAL_PARSE = getattr(mathtext.MathTextParser, "_parse_cached", None)
_PARSE = getattr(_ORIGINAL_PARSE, "__wrapped__", None)
_MATHTEXT_KEYS = tuple(sorted(k for k in mpl.rcParams if k.startswith("mathtext.")))
# One parser per output type ("vector", "raster"): the parse code reads only its
# output type and the class-wide grammar from it.
_PARSERS: dict = {}


@functools.lru_cache(PARSE_CACHE_SIZE)
def _shared_parse(output_type, s, dpi, prop, antialiased, load_glyph_flags, settings):
    return _PARSE(_PARSERS[output_type], s, dpi, prop, antialiased, load_glyph_flags)


def _parse_cached(self, s, dpi, prop, antialiased, load_glyph_flags):
    output_type = getattr(self, "_output_type", None)
    if output_type is None:                          # pragma: no cover - another matplotlib
        return _ORIGINAL_PARSE(self, s, dpi, prop, antialiased, load_glyph_flags)
    _PARSERS.setdefault(output_type, self)
    settings = tuple(mpl.rcParams[k] for k in _MATHTEXT_KEYS)
    return _shared_parse(output_type, s, dpi, prop, antialiased, load_glyph_flags, settings)


def _subset_options():
    """fontTools' subset options class, if it keeps its default dropped tables as expected."""
    try:
        from fontTools import subset  # deferred: fontTools, PDF fonts only
    except ImportError:                              # pragma: no cover - matplotlib requires it
        return None
    options = getattr(subset, "Options", None)
    return options if isinstance(getattr(options, "_drop_tables_default", None), list) else None


def active() -> dict[str, bool]:
    """Which halves :func:`lean_text` applies with the installed libraries."""
    return {"mathtext_cache": _PARSE is not None, "lean_font_subsets": _subset_options() is not None}


@contextmanager
def lean_text():
    """Within the context, mathtext parses are shared between figures and the
    PDF font subsets leave out the layout tables (see the module docstring).
    Re-entrant, and safe to enter from several threads; while any context is
    open the change applies to the whole process, and everything is restored
    when the outermost one ends."""
    global _depth
    with _LOCK:
        if _depth == 0:
            if _PARSE is not None:
                _saved["parse"] = mathtext.MathTextParser._parse_cached
                mathtext.MathTextParser._parse_cached = _parse_cached
            options = _subset_options()
            if options is not None:
                _saved["drop"] = (options, options._drop_tables_default)
                options._drop_tables_default = [*options._drop_tables_default,
                                                *(t for t in LAYOUT_TABLES if t not in options._drop_tables_default)]
        _depth += 1
    try:
        yield
    finally:
        with _LOCK:
            _depth -= 1
            if _depth == 0:
                if "parse" in _saved:
                    mathtext.MathTextParser._parse_cached = _saved.pop("parse")
                if "drop" in _saved:
                    options, default = _saved.pop("drop")
                    options._drop_tables_default = default
