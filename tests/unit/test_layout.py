"""The package layout: no import cycle among fdsim's modules, and the method
registry is filled explicitly, not by importing a module for its side effect."""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

PKG = Path(__file__).resolve().parents[2] / "fdsim"


def import_graph(root: Path) -> dict[str, set[str]]:
    """Module -> the fdsim modules it imports (at any depth in its body)."""
    mods = {}
    for p in root.rglob("*.py"):
        name = ".".join((root.name, *p.relative_to(root).with_suffix("").parts)).removesuffix(".__init__")
        mods[name] = p
    graph = {m: set() for m in mods}
    for m, p in mods.items():
        pkg = m if p.name == "__init__.py" else m.rsplit(".", 1)[0]
        for node in ast.walk(ast.parse(p.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    parts = pkg.split(".")
                    base = ".".join(parts[: len(parts) - node.level + 1] + ([node.module] if node.module else []))
                targets = [base, *(f"{base}.{a.name}" for a in node.names)]
            else:
                continue
            graph[m] |= {t for t in targets if t in mods and t != m}
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle, or None.  A package's ``__init__`` importing its own
    submodules is not a cycle."""
    def edges(u):
        return [v for v in sorted(graph[u]) if not v.startswith(u + ".")]

    state: dict[str, int] = {}
    for start in sorted(graph):
        if state.get(start):
            continue
        stack = [(start, iter(edges(start)))]
        path = [start]
        state[start] = 1
        while stack:
            u, it = stack[-1]
            v = next(it, None)
            if v is None:
                state[u] = 2
                stack.pop()
                path.pop()
            elif state.get(v) == 1:
                return path[path.index(v):] + [v]
            elif not state.get(v):
                state[v] = 1
                stack.append((v, iter(edges(v))))
                path.append(v)
    return None


def test_no_import_cycle_in_fdsim():
    cycle = find_cycle(import_graph(PKG))
    assert cycle is None, " -> ".join(cycle)


def test_cycle_finder_finds_a_planted_cycle(tmp_path):
    # Negative control: a two-module cycle and a three-module cycle are found.
    root = tmp_path / "pkg"
    (root / "sub").mkdir(parents=True)
    (root / "__init__.py").write_text("from pkg import a\n")
    (root / "a.py").write_text("from pkg.sub import b\n")
    (root / "sub" / "__init__.py").write_text("")
    (root / "sub" / "b.py").write_text("def f():\n    from pkg import c\n")
    (root / "c.py").write_text("from . import a\n")
    cycle = find_cycle(import_graph(root))
    assert cycle is not None and set(cycle) == {"pkg.a", "pkg.sub.b", "pkg.c"}
    (root / "c.py").write_text("import numpy\n")
    assert find_cycle(import_graph(root)) is None


def test_registry_is_filled_without_importing_the_comparison_runs():
    # The registry knows every stateless comparison method as soon as it is
    # imported, in a fresh interpreter, with nothing else imported first.
    code = ("import sys; from fdsim.methods.registry import DETECTOR_BUILDERS as B; "
            "print(sorted(B)); print('fdsim.methods.paired' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split("\n")
    assert out[0] == "['bounded', 'chi2', 'chi2-gauss-only']"
    assert out[1] == "False"


def test_choices_are_defined_once():
    from fdsim import choices
    from fdsim.model import scenario
    from fdsim.simulation import engine

    for name in ("DISTURBANCES", "INITS", "MODES"):
        assert getattr(engine, name) is getattr(choices, name)
    assert scenario.METHODS is choices.METHODS


def test_tolerances_are_defined_in_one_module():
    # Every module-level *_RTOL, *_ATOL or *_TOL constant is assigned in
    # fdsim/tolerances.py; other modules import it from there.
    import re

    pattern = re.compile(r"^[A-Z][A-Z0-9_]*_(RTOL|ATOL|TOL)\s*(:[^=]*)?=", re.M)
    strays = [f"{p.relative_to(PKG.parent)}: {m.group(0).split('=')[0].strip()}"
              for p in sorted(PKG.rglob("*.py")) if p.name != "tolerances.py"
              for m in pattern.finditer(p.read_text(encoding="utf-8"))]
    assert not strays, strays
    assert pattern.search("FOO_RTOL = 1e-3\n") and not pattern.search("from x import FOO_RTOL\n")


def _undocumented(root: Path) -> list[str]:
    """Public module-level functions and classes, and public methods of public
    classes, that have no docstring."""
    missing = []
    for p in sorted(root.rglob("*.py")):
        tree = ast.parse(p.read_text(encoding="utf-8"))
        for node in tree.body:
            if not isinstance(node, (ast.FunctionDef, ast.ClassDef)) or node.name.startswith("_"):
                continue
            if ast.get_docstring(node) is None:
                missing.append(f"{p.relative_to(root.parent)}:{node.name}")
            if isinstance(node, ast.ClassDef):
                missing += [f"{p.relative_to(root.parent)}:{node.name}.{m.name}" for m in node.body
                            if isinstance(m, ast.FunctionDef) and not m.name.startswith("_")
                            and ast.get_docstring(m) is None]
    return missing


def test_every_public_definition_has_a_docstring(tmp_path):
    assert _undocumented(PKG) == []
    # Negative control: a planted undocumented method is found.
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "m.py").write_text('class A:\n    """A."""\n    def f(self):\n        return 1\n')
    assert _undocumented(tmp_path / "pkg") == ["pkg/m.py:A.f"]


def test_ci_runs_the_readmes_test_commands():
    # The README's quick start promises the command CI runs; both say the same.
    import re

    root = Path(__file__).resolve().parents[2]
    readme = (root / "README.md").read_text(encoding="utf-8")
    ci = (root / ".ci" / "run").read_text(encoding="utf-8")
    quick = re.search(r"\.venv/bin/python (-m pytest[^\n`]*)\n```", readme)
    slow = re.search(r"`\.venv/bin/python (-m pytest[^`]*-m slow)`", readme)
    assert quick and slow, "the README's test commands"
    ci_lines = [line.strip() for line in ci.splitlines() if line.strip().startswith("python -m pytest")]
    assert ci_lines == [f"python {quick.group(1).strip()}", f"python {slow.group(1).strip()}"]
