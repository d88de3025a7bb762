"""No import circle inside the package; the library core imports nothing from the
experiments; nothing imports a script through ``sys.path``.

Every module of the installed package is parsed with :mod:`ast` (``pystanfldcrf/`` and
``features/``, which is installed as ``pystanfldcrf.features``) and the graph of its
intra-package imports is built. What counts as an import of module A by module B:

- ``import`` and ``from ... import`` statements anywhere in B: at module level and inside
  functions, methods and ``try`` blocks alike (a lazy import that hides a loop is still a
  loop: it runs as soon as the function does). Only ``if TYPE_CHECKING:`` blocks, which
  never run, are left out.
- ``importlib.import_module("pystanfldcrf....")`` with a literal module name.
- ``from P import name`` counts as importing ``P.name`` when that is a module, else ``P``.
- The implicit import of a parent package (``pystanfldcrf.x.y`` runs
  ``pystanfldcrf/x/__init__.py`` first) is not an edge; an ``__init__`` that imports its
  submodules is.

Imports whose module name is computed at run time (the CLI's command table, the model
families' ``"module:Class"`` registry) cannot be seen by a static check; the direction test
also reads every string constant of the core that names a module.

The core is every module but the experiments (:data:`EXPERIMENTS`: ``pystanfldcrf.experiments``
and the scene simulator ``pystanfldcrf.simulator``) and the applications that run them (the
command line ``pystanfldcrf.cli`` and ``pystanfldcrf.__main__``).
"""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SOURCES = {"pystanfldcrf": ROOT / "pystanfldcrf", "pystanfldcrf.features": ROOT / "features"}

#: Known loops, one edge of each (importer, imported), with the reason. Empty since the
#: JAAD experiment became one package (issue 16); this set must only shrink:
#: test_allowed_cycle_edges_are_still_needed fails once an edge is gone or no longer
#: closes a loop, so a fixed loop has to be taken off the list.
ALLOWED_CYCLE_EDGES: dict[tuple[str, str], str] = {}

#: The experiments: packages the core must not import.
EXPERIMENTS = ("pystanfldcrf.experiments", "pystanfldcrf.simulator")
#: What runs the experiments: it may import both.
APPLICATIONS = ("pystanfldcrf.cli", "pystanfldcrf.__main__")
#: Folders whose Python files must not edit sys.path nor load files as modules.
SCRIPT_CHECKED = ("pystanfldcrf", "features", "tests", "benchmarks")


def _module_name(package: str, folder: Path, path: Path) -> str:
    parts = list(path.relative_to(folder).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join([package, *parts])


def _modules() -> dict[str, Path]:
    out = {}
    for package, folder in SOURCES.items():
        for path in sorted(folder.rglob("*.py")):
            out[_module_name(package, folder, path)] = path
    return out


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _import_nodes(tree: ast.AST):
    """Import statements and literal import_module calls, skipping TYPE_CHECKING blocks."""
    stack = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            stack.extend(node.orelse)
            continue
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
        elif (isinstance(node, ast.Call) and node.args
              and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)
              and ((isinstance(node.func, ast.Attribute) and node.func.attr == "import_module")
                   or (isinstance(node.func, ast.Name) and node.func.id == "import_module"))):
            yield node
        stack.extend(ast.iter_child_nodes(node))


def _resolve(importer: str, is_package: bool, level: int, module: str | None) -> str:
    """The absolute module name of a (possibly relative) ``from`` import."""
    if level == 0:
        return module or ""
    base = importer.split(".") if is_package else importer.split(".")[:-1]
    if level > 1:
        base = base[:-(level - 1)]
    return ".".join(base + ([module] if module else []))


def _target(name: str, modules: dict[str, Path]) -> str | None:
    """The package module ``name`` runs: itself, or its closest enclosing package module."""
    while name:
        if name in modules:
            return name
        name = name.rpartition(".")[0]
    return None


def import_graph() -> dict[str, set[str]]:
    modules = _modules()
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for name, path in modules.items():
        is_package = path.name == "__init__.py"
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in _import_nodes(tree):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = _resolve(name, is_package, node.level, node.module)
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base
                           for a in node.names]
            else:
                targets = [node.args[0].value]
            for t in targets:
                if t.split(".")[0] != "pystanfldcrf":
                    continue
                mod = _target(t, modules)
                if mod is not None and mod != name:
                    graph[name].add(mod)
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import circle [a, b, ..., a] of ``graph``, or None when it has none."""
    state: dict[str, int] = {}          # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt]
            if nxt not in state:
                found = visit(nxt)
                if found:
                    return found
        path.pop()
        state[node] = 2
        return None

    for start in sorted(graph):
        if start not in state:
            found = visit(start)
            if found:
                return found
    return None


def _without(graph: dict[str, set[str]], edges) -> dict[str, set[str]]:
    return {k: {v for v in vs if (k, v) not in edges} for k, vs in graph.items()}


def _reaches(graph: dict[str, set[str]], start: str, goal: str) -> bool:
    seen, stack = set(), [start]
    while stack:
        node = stack.pop()
        if node == goal:
            return True
        if node not in seen:
            seen.add(node)
            stack.extend(graph.get(node, ()))
    return False


def test_the_package_has_no_import_circle():
    graph = _without(import_graph(), ALLOWED_CYCLE_EDGES)
    cycle = find_cycle(graph)
    assert cycle is None, "import circle: " + " -> ".join(cycle or [])


def test_allowed_cycle_edges_are_still_needed():
    graph = import_graph()
    for (a, b), why in ALLOWED_CYCLE_EDGES.items():
        assert b in graph.get(a, set()), (
            f"{a} no longer imports {b}: remove it from ALLOWED_CYCLE_EDGES ({why})")
        assert _reaches(_without(graph, {(a, b)}), b, a), (
            f"{a} -> {b} no longer closes a loop: remove it from ALLOWED_CYCLE_EDGES")


def test_every_module_imports_and_the_cli_starts():
    """Each module of the package imports (in one fresh interpreter, in name order; the
    ``__main__`` script runs as ``python -m pystanfldcrf`` instead)."""
    names = sorted(n for n in _modules() if not n.endswith(".__main__"))
    code = "import importlib, sys\nfor n in sys.argv[1:]:\n    importlib.import_module(n)\n"
    proc = subprocess.run([sys.executable, "-c", code, *names], capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    proc = subprocess.run([sys.executable, "-m", "pystanfldcrf", "--help"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and "usage: pystanfldcrf" in proc.stdout, proc.stderr


def _within(name: str, prefixes: tuple[str, ...]) -> bool:
    return any(name == p or name.startswith(p + ".") for p in prefixes)


def core_modules(modules) -> list[str]:
    return sorted(m for m in modules if not _within(m, EXPERIMENTS + APPLICATIONS))


def _named_modules(path: Path) -> set[str]:
    """Module names written as string constants (``"pystanfldcrf.x.y"`` or
    ``"pystanfldcrf.x.y:Name"``): the run-time imports a registry makes."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if (isinstance(node, ast.Constant) and isinstance(node.value, str)
                and re.fullmatch(r"pystanfldcrf(\.\w+)+(:\w+)?", node.value)):
            out.add(node.value.split(":")[0])
    return out


def direction_violations() -> list[str]:
    """Each import of an experiment module by a core module, as "core -> experiment"."""
    modules = _modules()
    graph = import_graph()
    bad = []
    for name in core_modules(modules):
        targets = graph[name] | _named_modules(modules[name])
        bad += [f"{name} -> {t}" for t in sorted(targets) if _within(t, EXPERIMENTS)]
    return bad


def test_the_core_imports_nothing_from_the_experiments():
    modules = _modules()
    core = core_modules(modules)
    # the split is real: estimators, inference, features, evaluation are core
    assert {"pystanfldcrf.model", "pystanfldcrf.inference", "pystanfldcrf.features",
            "pystanfldcrf.evaluation.protocol", "pystanfldcrf.toolchain"} <= set(core)
    assert any(_within(m, EXPERIMENTS) for m in modules)
    assert direction_violations() == []


def script_path_uses(path: Path) -> list[str]:
    """Where a file edits ``sys.path`` or loads a file as a module (line: what)."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Attribute) and node.attr == "path" and (
                isinstance(node.value, ast.Name) and node.value.id == "sys"):
            found.append(f"{node.lineno}: sys.path")
        if (isinstance(node, ast.Attribute)
                and node.attr in ("spec_from_file_location", "SourceFileLoader", "run_path")):
            found.append(f"{node.lineno}: {node.attr}")
    return found


def test_no_module_imports_a_script_through_sys_path():
    """No file of the package, the tests or the benchmarks edits (or reads) ``sys.path`` or
    loads a file as a module, and no package module or test imports a script of
    benchmarks/ by its bare name: studies are modules of their experiment."""
    bad = []
    for top in SCRIPT_CHECKED:
        for path in sorted((ROOT / top).rglob("*.py")):
            bad += [f"{path.relative_to(ROOT)}:{u}" for u in script_path_uses(path)]
    assert bad == [], bad
    scripts = {p.stem for p in (ROOT / "benchmarks").glob("*.py")}
    for top in ("pystanfldcrf", "features", "tests"):
        for path in sorted((ROOT / top).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text())):
                names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                         [node.module or ""] if isinstance(node, ast.ImportFrom)
                         and node.level == 0 else [])
                hit = {n.split(".")[0] for n in names} & scripts
                assert not hit, f"{path.relative_to(ROOT)}:{node.lineno} imports script {hit}"


# ------------------------------------------------------------ the checker itself
def test_the_script_check_sees_sys_path_edits_and_file_loads(tmp_path):
    p = tmp_path / "m.py"
    p.write_text("import sys\nsys.path.insert(0, 'x')\n")
    assert script_path_uses(p) == ["2: sys.path"]
    p.write_text("import importlib.util\nimportlib.util.spec_from_file_location('a', 'a.py')\n")
    assert script_path_uses(p) == ["2: spec_from_file_location"]
    p.write_text("import sys\nprint(sys.argv)\n")
    assert script_path_uses(p) == []


def test_the_direction_check_sees_an_import_and_a_registry_string(tmp_path, monkeypatch):
    monkeypatch.setitem(globals(), "SOURCES", _write(tmp_path, {
        "__init__.py": "", "core.py": "from pystanfldcrf.experiments.x import f\n",
        "reg.py": "FAMILIES = {'x': 'pystanfldcrf.experiments.x:Family'}\n",
        "cli/__init__.py": "import pystanfldcrf.experiments.x\n",
        "experiments/__init__.py": "", "experiments/x.py": "from pystanfldcrf import core\n"}))
    assert direction_violations() == ["pystanfldcrf.core -> pystanfldcrf.experiments.x",
                                      "pystanfldcrf.reg -> pystanfldcrf.experiments.x"]

def _write(root: Path, files: dict[str, str]) -> dict[str, Path]:
    for rel, text in files.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    return {"pystanfldcrf": root}


@pytest.mark.parametrize("files, expected", [
    ({"__init__.py": "", "a.py": "from pystanfldcrf import b\n", "b.py": "import math\n"},
     None),
    # a lazy import inside a function still closes the loop
    ({"__init__.py": "", "a.py": "from . import b\n",
      "b.py": "def f():\n    from pystanfldcrf.a import x\n    return x\n"},
     ["pystanfldcrf.a", "pystanfldcrf.b", "pystanfldcrf.a"]),
    # relative import two levels up, through a name of a module
    ({"__init__.py": "", "a.py": "from .sub.c import y\n", "sub/__init__.py": "",
      "sub/c.py": "from ..a import z\n"},
     ["pystanfldcrf.a", "pystanfldcrf.sub.c", "pystanfldcrf.a"]),
    # import_module with a literal name counts; TYPE_CHECKING blocks do not
    ({"__init__.py": "", "a.py": "import importlib\nimportlib.import_module('pystanfldcrf.b')\n",
      "b.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from . import a\n"},
     None),
    ({"__init__.py": "", "a.py": "import importlib\nimportlib.import_module('pystanfldcrf.b')\n",
      "b.py": "try:\n    import pystanfldcrf.a\nexcept ImportError:\n    pass\n"},
     ["pystanfldcrf.a", "pystanfldcrf.b", "pystanfldcrf.a"]),
    # a name from a package's __init__ is an edge to the package
    ({"__init__.py": "from .m import M\n", "m.py": "from pystanfldcrf import VERSION\n"},
     ["pystanfldcrf", "pystanfldcrf.m", "pystanfldcrf"]),
])
def test_the_checker_finds_circles(tmp_path, monkeypatch, files, expected):
    monkeypatch.setitem(globals(), "SOURCES", _write(tmp_path, files))
    assert find_cycle(import_graph()) == expected
