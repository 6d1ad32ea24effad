"""The package reads as the flow: each layer imports only from the layers below it.

Every ``import`` in every module is read from the source (at module level and
inside functions alike), so a deferred import cannot hide an upward arrow.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[2] / "fdsim"

#: The layers, lowest first.  A module may import its own layer and those below.
LAYERS = (
    ("leaves", ("fdsim.errors", "fdsim.tolerances", "fdsim._format", "fdsim.choices", "fdsim._jit",
                "fdsim._signals", "fdsim.sets", "fdsim.stats")),
    ("model", ("fdsim.model",)),
    ("analysis", ("fdsim.analysis",)),
    ("simulation", ("fdsim.simulation",)),
    ("methods", ("fdsim.methods",)),
    ("study", ("fdsim.study",)),
    ("report", ("fdsim.report", "fdsim.plot")),
    ("cli", ("fdsim.cli", "fdsim.__main__")),
)


def layer_of(module: str) -> int | None:
    """The index of the layer holding ``module`` (``None``: the package facade ``fdsim``)."""
    for i, (_, prefixes) in enumerate(LAYERS):
        if any(module == p or module.startswith(p + ".") for p in prefixes):
            return i
    return None


def module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def imports(path: Path) -> list[tuple[int, str]]:
    """(line, imported module) of every fdsim import in ``path``."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names if a.name.startswith("fdsim")]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and (node.module or "").startswith("fdsim"):
            if node.module == "fdsim":      # from fdsim import x: x is a module of the package
                out += [(node.lineno, f"fdsim.{a.name}") for a in node.names if a.name != "__version__"]
            else:
                out.append((node.lineno, node.module))
    return out


def upward_imports(package: Path = PACKAGE) -> list[str]:
    """Every import from a layer above the importing module's, as ``file:line: a -> b``."""
    bad = []
    for path in sorted(package.rglob("*.py")):
        me = module_name(path)
        mine = layer_of(me)
        if mine is None:
            continue
        for line, target in imports(path):
            theirs = layer_of(target)
            if theirs is not None and theirs > mine:
                bad.append(f"{path.relative_to(package.parent)}:{line}: {LAYERS[mine][0]} {me} -> "
                           f"{LAYERS[theirs][0]} {target}")
    return bad


def test_every_module_has_a_layer():
    unplaced = [module_name(p) for p in PACKAGE.rglob("*.py")
                if layer_of(module_name(p)) is None and module_name(p) != "fdsim"]
    assert not unplaced


def test_no_module_imports_from_a_layer_above_its_own():
    assert upward_imports() == []


def test_the_check_finds_an_upward_import(tmp_path):
    # Negative control: a model module that imports the study layer is caught.
    pkg = tmp_path / "fdsim"
    (pkg / "model").mkdir(parents=True)
    (pkg / "model" / "bad.py").write_text("def f():\n    from fdsim.study.core import run_study\n")
    (pkg / "model" / "good.py").write_text("from fdsim.sets.zonotope import Zonotope\n")
    global PACKAGE
    saved, PACKAGE = PACKAGE, pkg
    try:
        found = upward_imports(pkg)
    finally:
        PACKAGE = saved
    assert found == ["fdsim/model/bad.py:2: model fdsim.model.bad -> study fdsim.study.core"]


@pytest.mark.parametrize("root", ["fdsim"])
def test_the_root_holds_only_the_facade_and_the_leaves(root):
    loose = sorted(p.stem for p in PACKAGE.glob("*.py"))
    assert loose == ["__init__", "__main__", "_format", "_jit", "_signals", "choices", "errors", "plot", "stats",
                     "tolerances"]


def deferred_imports(package: Path = PACKAGE) -> list[str]:
    """Imports inside functions, outside the command line, that give no reason
    (``# deferred: ...`` on the line): each should be at the top of its module."""
    bad = []
    for path in sorted(package.rglob("*.py")):
        rel = path.relative_to(package.parent).as_posix()
        if rel.startswith("fdsim/cli/") or rel == "fdsim/__init__.py":
            continue                 # the command line defers its imports so that it starts fast
        lines = path.read_text(encoding="utf-8").splitlines()
        for node in ast.walk(ast.parse("\n".join(lines))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                for sub in ast.walk(node):
                    if isinstance(sub, (ast.Import, ast.ImportFrom)) and \
                            "# deferred: " not in lines[sub.end_lineno - 1]:
                        bad.append(f"{rel}:{sub.lineno}")
    return bad


def test_every_deferred_import_says_why():
    assert deferred_imports() == []


def test_the_deferral_check_finds_an_import_without_a_reason(tmp_path):
    pkg = tmp_path / "fdsim"
    (pkg / "analysis").mkdir(parents=True)
    (pkg / "analysis" / "x.py").write_text("def f():\n    import scipy\n\n\ndef g():\n"
                                           "    import matplotlib  # deferred: matplotlib, figures only\n")
    assert deferred_imports(pkg) == ["fdsim/analysis/x.py:2"]
