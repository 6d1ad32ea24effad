"""docs/outputs.md documents every file and every column fdsim writes."""
from __future__ import annotations

import csv
import json
import re
from pathlib import Path

import pytest

from fdsim.cli import main

DOC = Path(__file__).resolve().parents[2] / "docs" / "outputs.md"


def documented() -> dict[str, list[str]]:
    """File name -> the column (or key) patterns of its tables in the doc (a
    file may have several sections, ``## summary.json (study keys)``; a row may
    name several columns, ``mean_delay, median_delay``)."""
    out: dict[str, list[str]] = {}
    current = None
    for line in DOC.read_text(encoding="utf-8").splitlines():
        m = re.match(r"^## (\S+\.(?:csv|json))\b", line)
        if m:
            current = out.setdefault(m.group(1), [])
            continue
        if line.startswith("## "):
            current = None
        m = re.match(r"^\| ([^|]+?) \|", line)
        if current is not None and m and not set(m.group(1)) <= set("-") and m.group(1) not in ("column", "key"):
            current += [c.strip().strip("`") for c in m.group(1).split(",")]
    return out


def _matches(column: str, patterns: list[str]) -> bool:
    for p in patterns:
        rx = "^" + re.sub(r"<[a-z]+>", r"[A-Za-z0-9_]+", re.escape(p).replace(r"\<", "<").replace(r"\>", ">")) + "$"
        if re.match(rx, column):
            return True
    return False


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    out = tmp_path_factory.mktemp("outputs")
    assert main(["mdf", "vehicle", "--out", str(out), "--horizon", "20", "--persistence", "2"]) == 0
    assert main(["run", "vehicle", "--runs", "200", "--steps", "30", "--methods", "hybrid,bounded,chi2",
                 "--horizon", "20", "--persistence", "2", "--out", str(out)]) == 0
    return out / "vehicle"


def test_every_file_written_has_a_section(written):
    doc = documented()
    files = {p.name for p in written.iterdir() if p.is_file() and p.name != ".fdsim-manifest"}
    assert files, "nothing written"
    assert "## .fdsim-manifest" in DOC.read_text(encoding="utf-8") and (written / ".fdsim-manifest").is_file()
    assert files <= set(doc), f"undocumented files: {sorted(files - set(doc))}"


def test_every_csv_column_is_documented(written):
    doc = documented()
    missing = []
    for path in sorted(written.glob("*.csv")):
        with path.open(encoding="utf-8") as fh:
            header = next(csv.reader(fh))
        missing += [f"{path.name}: {c}" for c in header if not _matches(c, doc.get(path.name, []))]
    assert not missing, "undocumented columns: " + ", ".join(missing)


def test_every_summary_key_is_documented(written):
    doc = documented()["summary.json"]
    summary = json.loads((written / "summary.json").read_text(encoding="utf-8"))
    missing = [k for k in summary if not _matches(k, doc)]
    assert not missing, f"undocumented keys of summary.json: {missing}"
    assert "provenance" in summary


def test_the_check_catches_an_undocumented_column():
    # Negative control: a column that no pattern of per_step.csv covers.
    doc = documented()
    assert _matches("lambda_3", doc["mdf.csv"]) and _matches("decided_f12", doc["confusion.csv"])
    assert not _matches("lambda", doc["mdf.csv"]) and not _matches("rate_x", doc["per_step.csv"])
