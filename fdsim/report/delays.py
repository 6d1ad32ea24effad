"""The MDF within d = 1..D steps of the onset (:mod:`fdsim.analysis.transient`)
as result files: ``mdf_delay.csv`` with its figure (``fdsim mdf --delays D``
and ``fdsim reproduce``)."""
from __future__ import annotations

import math
from pathlib import Path

from fdsim.analysis.transient import scenario_delay_mdf
from fdsim.errors import ScenarioError
from fdsim.study.io import write_csv


def parse_delays(text) -> int:
    """Parse the ``--delays`` option as an integer >= 1, else raise ``ScenarioError``."""
    try:
        v = int(text)
    except (TypeError, ValueError):
        raise ScenarioError(f"--delays must be an integer, got {text!r}") from None
    if v < 1:
        raise ScenarioError(f"--delays must be >= 1, got {v}")
    return v


def write_delay_mdf(sc, analysis, out: Path, delays: int, figure: bool = True, figure_dir: Path | None = None,
                    writer=None, width: str = "double"):
    """Write ``out/mdf_delay.csv`` (and ``mdf_delay.png``/``.pdf``/``.txt`` in
    ``figure_dir``, default ``out``, ``width`` wide, by ``writer`` if given: a
    :class:`fdsim.report.figures.FigureWriter`); returns the table."""

    table = scenario_delay_mdf(sc, analysis, delays)
    frame = table.to_frame()
    write_csv(Path(out) / "mdf_delay.csv", frame)
    if figure:
        from fdsim.report.figures import save_figure  # deferred: matplotlib, only when the figure is drawn
        from fdsim.report.transient_figures import caption_delay_mdf, figure_delay_mdf  # deferred: as above

        fdir = Path(out) if figure_dir is None else Path(figure_dir)
        fdir.mkdir(parents=True, exist_ok=True)
        fig = figure_delay_mdf(frame, fault_units=getattr(sc, "fault_units", None) or {}, width=width)
        save = writer.save if writer is not None else save_figure
        save(fig, fdir, "mdf_delay", caption=caption_delay_mdf(frame, sc.name))
    return table


def delay_rows(table) -> tuple[list[dict], list[str]]:
    """Rows for the terminal: MDF_d at d = 1, 5, 20 and D (those <= D), and the steady MDF."""
    picks = sorted({d for d in (1, 5, 20, table.delays) if d <= table.delays})
    rows = [{"fault": lab, **{f"d={d}": float(table.mdf(lab)[d - 1]) for d in picks}, "steady": table.steady[lab]}
            for lab in table.records]
    return rows, ["fault", *(f"d={d}" for d in picks), "steady"]


def delay_json(table) -> dict:
    """The delay-MDF table as a JSON-ready dict (non-finite values as ``None``)."""
    fin = lambda v: float(v) if math.isfinite(v) else None  # noqa: E731
    return {"sets": table.sets, "onset": table.onset, "delays": table.delays,
            "faults": {lab: {"mdf_d": [fin(v) for v in table.mdf(lab)], "steady": fin(table.steady[lab])}
                       for lab in table.records}}


def delay_note(table, name: str) -> str:
    """One sentence for the report (links relative to the report, which sits
    beside the scenario folder ``name``): where MDF_D stands against the steady MDF."""
    D = table.delays
    parts = []
    for lab in table.records:
        v, st = float(table.mdf(lab)[D - 1]), table.steady[lab]
        parts.append(f"{lab} {v:.4g}" + (f" ({v / st:.3f} x steady)" if math.isfinite(v) and st > 0 else ""))
    return (f"MDF within d = 1..{D} steps of the onset ({table.sets} sets): [mdf_delay.csv]({name}/mdf_delay.csv), "
            f"figure [png]({name}/figures/mdf_delay.png), [pdf]({name}/figures/mdf_delay.pdf), "
            f"[caption]({name}/figures/mdf_delay.txt); at d = {D}: "
            + ", ".join(parts) + ".")
