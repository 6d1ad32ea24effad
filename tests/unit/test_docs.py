"""The documentation site stays complete without building it: every public name
has an API page, every sub-command and scenario key is on its generated page, the
paper-to-code page names functions and tests that exist, and every tutorial is an
executed notebook that draws a figure and prints its output.  (CI builds the site
itself with ``sphinx-build -W``.)"""
from __future__ import annotations

import importlib
import importlib.util
import re
from pathlib import Path

import pytest

import fdsim

REPO = Path(__file__).resolve().parents[2]
DOCS = REPO / "docs"
TUTORIALS = sorted((DOCS / "tutorials").glob("*.md"))


def _generators():
    spec = importlib.util.spec_from_file_location("fdsim_docs", DOCS / "_ext" / "fdsim_docs.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def gen():
    return _generators()


def _code_cells(text: str) -> list[str]:
    return re.findall(r"```\{code-cell\}[^\n]*\n(.*?)```", text, re.S)


def test_every_public_name_has_an_api_page(gen):
    page = gen.api_page()
    entries = re.findall(r"^   (\S+)$", page, re.M)
    assert sorted(entries) == sorted(fdsim.__all__)
    assert page.count(":toctree: api") >= 1


def test_a_new_public_name_gets_a_page(gen, monkeypatch):
    monkeypatch.setattr(fdsim, "__all__", [*fdsim.__all__, "shipped_scenarios_again"], raising=True)
    monkeypatch.setattr(fdsim, "shipped_scenarios_again", fdsim.shipped_scenarios, raising=False)
    assert "   shipped_scenarios_again" in gen.api_page().splitlines()


def test_every_sub_command_and_option_is_on_the_cli_page(gen):
    from fdsim.cli.main import build_parser

    page = gen.cli_page()
    for name, sub, _ in gen._sub_parsers(build_parser()):
        assert f"## fdsim {name}\n" in page
        for action in sub._actions:
            for opt in action.option_strings:
                if opt not in ("-h", "--help"):
                    assert f"`{opt}" in page or f", {opt}" in page, (name, opt)


def test_every_scenario_key_is_on_the_scenario_page(gen):
    from fdsim.model.config import FIELDS
    from fdsim.model.scenario import _FAULT_KEYS, _TABLES
    from fdsim.model.truth import TRUTH_KEYS

    schema = {table: {r["key"] for r in rows} for table, _, rows in gen.scenario_schema()}
    for table, keys in _TABLES.items():
        assert set(keys) == schema[table], table
    assert set(_FAULT_KEYS) == schema["faults"] and set(TRUTH_KEYS) == schema["truth"]
    # every setting a file may give carries its checker's default and at least one check
    rows = {f"{t}.{r['key']}": r for t, _, rs in gen.scenario_schema() for r in rs}
    for _, toml_key, _ in FIELDS.values():
        if toml_key in rows:
            assert rows[toml_key]["checks"], toml_key
    assert rows["simulation.runs"]["default"] == fdsim.StudyConfig().runs
    assert rows["analysis.alpha"]["required"] and rows["plant.A"]["required"]
    assert not rows["plant.B"]["required"]
    page = gen.scenario_page()
    assert "| `runs` | int | `20000` |" in page


def test_the_paper_to_code_page_links_functions_and_existing_tests(gen):
    text = (DOCS / "paper-to-code.md").read_text(encoding="utf-8")
    items = re.findall(r"^\d+\. \*\*.*?(?=^\d+\. |^- |^#|\Z)", text, re.M | re.S)
    assert len(items) >= 12
    for item in items:
        assert re.search(r"Code: .*\{py:(func|class|meth)\}`", item), item
        assert re.search(r"Test: `tests/[\w/]+\.py::[\w:]+`", item), item
    named = re.findall(r"`(tests/[\w/]+\.py)::([\w:]+)`", text)
    assert len(named) >= 12
    for path, names in named:
        source = (REPO / path).read_text(encoding="utf-8")
        for name in names.split("::"):
            assert re.search(rf"^\s*(def|class) {name}\b", source, re.M), f"{path}::{names}"
    for _role, target in gen.paper_targets(text):
        obj = None
        for i in range(target.count("."), 0, -1):
            parts = target.split(".")
            try:
                obj = importlib.import_module(".".join(parts[:i]))
            except ImportError:
                continue
            for a in parts[i:]:
                obj = getattr(obj, a)
            break
        assert obj is not None and callable(obj), target


def test_a_missing_test_on_the_paper_page_would_be_found():
    # Negative control of the check above.
    source = (REPO / "tests/crosscheck/test_mdf.py").read_text(encoding="utf-8")
    assert not re.search(r"^\s*(def|class) test_no_such_test\b", source, re.M)


@pytest.mark.parametrize("page", TUTORIALS, ids=[p.stem for p in TUTORIALS])
def test_every_tutorial_is_executed_and_shows_a_figure_and_its_output(page):
    text = page.read_text(encoding="utf-8")
    assert text.startswith("---\nfile_format: mystnb\n"), "an executed MyST notebook"
    code = "\n".join(_code_cells(text))
    assert re.search(r"\bfdsim\.plot\.\w+\(|plt\.subplots\(|\.plot\(|\.errorbar\(|\.bar\(", code)
    assert re.search(r"\bprint\(", code)
    assert "shrunk for the documentation build" in text or "for the documentation build" in text


def test_the_tutorials_and_the_markdown_pages_are_in_the_site():
    index = (DOCS / "index.md").read_text(encoding="utf-8")
    assert len(TUTORIALS) >= 7
    for page in TUTORIALS:
        assert f"tutorials/{page.stem}\n" in index
    for page in DOCS.glob("*.md"):
        if page.stem != "index":
            assert f"\n{page.stem}\n" in index, page.name


def test_the_vehicle_bounded_disturbance_is_in_r2_and_the_printed_r4_is_refused():
    """The paper writes Case II's W_z in R^4; E_z is 2x2, so the shipped file
    gives it in R^2 and a four-dimensional set is refused, naming the field."""
    import tomllib

    from fdsim.model.scenario import scenario_from_dict

    sc = fdsim.load_scenario("vehicle")
    assert sc.model.W_z.dim == 2 and sc.model.E_z.shape == (2, 2)
    doc = tomllib.loads((REPO / "scenarios" / "vehicle.toml").read_text(encoding="utf-8"))
    doc["bounded"]["W_z"] = {"radius": [0.01] * 4}
    with pytest.raises(fdsim.ScenarioError, match="bounded.W_z"):
        scenario_from_dict(doc)
