"""Result tables as files: ``mdf.csv`` and ``isolability.csv`` (the tables of ``fdsim mdf``).

The columns are described in ``docs/outputs.md``.
"""
from __future__ import annotations

import math
from pathlib import Path

from fdsim.study.io import atomic_write_text, records_csv

__all__ = ["mdf_rows", "mdf_records", "mdf_frame", "write_mdf", "write_isolability"]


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


def mdf_records(rows: list[dict]) -> list[dict]:
    """The rows of :func:`mdf_rows` as the records of ``mdf.csv`` (vectors spread
    over numbered columns ``lambda_1``, ``lambda_2``, ...)."""
    vectors = ("lambda", "facet_normal", "faulty_set_center")
    return [{**{k: v for k, v in r.items() if k not in vectors},
             **{f"{name}_{j + 1}": v for name in vectors for j, v in enumerate(r[name] or [])}}
            for r in rows]


def mdf_frame(rows: list[dict]):
    """:func:`mdf_records` as a DataFrame."""
    import pandas as pd  # deferred: fdsim mdf writes its table without pandas (start-up time)

    return pd.DataFrame(mdf_records(rows))


def write_mdf(scenario, analysis, out: Path) -> list[dict]:
    """Write ``out/mdf.csv``, the table of ``fdsim mdf``; returns its rows."""
    rows = mdf_rows(scenario, analysis)
    atomic_write_text(Path(out) / "mdf.csv", records_csv(mdf_records(rows)))
    return rows




def isolability_records(iso) -> list[dict]:
    """The rows of ``isolability.csv``: :meth:`fdsim.analysis.isolability.Isolability.records`
    with each fault's isolation magnitude, absolute and in units of its MDF."""
    rows = []
    for r in iso.records():
        m = iso.isolation_magnitude(r["fault"])
        rows.append({**r, "isolation_magnitude": m, "isolation_magnitude_mdf": m / iso.mdf[r["fault"]]})
    return rows


def write_isolability(iso, out: Path) -> list[dict]:
    """Write ``out/isolability.csv``, the isolability matrix of ``fdsim mdf``; returns its rows."""
    rows = isolability_records(iso)
    atomic_write_text(Path(out) / "isolability.csv", records_csv(rows))
    return rows
