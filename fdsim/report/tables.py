"""Result tables as files: ``mdf.csv`` and ``isolability.csv`` (the tables of ``fdsim mdf``).

The columns are described in ``docs/outputs.md``.
"""
from __future__ import annotations

import math
from pathlib import Path

import pandas as pd

from fdsim.study.io import write_csv

__all__ = ["mdf_rows", "mdf_frame", "write_mdf", "write_isolability"]


def mdf_rows(scenario, analysis) -> list[dict]:
    """One record per fault: the MDF by both methods, the direction, the facet
    hit, the faulty set's centre and the published value when there is one."""
    rows = []
    for f in analysis.faults:
        ref = scenario.reference_mdf.get(f.label)
        rows.append({
            "fault": f.label, "kind": f.kind, "index": f.index,
            "mdf": f.mdf, "method": f.method,
            "mdf_facets": f.mdf_facets, "mdf_lp": f.mdf_lp, "rel_diff": f.agreement,
            "lambda": [float(v) for v in f.direction],
            "facet_normal": None if f.facet_normal is None else [float(v) for v in f.facet_normal],
            "facet_offset": f.facet_offset,
            "faulty_set_center": None if f.faulty_set is None else [float(v) for v in f.faulty_set.center],
            "reference": ref,
            "ratio": (f.mdf / ref) if (ref and math.isfinite(f.mdf)) else None,
        })
    return rows


def mdf_frame(rows: list[dict]) -> pd.DataFrame:
    """The rows of :func:`mdf_rows` as the frame of ``mdf.csv`` (vectors spread
    over numbered columns ``lambda_1``, ``lambda_2``, ...)."""
    vectors = ("lambda", "facet_normal", "faulty_set_center")
    return pd.DataFrame([{**{k: v for k, v in r.items() if k not in vectors},
                          **{f"{name}_{j + 1}": v for name in vectors for j, v in enumerate(r[name] or [])}}
                         for r in rows])


def write_mdf(scenario, analysis, out: Path) -> list[dict]:
    """Write ``out/mdf.csv``, the table of ``fdsim mdf``; returns its rows."""
    rows = mdf_rows(scenario, analysis)
    write_csv(Path(out) / "mdf.csv", mdf_frame(rows))
    return rows




def write_isolability(iso, out: Path) -> pd.DataFrame:
    """Write ``out/isolability.csv``, the isolability matrix of ``fdsim mdf``
    (:meth:`fdsim.analysis.isolability.Isolability.to_frame`, plus each fault's
    isolation magnitude); returns the frame."""
    frame = iso.to_frame()
    frame["isolation_magnitude"] = [iso.isolation_magnitude(f) for f in frame["fault"]]
    frame["isolation_magnitude_mdf"] = frame["isolation_magnitude"] / frame["fault"].map(iso.mdf)
    write_csv(Path(out) / "isolability.csv", frame)
    return frame
