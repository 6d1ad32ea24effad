"""Every dotted name ``fdsim.x.y`` that the code, the docs and the README mention
exists: a module, or an attribute of one.  A moved or renamed definition leaves no
stale reference behind."""
from __future__ import annotations

import importlib
import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
PATTERN = re.compile(r"\bfdsim(?:\.[A-Za-z_][A-Za-z0-9_]*)+")
SUFFIXES = (".py", ".toml", ".md", ".csv", ".png", ".pdf", ".json")


def resolves(ref: str) -> bool:
    """Whether ``ref`` names a module of fdsim or an attribute of one."""
    parts = ref.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for a in parts[i:]:
            if not hasattr(obj, a):
                return False
            obj = getattr(obj, a)
        return True
    return False


def stale_references(files) -> dict[str, list[str]]:
    bad: dict[str, list[str]] = {}
    for f in files:
        for m in PATTERN.finditer(Path(f).read_text(encoding="utf-8")):
            ref = m.group(0).rstrip(".")
            if not ref.endswith(SUFFIXES) and not resolves(ref):
                bad.setdefault(ref, []).append(Path(f).name)
    return bad


def test_every_dotted_reference_resolves():
    files = [*(REPO / "fdsim").rglob("*.py"), *(REPO / "docs").rglob("*.md"), REPO / "README.md"]
    assert stale_references(files) == {}


def test_a_stale_reference_is_found(tmp_path):
    # Negative control: the old name of the study module is caught.
    doc = tmp_path / "stale.md"
    doc.write_text("See fdsim.validation.validate and fdsim.study.pipeline.validate.\n", encoding="utf-8")
    assert stale_references([doc]) == {"fdsim.validation.validate": ["stale.md"]}


def test_the_method_names_are_the_registry_of_detectors():
    from fdsim.choices import METHODS
    from fdsim.methods.registry import DETECTOR_BUILDERS

    assert METHODS[0] == "hybrid" and tuple(DETECTOR_BUILDERS) == METHODS[1:]
