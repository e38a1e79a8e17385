"""The package's import structure: layers that only look down, no import cycles, a light ``import idcontrol``.

Every module under ``idcontrol/`` is parsed with :mod:`ast` (nothing is imported), and
each ``import`` / ``from ... import`` of the package's own modules -- at module level
and inside functions alike, absolute or relative -- becomes an edge of the module
graph.  A module may import from its own layer and the layers below it, never from a
layer above; and the graph has no cycle (an import inside a function does not fail
at import time, but it is the same dependency, and it is how a cycle goes unseen).

Imports only resolvable at run time (``importlib.import_module`` with a computed name,
as the lazy ``idcontrol/__init__.py`` does) are not edges.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

# The layers, lowest first.  A module's layer is that of its first name under ``idcontrol``
# (``idcontrol.models.spectra`` -> ``models``).  A new top-level module or subpackage goes in one row.
LAYERS = [
    # layer             modules and subpackages
    ("foundations",     {"errors", "config", "storage", "registry", "envs", "signals", "data", "task", "reference",
                         "validation", "window"}),
    ("models",          {"models", "evaluation", "plotting", "spectra"}),
    ("estimation",      {"estimation"}),    # state estimators on models; control may build on them, not they on it
    ("control",         {"control"}),
    ("closed loop",     {"closed_loop", "experiment", "verdict"}),
    ("learning",        {"learning"}),
    ("results",         {"results", "benchmark", "provenance"}),
    ("report",          {"report"}),
    ("entry points",    {"speed", "scenarios", "commands"}),
    ("cli",             {"cli"}),
    ("package root",    {""}),          # idcontrol/__init__.py, the lazy public facade: nothing imports it
]

#: third-party libraries that only the code paths needing them may load
HEAVY = ("casadi", "osqp", "control", "pysindy", "pykoopman", "torch", "sklearn", "matplotlib")

PACKAGE = "idcontrol"
ROOT = Path(__file__).resolve().parents[1] / PACKAGE
LAYER_OF = {key: i for i, (_, keys) in enumerate(LAYERS) for key in keys}


@dataclass(frozen=True)
class Edge:
    """``source`` imports ``target`` at ``path:line``."""

    source: str
    target: str
    path: str
    line: int

    def where(self) -> str:
        return f"{self.path}:{self.line}"


def module_files() -> dict[str, Path]:
    """Dotted module name -> file, for every module of the package."""
    files = {}
    for path in sorted(ROOT.rglob("*.py")):
        parts = path.relative_to(ROOT.parent).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        files[".".join(parts)] = path
    return files


def imports_of(name: str, path: Path, modules: set[str]) -> list[Edge]:
    """The package-internal imports of one module file, resolved to the modules they load."""
    return parse_imports(name, path.read_text(), str(path.relative_to(ROOT.parent)), modules,
                         is_package=path.name == "__init__.py")


def parse_imports(name: str, source: str, rel: str, modules: set[str], *, is_package: bool = False) -> list[Edge]:
    """The package-internal imports in ``source``, the text of module ``name`` (file ``rel``)."""
    package = name if is_package else name.rpartition(".")[0]
    edges = []
    for node in ast.walk(ast.parse(source, filename=rel)):
        targets = []
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            # ``from pkg import sub`` loads the submodule pkg.sub; ``from mod import name`` loads mod
            targets = [f"{module}.{a.name}" if f"{module}.{a.name}" in modules else module for a in node.names]
        for target in targets:
            if target != PACKAGE and not target.startswith(PACKAGE + "."):
                continue
            # ``import idcontrol.a.b`` with no file a/b.py (a name inside a): the longest module prefix
            while target not in modules and "." in target:
                target = target.rpartition(".")[0]
            edge = Edge(name, target, rel, node.lineno)
            if target != name and edge not in edges:         # ``from m import a, b``: one edge
                edges.append(edge)
    return edges


def layer_key(module: str) -> str:
    """``idcontrol.models.spectra`` -> ``models``; the package root -> ``""``."""
    return module.split(".")[1] if "." in module else ""


@pytest.fixture(scope="module")
def graph() -> list[Edge]:
    files = module_files()
    return [e for name, path in files.items() for e in imports_of(name, path, set(files))]


def test_every_module_has_a_layer():
    missing = sorted({layer_key(m) for m in module_files()} - set(LAYER_OF))
    assert not missing, (f"modules or subpackages of idcontrol with no row in the LAYERS table of "
                         f"{Path(__file__).name}: {missing}; add each to the layer it belongs to")


def test_no_module_imports_from_a_higher_layer(graph):
    bad = []
    for e in graph:
        src, dst = LAYER_OF.get(layer_key(e.source)), LAYER_OF.get(layer_key(e.target))
        if src is not None and dst is not None and dst > src:
            bad.append(f"{e.where()}: {e.source} imports {e.target}: from layer {LAYERS[src][0]!r} "
                       f"up to layer {LAYERS[dst][0]!r}")
    assert not bad, "imports reaching up the layers:\n  " + "\n  ".join(bad)


def find_cycles(edges: list[Edge]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan), each sorted."""
    succ: dict[str, set[str]] = {}
    for e in edges:
        succ.setdefault(e.source, set()).add(e.target)
        succ.setdefault(e.target, set())
    index, low, stack, on_stack, comps = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(succ[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                comps.append(sorted(comp))

    for v in sorted(succ):
        if v not in index:
            visit(v)
    return sorted(comps)


def test_find_cycles_finds_a_cycle_and_nothing_else():
    edges = [Edge("a", "b", "a.py", 1), Edge("b", "c", "b.py", 1), Edge("c", "a", "c.py", 1),
             Edge("c", "d", "c.py", 2), Edge("d", "e", "d.py", 1)]
    assert find_cycles(edges) == [["a", "b", "c"]]
    assert find_cycles(edges[:2] + edges[3:]) == []


def test_no_import_cycles(graph):
    messages = []
    for comp in find_cycles(graph):
        inside = [e for e in graph if e.source in comp and e.target in comp]
        messages.append(f"cycle between {', '.join(comp)}:\n    "
                        + "\n    ".join(f"{e.where()}: {e.source} imports {e.target}" for e in inside))
    assert not messages, "import cycles:\n  " + "\n  ".join(messages)


def test_the_walk_sees_function_level_and_relative_imports():
    # the facts the tests above stand on: relative and absolute imports, at module level and
    # inside functions, are edges to the module they load (a submodule when one is named)
    modules = set(module_files())
    src = ("from ..errors import DataError\n"
           "import numpy as np\n"
           "def f():\n"
           "    from ..control import make_controller\n"
           "    from .. import signals\n"
           "    import idcontrol.models.sindyc\n"
           "    from . import episodic\n")
    probe = parse_imports("idcontrol.learning.probe", src, "idcontrol/learning/probe.py", modules)
    assert [(e.target, e.line) for e in probe] == [("idcontrol.errors", 1), ("idcontrol.control", 4),
                                                    ("idcontrol.signals", 5), ("idcontrol.models.sindyc", 6),
                                                    ("idcontrol.learning.episodic", 7)]
    init = parse_imports("idcontrol.learning", "from .online import run_online\n", "idcontrol/learning/__init__.py",
                         modules, is_package=True)
    assert [e.target for e in init] == ["idcontrol.learning.online"]


def test_import_idcontrol_loads_no_heavy_library():
    code = ("import sys, idcontrol; "
            f"print(' '.join(m for m in {HEAVY!r} if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    loaded = out.stdout.split()
    assert not loaded, f"import idcontrol loaded {loaded}; these load lazily, inside the functions that need them"
