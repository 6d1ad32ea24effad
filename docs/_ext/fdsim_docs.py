"""Pages of the documentation generated from the code at build time.

* ``reference/api.rst``: one autosummary entry (and so one page) per name of
  ``fdsim.__all__``;
* ``reference/cli.md``: every sub-command of ``fdsim`` from the argparse parser
  that :func:`fdsim.cli.main.build_parser` returns;
* ``reference/scenario.md``: every table and key of a scenario file, from the
  loader's tables (``fdsim.model.scenario._TABLES``), the study settings'
  checkers (``fdsim.model.config.FIELDS``) and the defaults of
  :class:`fdsim.StudyConfig` and :class:`fdsim.Scenario`; each key's check is the
  loader's own error messages for a few wrong values;
* ``reference/internals.rst``: the functions named by ``paper-to-code.md`` that
  are not public, so that its cross-references resolve.

The generators are plain functions returning text (no Sphinx needed), which the
unit tests call; :func:`setup` writes their output before Sphinx reads the
sources.  A cross-reference of ``paper-to-code.md`` that does not resolve is a
warning, hence an error under ``-W``.
"""
from __future__ import annotations

import argparse
import copy
import dataclasses
import importlib
import re
import tomllib
from pathlib import Path

DOCS = Path(__file__).resolve().parent.parent
ROOT = DOCS.parent
GENERATED = ("reference/api.rst", "reference/cli.md", "reference/scenario.md", "reference/internals.rst")
PAPER_PAGE = DOCS / "paper-to-code.md"


# --------------------------------------------------------------------- API
def public_names() -> list[str]:
    import fdsim

    return list(fdsim.__all__)


def api_page() -> str:
    """An autosummary of every name of ``fdsim.__all__``, one page each."""
    import fdsim

    names = public_names()
    groups: dict[str, list[str]] = {"Classes": [], "Functions": [], "Modules": [], "Data": []}
    for name in names:
        obj = getattr(fdsim, name)
        if isinstance(obj, type):
            groups["Classes"].append(name)
        elif callable(obj):
            groups["Functions"].append(name)
        elif type(obj).__name__ == "module":
            groups["Modules"].append(name)
        else:
            groups["Data"].append(name)
    out = ["API reference", "=============", "",
           "Every public name of fdsim (``fdsim.__all__``), one page each.  The list is",
           "generated from ``fdsim.__all__`` when the documentation is built.", "",
           ".. currentmodule:: fdsim", ""]
    for title, group in groups.items():
        if not group:
            continue
        out += [title, "-" * len(title), "", ".. autosummary::", "   :toctree: api", ""]
        out += [f"   {name}" for name in group]
        out.append("")
    return "\n".join(out)


# --------------------------------------------------------------------- CLI
def _sub_parsers(parser: argparse.ArgumentParser):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {a.dest: a.help for a in action._choices_actions}
            for name, sub in action.choices.items():
                yield name, sub, helps.get(name, "")


def _cell(text) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _arguments_table(parser: argparse.ArgumentParser) -> list[str]:
    fmt = parser._get_formatter()
    rows = ["| argument | value | default | meaning |", "|---|---|---|---|"]
    for action in parser._actions:
        if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)):
            continue
        if action.help == argparse.SUPPRESS:
            continue
        names = ", ".join(action.option_strings) or action.dest
        if action.nargs == 0:
            value = ""
        elif action.choices is not None:
            value = " | ".join(str(c) for c in action.choices)
        else:
            value = action.metavar or action.dest.upper()
        default = "" if action.default in (None, False, argparse.SUPPRESS) or action.nargs == 0 else action.default
        meaning = fmt._expand_help(action) if action.help else ""
        rows.append(f"| `{_cell(names)}` | {('`' + _cell(value) + '`') if value else ''} | "
                    f"{('`' + _cell(default) + '`') if default != '' else ''} | {_cell(meaning)} |")
    return rows


def _usage(parser: argparse.ArgumentParser) -> str:
    fmt = argparse.HelpFormatter(parser.prog, width=88)
    fmt.add_usage(parser.usage, parser._actions, parser._mutually_exclusive_groups)
    return fmt.format_help().strip()


def cli_page() -> str:
    """Every sub-command of ``fdsim``: usage, description and arguments."""
    from fdsim.cli.main import build_parser

    parser = build_parser()
    out = ["# Command-line reference", "",
           "Generated from the argument parser of `fdsim` (`fdsim.cli.main.build_parser`)",
           "when the documentation is built; `fdsim COMMAND --help` prints the same.", "",
           "```text", _usage(parser), "```", "", parser.description or "", ""]
    if parser.epilog:
        out += [parser.epilog, ""]
    out += _arguments_table(parser) + [""]
    for name, sub, summary in _sub_parsers(parser):
        out += [f"## fdsim {name}", ""]
        if summary:
            out += [f"*{summary[0].upper() + summary[1:]}.*", ""]
        if sub.description:
            out += [sub.description, ""]
        out += ["```text", _usage(sub), "```", ""]
        out += _arguments_table(sub) + [""]
        if sub.epilog:
            out += [sub.epilog, ""]
    return "\n".join(out)


# --------------------------------------------------------------------- scenario file
#: What each key means; the type, default and check come from the code.
MEANING = {
    "name": "the scenario's name: the folder of its results",
    "description": "one line shown in reports",
    "plant.A": "state matrix of (1a)", "plant.B": "input matrix of (1a)", "plant.C": "output matrix of (1b)",
    "plant.G": "actuator-fault matrix of (1a), one column per fault",
    "plant.P": "sensor-fault matrix of (1b), one column per fault",
    "plant.K": "state feedback `u = u_ref - K x_hat` of plant-mode simulation (a matrix or \"lqr\")",
    "observer.L": "observer gain of (2); `A - L C` must be Schur stable",
    "bounded.E_z": "bounded-disturbance matrix of (1a)", "bounded.F_z": "bounded measurement-error matrix of (1b)",
    "bounded.W_z": "zonotope of the bounded disturbance: `{radius = ...}` or `{center = ..., generators = ...}`",
    "bounded.V_z": "zonotope of the bounded measurement error, as `W_z`",
    "gaussian.E_g": "Gaussian-disturbance matrix of (1a)", "gaussian.F_g": "Gaussian measurement-noise matrix of (1b)",
    "gaussian.w_mean": "mean of the Gaussian disturbance", "gaussian.Q_w": "covariance of the Gaussian disturbance",
    "gaussian.v_mean": "mean of the Gaussian measurement noise",
    "gaussian.Q_v": "covariance of the Gaussian measurement noise",
    "analysis.alpha": "significance level of the confidence set (the paper never states it)",
    "analysis.confidence_set": "construction of the Gaussian confidence set R_g",
    "analysis.mrpi_rtol": "relative precision of the mRPI outer approximation",
    "analysis.mrpi_max_terms": "largest number of terms of the mRPI series",
    "analysis.mdf_method": "MDF by facet enumeration, by the zonotope-norm LP, or both (auto)",
    "simulation.runs": "Monte Carlo runs per configuration, or \"auto\" (sequential sampling)",
    "simulation.max_runs": "with runs = \"auto\": the cap of the doubling rounds (or \"auto\": the time budget)",
    "simulation.steps": "horizon K, also the evaluation step", "simulation.seed": "seed of the study",
    "simulation.onset": "last healthy step", "simulation.disturbance": "bounded-disturbance models",
    "simulation.init": "initial estimation error", "simulation.mode": "error dynamics (4)-(5) or plant (1) with observer (2)",
    "simulation.magnitudes": "magnitudes of the power curve, in MDF units",
    "simulation.u_ref": "reference input of plant mode", "simulation.jobs": "worker threads (or Dask workers)",
    "simulation.level": "confidence level of every interval",
    "simulation.magnitude": "every fault at this multiple of its MDF",
    "simulation.power": "whether to simulate the power curve",
    "simulation.power_runs": "runs per point of the power curve", "simulation.estimator": "plain Monte Carlo or importance sampling",
    "simulation.scheduler": "\"local\" (a local Dask cluster) or a Dask scheduler address",
    "comparison.methods": "detectors compared with the hybrid one", "comparison.kappa": "the bounded-only method's enclosure, +-kappa sigma", "comparison.paper_claim": "true when the paper states its comparison claim for this system (judged), else measured only",
    "reference.source": "where the published values come from", "reference.mdf": "published MDFs, `{f1 = ..., s1 = ...}`",
    "units.outputs": "one unit per output, for the figures", "units.faults": "units of the faults, `{f1 = \"...\"}`",
    "signals.inputs": "names of the inputs: the columns of a log (`fdsim simulate` writes them, `fdsim detect` "
                      "expects them; u1, u2, ... without)",
    "signals.outputs": "names of the outputs, as `signals.inputs` (y1, y2, ... without)",
    "initial.E_0": "bounded part of the initial error (with simulation.init = \"given\")",
    "initial.mean": "mean of the Gaussian part of the initial error",
    "initial.covariance": "covariance of the Gaussian part of the initial error",
    "faults.kind": "actuator or sensor", "faults.index": "1-based column of G or P",
    "faults.magnitude": "magnitude of the step fault", "faults.unit": "unit of the magnitude: mdf (multiples of the MDF) or absolute",
}

#: Wrong values each key is given to collect the loader's messages.
_PROBES = ("?", -1, 0, 10**40, 1e-300, [[1.0, "x"]], [], {"x": 1}, True)


def _base_document() -> dict:
    with open(ROOT / "scenarios" / "vehicle.toml", "rb") as fh:
        doc = tomllib.load(fh)
    doc.setdefault("reference", {"source": "Table", "mdf": {"f1": 1.0}})
    doc.setdefault("units", {"outputs": ["m", "m"], "faults": {"f1": "N"}})
    doc["faults"] = [{"kind": "actuator", "index": 1, "magnitude": 1.0, "unit": "mdf"}]
    doc["simulation"]["runs"] = 1000
    return doc


def _load(doc):
    from fdsim.model.scenario import scenario_from_dict

    return scenario_from_dict(doc, name="probe")


def _clause(message: str, key: str) -> str:
    """``"simulation.runs must be an integer >= 1, got -1"`` -> ``"an integer >= 1"``."""
    if "unknown key" in message and "expected one of " in message:
        return "keys among " + message.split("expected one of ")[1].split(";")[0].strip()
    text = message.split(", got ")[0].split(" got ")[0]
    for where in sorted({key, key.split(".")[-1]} | {f"faults[1].{key.split('.')[-1]}"}, key=len, reverse=True):
        text = text.replace(where + " ", "", 1) if text.startswith(where + " ") else text
    text = re.sub(r"^[\w.\[\]]+ ", "", text) if not text.startswith(("must", "needs")) else text
    text = text.removeprefix("must be ").removeprefix("must ").strip()
    # the probe document's sizes are not the rule: "2x1 (n_x x n_u)" -> "n_x x n_u"
    text = re.sub(r"\b\d+x\d+ \((.+)\)$", r"\1", text)
    if text.startswith("a matrix, a list of rows") or re.fullmatch(r"[\w.\[\]]+", text):
        return ""
    return text


def _checks(doc: dict, table: str, key: str) -> list[str]:
    from fdsim.errors import ScenarioError

    found: list[str] = []
    for probe in _PROBES:
        trial = copy.deepcopy(doc)
        if table == "faults":
            trial["faults"][0][key] = probe
        elif table:
            trial.setdefault(table, {})[key] = probe
        else:
            trial[key] = probe
        try:
            _load(trial)
        except ScenarioError as exc:
            clause = _clause(str(exc), f"{table}.{key}" if table else key)
            if clause and clause not in found and (f"{key}" in str(exc) or table in str(exc)):
                found.append(clause)
        except Exception:  # noqa: BLE001  (a probe the loader does not expect: not a documented check)
            continue
    return found


def _required(doc: dict, table: str, key: str) -> bool:
    from fdsim.errors import ScenarioError

    trial = copy.deepcopy(doc)
    container = trial["faults"][0] if table == "faults" else (trial.get(table, {}) if table else trial)
    container.pop(key, None)
    try:
        _load(trial)
    except ScenarioError as exc:
        return "missing" in str(exc)
    return False


def _defaults() -> dict[str, object]:
    """The default of every key whose default the code states."""
    from fdsim.choices import METHODS
    from fdsim.model.config import FIELDS, StudyConfig
    from fdsim.model.scenario import FaultSpec, Scenario

    out: dict[str, object] = {}
    base = StudyConfig(methods=METHODS[:3])            # a scenario file's study (fdsim.model.config)
    for field, (_check, toml_key, _cli) in FIELDS.items():
        out[toml_key] = getattr(base, field)
    for f in dataclasses.fields(Scenario):
        if f.name in ("confidence_set", "mrpi_rtol", "mdf_method", "mrpi_max_terms", "alpha"):
            if f.default is not dataclasses.MISSING:
                out[f"analysis.{f.name}"] = f.default
    for f in dataclasses.fields(FaultSpec):
        if f.default is not dataclasses.MISSING:
            out[f"faults.{f.name}"] = f.default
    return out


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(v)


def _type_of(key: str, default) -> str:
    from fdsim.model.config import FIELDS, StudyConfig

    for field, (_c, toml_key, _cli) in FIELDS.items():
        if toml_key == key:
            ann = {f.name: f.type for f in dataclasses.fields(StudyConfig)}[field]
            return str(ann).replace("tuple[str, ...]", "list of str").replace("tuple[float, ...]", "list of float")
    if default is not None and default != "":
        return type(default).__name__
    return ""


def _type_from_checks(checks: list[str]) -> str:
    for word, kind in (("a table {radius", "zonotope"), ("a safe folder name", "str"), ("a matrix or", "matrix or str"), ("x n", "matrix"),
                       ("a vector", "vector"), ("a string", "str"), ("a list of numbers", "number or array"),
                       ("list of", "list"), ("an integer", "int"),
                       ("a number", "float"), ("one of", "str"), ("a table", "table"), ("true or false", "bool")):
        if any(word in c for c in checks):
            return kind
    return ""


def scenario_schema() -> list[tuple[str, str, list[dict]]]:
    """``[(table, how it is given, [{key, required, default, type, checks, meaning}])]``."""
    from fdsim.model.config import FIELDS
    from fdsim.model.scenario import _FAULT_KEYS, _TABLES, _TOP
    from fdsim.model.truth import TRUTH_KEYS

    doc = _base_document()
    defaults = _defaults()
    toml_of_field = {toml_key for (_c, toml_key, _cli) in FIELDS.values()}
    tables: list[tuple[str, str, list[dict]]] = []

    def entry(table, key, qualified):
        default = defaults.get(qualified)
        required = _required(doc, table, key)
        checks = _checks(doc, table, key)
        kind = _type_of(qualified, default) or _type_from_checks(checks)
        if kind == "number or array" and "matrix" in MEANING.get(qualified, ""):
            kind = "matrix"
        return dict(key=key, qualified=qualified, required=required,
                    default=None if required else default, type=kind.replace(" | None", ""),
                    checks=checks, meaning=MEANING.get(qualified, ""), study=qualified in toml_of_field)

    top = [entry("", k, k) for k in _TOP if k not in _TABLES and k not in ("faults", "truth")]
    tables.append(("(top level)", "keys before the first table", top))
    for table, keys in _TABLES.items():
        tables.append((table, f"`[{table}]`", [entry(table, k, f"{table}.{k}") for k in keys]))
    tables.append(("faults", "`[[faults]]`, an array of tables (optional; default: every fault at 1 x MDF)",
                   [entry("faults", k, f"faults.{k}") for k in _FAULT_KEYS]))
    truth_doc = doc
    truth_rows = []
    for k in TRUTH_KEYS:
        checks = _checks(truth_doc, "truth", k)
        row = dict(key=k, qualified=f"truth.{k}", required=False, default=None, type=_type_from_checks(checks),
                   checks=checks, meaning="", study=False)
        truth_rows.append(row)
    tables.append(("truth", "`[truth]`, a model mismatch for the simulator (optional; fdsim.model.truth)",
                   truth_rows))
    return tables


def scenario_page() -> str:
    """Every table and key of a scenario file, with its type, default and check."""
    from fdsim.model import truth as truth_module

    out = ["# Scenario file reference", "",
           "A scenario is a UTF-8 TOML file (`scenarios/manipulator.toml` is a commented example).",
           "This page is generated when the documentation is built, from the tables and keys the",
           "loader accepts (`fdsim.model.scenario`), the checkers of the study settings",
           "(`fdsim.model.config.FIELDS`) and the defaults of `fdsim.StudyConfig` and",
           "`fdsim.Scenario`.  The *check* column lists the loader's own messages for a few wrong",
           "values of each key; any other key is refused with a did-you-mean hint.", ""]
    for table, how, rows in scenario_schema():
        out += [f"## {table}", "", f"Given as {how}.", ""]
        if table == "truth":
            doc = (truth_module.__doc__ or "").split("Keys (each optional")[1] if truth_module.__doc__ else ""
            out += ["Keys (each optional" + doc.split("\n\nThe dynamics")[0], ""] if doc else []
        out += ["| key | type | required / default | check | meaning |", "|---|---|---|---|---|"]
        for r in rows:
            need = "required" if r["required"] else (
                f"`{_toml_value(r['default'])}`" if r["default"] is not None else "optional")
            checks = "; ".join(_cell(c) for c in r["checks"])
            out.append(f"| `{r['key']}` | {_cell(r['type'])} | {need} | {checks} | {_cell(r['meaning'])} |")
        out.append("")
    return "\n".join(out)


# --------------------------------------------------------------------- paper-to-code targets
_ROLE = re.compile(r"\{py:(func|class|meth|attr|mod)\}`~?([\w.]+)`")


def paper_targets(text: str | None = None) -> list[tuple[str, str]]:
    """The ``{py:role}`` targets of ``paper-to-code.md``."""
    text = PAPER_PAGE.read_text(encoding="utf-8") if text is None else text
    seen, out = set(), []
    for role, target in _ROLE.findall(text):
        if target not in seen:
            seen.add(target)
            out.append((role, target))
    return out


def internals_page() -> str:
    """autodoc entries for the non-public functions that ``paper-to-code.md`` names."""
    public = set(public_names())
    by_module: dict[str, list[tuple[str, str]]] = {}
    for role, target in paper_targets():
        parts = target.split(".")
        if len(parts) == 2 and parts[1] in public:
            continue
        if len(parts) >= 3 and parts[1] in public:       # a method of a public class: on its page
            continue
        module, name = ".".join(parts[:-1]), parts[-1]
        by_module.setdefault(module, []).append((role, name))
    out = ["Implementation functions", "========================", "",
           "The functions that :doc:`../paper-to-code` names and that are not part of the public",
           "face (``fdsim.__all__``): their module may change.  Generated when the documentation is built.", ""]
    directive = {"func": "autofunction", "class": "autoclass", "meth": "automethod", "attr": "autoattribute",
                 "mod": "automodule"}
    for module, items in by_module.items():
        out += [f"``{module}``", "-" * (len(module) + 4), "", f".. currentmodule:: {module}", ""]
        for role, name in items:
            out += [f".. {directive[role]}:: {name}", ""]
    return "\n".join(out)


# --------------------------------------------------------------------- Sphinx
def write_generated(docs: Path = DOCS) -> list[Path]:
    """Write every generated page (only those whose text changed)."""
    pages = {"reference/api.rst": api_page(), "reference/cli.md": cli_page(),
             "reference/scenario.md": scenario_page(), "reference/internals.rst": internals_page()}
    written = []
    for rel, text in pages.items():
        path = docs / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        if not path.exists() or path.read_text(encoding="utf-8") != text:
            path.write_text(text, encoding="utf-8")
            written.append(path)
    return written


def _missing_reference(app, env, node, contnode):
    """A cross-reference of the paper-to-code page that resolves to nothing is an error."""
    if node.get("refdomain") == "py" and node.get("refdoc") == "paper-to-code":
        from sphinx.util import logging

        logging.getLogger(__name__).warning("paper-to-code: unresolved reference %s", node.get("reftarget"),
                                            location=node)
    return None


_LABEL = re.compile(r"^(\s*\.\. )\[([\w-]+)\]")


def unique_citations(app, what, name, obj, options, lines) -> None:
    """Docstring references ``.. [1]`` renamed ``[<object>-1]`` (and their ``[1]_``),
    so that the methods of one class page do not define the same label twice."""
    labels = {m.group(2) for line in lines if (m := _LABEL.match(line))}
    if not labels:
        return
    prefix = re.sub(r"\W", "-", name)
    for i, line in enumerate(lines):
        line = _LABEL.sub(lambda m: f"{m.group(1)}[{prefix}-{m.group(2)}]", line)
        for label in labels:
            line = line.replace(f"[{label}]_", f"[{prefix}-{label}]_")
        lines[i] = line


#: Pages that must show at least one figure and one printed output once executed.
EXECUTED_PAGES = ("concepts", "tutorials/")


def check_executed_output(app, doctree, docname) -> None:
    """A tutorial (or the concepts page) without a figure or without printed output
    in its executed cells is a warning, hence an error under ``-W``."""
    if not (docname == EXECUTED_PAGES[0] or docname.startswith(EXECUTED_PAGES[1])):
        return
    from docutils import nodes
    from sphinx.util import logging

    images = list(doctree.findall(nodes.image))
    # printed text: a stream, or a value shown as text (not the text form of a figure)
    outputs = [n for n in doctree.findall(nodes.literal_block) if "output" in n.get("classes", [])
               and ("stream" in n["classes"] or not n.astext().startswith("<Figure"))]
    log = logging.getLogger(__name__)
    if not images:
        log.warning("%s: the executed page shows no figure", docname, location=docname)
    if not outputs:
        log.warning("%s: the executed page shows no printed output", docname, location=docname)


def setup(app):
    app.connect("autodoc-process-docstring", unique_citations)
    app.connect("doctree-resolved", check_executed_output)
    # config-inited: before autosummary reads reference/api.rst at builder-inited
    app.connect("config-inited", lambda app, config: write_generated(Path(app.srcdir)))
    app.connect("missing-reference", _missing_reference)
    return {"version": "1.0", "parallel_read_safe": True, "parallel_write_safe": True}
