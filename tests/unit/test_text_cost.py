"""fdsim.report.text_cost: the shared mathtext parses give the same bytes, and the
lean font subsets draw the same glyphs, to the same pixels, as matplotlib's own."""
from __future__ import annotations

import contextlib
import io
import re
import zlib

import numpy as np
import pytest
from fontTools.ttLib import TTFont
from matplotlib import mathtext, rc_context
from matplotlib.figure import Figure

from fdsim.report import figures as pl
from fdsim.report import figure_files, text_cost


def _figure(label: str = r"$f_{1}$") -> Figure:
    """A small figure with plain text, mathtext labels and a log axis (mathtext ticks)."""
    fig = Figure(figsize=(3.5, 2.2), layout="constrained")
    ax = fig.add_subplot()
    x = np.logspace(-3, 1, 30)
    ax.loglog(x, x ** 0.5, label=label)
    ax.set_xlabel(r"fault magnitude $f\,/\,f^*_{\mathrm{hybrid}}$ [a.u.]")
    ax.set_ylabel(r"$r_{1}$ [rad]")
    ax.legend()
    return fig


def _write(tmp_path, name: str, lean: bool, label: str = r"$f_{1}$", monkeypatch=None) -> dict[str, bytes]:
    monkeypatch.setattr(figure_files, "lean_text", text_cost.lean_text if lean else contextlib.nullcontext)
    paths = pl.save_figure(_figure(label), tmp_path, name)
    return {p.suffix: p.read_bytes() for p in paths}


def _pixels(pdf: bytes) -> np.ndarray:
    pdfium = pytest.importorskip("pypdfium2")          # in the test extra
    return pdfium.PdfDocument(pdf)[0].render(scale=3).to_numpy()


def _fonts(pdf: bytes) -> list[TTFont]:
    """The TrueType programs embedded in ``pdf`` (its FontFile2 streams, deflated)."""
    out = []
    for m in re.finditer(rb"stream\r?\n(.*?)\r?\nendstream", pdf, re.S):
        try:
            data = zlib.decompress(m.group(1))
        except zlib.error:
            continue
        if data[:4] in (b"\x00\x01\x00\x00", b"true"):
            out.append(TTFont(io.BytesIO(data)))
    return out


def test_the_installed_libraries_take_both_halves():
    assert text_cost.active() == {"mathtext_cache": True, "lean_font_subsets": True}


def test_png_is_the_same_bytes_and_pdf_the_same_pixels(tmp_path, monkeypatch):
    own = _write(tmp_path / "own", "f", False, monkeypatch=monkeypatch)
    lean = _write(tmp_path / "lean", "f", True, monkeypatch=monkeypatch)
    assert lean[".png"] == own[".png"]
    assert lean[".pdf"] != own[".pdf"] and len(lean[".pdf"]) < len(own[".pdf"])
    a, b = _pixels(own[".pdf"]), _pixels(lean[".pdf"])
    assert (a < 128).mean() > 0.005                   # there is text and ink on the page
    assert np.array_equal(a, b)
    # Negative control: one character changed in a label is seen by the comparison.
    other = _write(tmp_path / "other", "f", True, label=r"$f_{2}$", monkeypatch=monkeypatch)
    assert not np.array_equal(a, _pixels(other[".pdf"]))


def test_lean_subsets_keep_every_glyph_outline_and_advance(tmp_path, monkeypatch):
    own = _fonts(_write(tmp_path / "own", "f", False, monkeypatch=monkeypatch)[".pdf"])
    lean = _fonts(_write(tmp_path / "lean", "f", True, monkeypatch=monkeypatch)[".pdf"])
    assert len(own) == len(lean) >= 2                 # DejaVu Sans and its oblique (the math italics)
    assert sum(len(f.getGlyphOrder()) for f in lean) > 30
    for full, cut in zip(own, lean):
        assert all(t in full for t in text_cost.LAYOUT_TABLES)
        assert not any(t in cut for t in text_cost.LAYOUT_TABLES)
        names = cut.getGlyphOrder()
        assert "f" in names and set(names) <= set(full.getGlyphOrder())
        for g in names:
            assert cut["hmtx"][g] == full["hmtx"][g]
            a, b = cut["glyf"][g], full["glyf"][g]
            assert a.getCoordinates(cut["glyf"])[0] == b.getCoordinates(full["glyf"])[0]


def test_a_parse_is_shared_between_figures_and_keyed_by_the_mathtext_settings():
    text_cost._shared_parse.cache_clear()
    with text_cost.lean_text():
        p1, p2 = mathtext.MathTextParser("path"), mathtext.MathTextParser("path")
        first = p1.parse(r"$x_{1}$", 72)
        assert p2.parse(r"$x_{1}$", 72) is first       # another parser, the cached parse
        assert text_cost._shared_parse.cache_info().hits == 1
        with rc_context({"mathtext.default": "regular"}):
            upright = p2.parse(r"$x_{1}$", 72)
        assert upright is not first
    # Matplotlib's own parse under each setting gives the same glyphs.
    with rc_context({"mathtext.default": "regular"}):
        own = mathtext.MathTextParser("path").parse(r"$x_{1}$", 72)
    assert [g[1:] for g in own.glyphs] == [g[1:] for g in upright.glyphs]
    assert [g[1:] for g in own.glyphs] != [g[1:] for g in first.glyphs]


def test_everything_is_restored_when_the_outermost_context_ends():
    from fontTools import subset

    parse, drop = mathtext.MathTextParser._parse_cached, list(subset.Options._drop_tables_default)
    assert "GSUB" not in drop
    with pytest.raises(RuntimeError):
        with text_cost.lean_text():
            with text_cost.lean_text():
                pass
            assert mathtext.MathTextParser._parse_cached is not parse      # still inside the outer one
            assert "GSUB" in subset.Options()._drop_tables_default
            raise RuntimeError("leave on an error")
    assert mathtext.MathTextParser._parse_cached is parse
    assert subset.Options._drop_tables_default == drop
