"""The result files of an observer gain design (:mod:`fdsim.analysis.design`):
the designed scenario file and its before/after tables."""
from __future__ import annotations

from pathlib import Path

from fdsim.analysis.design import design_gain, designed_scenario
from fdsim.study.io import atomic_write_text, write_csv


def write_design(sc, out: Path, opts=None):
    """Design a gain for ``sc`` and write ``<name>_designed.toml``, ``design.csv``
    and ``design_starts.csv`` in ``out``; returns (result, the designed file's path)."""

    res = design_gain(sc, opts)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    name = f"{sc.name}_designed"
    path = out / f"{name}.toml"
    atomic_write_text(path, designed_scenario(sc, res, name))
    write_csv(out / "design.csv", res.to_frame())
    write_csv(out / "design_starts.csv", res.starts_frame())
    return res, path
