"""``fdsim mdf --delays D``: the MDF within d = 1..D steps of the onset
(fdsim.analysis.transient), written as ``mdf_delay.csv`` with its figure."""
from __future__ import annotations

import math
from pathlib import Path

from fdsim.errors import ScenarioError
from fdsim.io import write_csv


def parse_delays(text) -> int:
    try:
        v = int(text)
    except (TypeError, ValueError):
        raise ScenarioError(f"--delays must be an integer, got {text!r}") from None
    if v < 1:
        raise ScenarioError(f"--delays must be >= 1, got {v}")
    return v


def write_delay_mdf(sc, analysis, out: Path, delays: int, figure: bool = True):
    """Write ``out/mdf_delay.csv`` (and ``mdf_delay.png``/``.pdf``); returns the table."""
    from fdsim.analysis.transient import scenario_delay_mdf

    table = scenario_delay_mdf(sc, analysis, delays)
    frame = table.to_frame()
    write_csv(Path(out) / "mdf_delay.csv", frame)
    if figure:
        from fdsim.report.figures import save_figure
        from fdsim.report.transient_figures import figure_delay_mdf

        save_figure(figure_delay_mdf(frame, f"{sc.name}: MDF within d steps of the onset"), out, "mdf_delay")
    return table


def delay_rows(table) -> tuple[list[dict], list[str]]:
    """Rows for the terminal: MDF_d at d = 1, 5, 20 and D (those <= D), and the steady MDF."""
    picks = sorted({d for d in (1, 5, 20, table.delays) if d <= table.delays})
    rows = [{"fault": lab, **{f"d={d}": float(table.mdf(lab)[d - 1]) for d in picks}, "steady": table.steady[lab]}
            for lab in table.records]
    return rows, ["fault", *(f"d={d}" for d in picks), "steady"]


def delay_json(table) -> dict:
    fin = lambda v: float(v) if math.isfinite(v) else None  # noqa: E731
    return {"sets": table.sets, "onset": table.onset, "delays": table.delays,
            "faults": {lab: {"mdf_d": [fin(v) for v in table.mdf(lab)], "steady": fin(table.steady[lab])}
                       for lab in table.records}}
