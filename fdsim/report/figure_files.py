"""Writing figures: the style, :func:`save_figure` and :class:`FigureWriter`.

This module is all that a figure worker imports (matplotlib, not pandas, scipy
or the figure code): a figure reaches its worker pickled, as matplotlib objects
alone.  :mod:`fdsim.report.figures` draws the figures and re-exports what is
defined here.
"""
from __future__ import annotations

import io
from pathlib import Path

from matplotlib import rc_context
from matplotlib.figure import Figure

from fdsim.errors import FdsimError
from fdsim.report.text_cost import lean_text
from fdsim.study.io import atomic_write_bytes

__all__ = ["DPI", "STYLE", "save_figure", "FigureWriter"]

#: Resolution of the PNG files, dots per inch.
DPI = 300
#: The rcParams of every figure (print-size fonts, embedded TrueType fonts in PDF).
STYLE = {
    "font.size": 8, "axes.titlesize": 8, "axes.labelsize": 8, "legend.fontsize": 7.5,
    "xtick.labelsize": 7, "ytick.labelsize": 7, "figure.titlesize": 8.5,
    "axes.linewidth": 0.6, "lines.linewidth": 1.2, "grid.linewidth": 0.4, "grid.alpha": 0.35,
    "savefig.dpi": DPI, "pdf.fonttype": 42, "ps.fonttype": 42, "mathtext.fontset": "dejavusans",
    "legend.frameon": False,
}


#: Undated files, so that the same results give the same bytes.
_METADATA = {"png": {"Software": None}, "pdf": {"CreationDate": None, "Producer": None}}


def _figure_paths(out_dir, name: str, formats) -> list[Path]:
    out_dir = Path(out_dir)
    if not isinstance(name, str) or not name or name in (".", "..") or Path(name).name != name or "\\" in name:
        raise FdsimError(f"name must be a plain file name inside {out_dir}, got {name!r}")
    return [out_dir / f"{name}.{fmt}" for fmt in formats]


def _write_caption(out_dir: Path, name: str, caption: str) -> Path:
    """``out_dir/name.txt``: the caption, one paragraph ending in a newline, atomically."""
    path = out_dir / f"{name}.txt"
    atomic_write_bytes(path, (" ".join(str(caption).split()) + "\n").encode("utf-8"))
    return path


def save_figure(fig: Figure, out_dir, name: str, formats=("png", "pdf"), caption: str | None = None) -> list[Path]:
    """Write ``fig`` as ``out_dir/name.png`` (300 dpi) and ``.pdf``, each atomically,
    and with ``caption`` its caption as ``name.txt`` (the figure itself carries
    no title or caption sentence); ``name`` is a plain file name (one that would
    leave ``out_dir`` is refused).  Returns the image paths, then the caption's."""
    out_dir = Path(out_dir)
    _figure_paths(out_dir, name, formats)
    paths = []
    with rc_context(STYLE), lean_text():
        # Lay the figure out once, at the output resolution, and keep that layout
        # for every format (constrained layout would otherwise run per format).
        # The layout engine alone: a whole draw without rendering would lay the
        # artists out once more for nothing (the bytes are the same).
        fig.set_dpi(DPI)
        engine = fig.get_layout_engine()
        if engine is not None:
            engine.execute(fig)
        # No layout engine at all (not "none", which leaves a placeholder engine
        # that makes every savefig draw the figure once more before it prints).
        with rc_context({"figure.autolayout": False, "figure.constrained_layout.use": False}):
            fig.set_layout_engine(None)
        for fmt in formats:
            buf = io.BytesIO()
            fig.savefig(buf, format=fmt, dpi=DPI, metadata=_METADATA.get(fmt))
            path = out_dir / f"{name}.{fmt}"
            atomic_write_bytes(path, buf.getvalue())
            paths.append(path)
    if caption is not None:
        paths.append(_write_caption(out_dir, name, caption))
    return paths


def _render_pickled(data: bytes, out_dir: str, name: str, formats) -> list[str]:
    """In a worker process: unpickle a figure and write it by :func:`save_figure`."""
    import pickle  # deferred: only the figure workers unpickle

    return [str(p) for p in save_figure(pickle.loads(data), out_dir, name, formats)]


def _ignore_interrupts() -> None:
    # A Ctrl-C reaches the whole process group: the parent alone handles it (it
    # cancels the figures not started and discards its staged results).
    import signal  # deferred: the figure workers' initialiser

    signal.signal(signal.SIGINT, signal.SIG_IGN)


class FigureWriter:
    """Writes figures by :func:`save_figure`: in this process (``jobs = 1``), or
    on ``jobs`` worker processes, which lay out and render while the caller goes
    on (the next figure, the next scenario's simulation).

    A figure travels to its worker pickled, so the bytes written are those
    :func:`save_figure` writes here (a test holds them equal).  Use it as a
    context manager: leaving it waits for every figure and raises the first
    error; leaving it on an exception cancels the figures not yet started.
    """

    #: What a worker runs, named by its module: the worker imports this module alone.
    _TASK = staticmethod(_render_pickled)

    def __init__(self, jobs: int = 1):
        self.jobs = max(1, int(jobs))
        self._pool = None
        self._pending: list = []

    def save(self, fig: Figure, out_dir, name: str, formats=("png", "pdf"), caption: str | None = None) -> list[Path]:
        """Write ``fig`` (now, or on a worker) and its ``caption`` (``name.txt``, here);
        returns the paths it will have written, as :func:`save_figure`."""
        paths = _figure_paths(out_dir, name, formats)
        if self.jobs == 1:
            return save_figure(fig, out_dir, name, formats, caption)
        if caption is not None:
            paths.append(_write_caption(Path(out_dir), name, caption))
        import pickle  # deferred: figures go to their workers pickled

        if self._pool is None:
            import multiprocessing  # deferred: worker processes only with jobs > 1
            from concurrent.futures import ProcessPoolExecutor  # deferred: as above

            self._pool = ProcessPoolExecutor(self.jobs, mp_context=multiprocessing.get_context("spawn"),
                                             initializer=_ignore_interrupts)
        data = pickle.dumps(fig, protocol=pickle.HIGHEST_PROTOCOL)
        self._pending.append(self._pool.submit(self._TASK, data, str(out_dir), name, tuple(formats)))
        return paths

    def wait(self) -> None:
        """Block until every figure submitted is written; raises the first worker's error."""
        pending, self._pending = self._pending, []
        for fut in pending:
            fut.result()

    def close(self, cancel: bool = False) -> None:
        """Wait for the figures (or, with ``cancel``, drop those not started) and stop the workers."""
        try:
            if not cancel:
                self.wait()
        finally:
            if self._pool is not None:
                self._pool.shutdown(wait=True, cancel_futures=True)
                self._pool = None
            self._pending = []

    def __enter__(self) -> "FigureWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(cancel=exc_type is not None)
