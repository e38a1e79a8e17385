"""A plant's facts live in its PlantSpec: no module above ``envs/`` keeps a table of them or branches on a name.

The experiment, the benchmark, the speed suite and the stress test read a plant's state
scales, signal defaults, excitation mode and default task from
:class:`~idcontrol.envs.PlantSpec`, and a task's start from the task (``Task.x0``).  The
scan below parses every module of the package with :mod:`ast` (nothing is imported) and
fails, naming the file and line, on a registered plant name used as a fact's key: compared
with (``plant == "pendulum"``, ``plant in ("cart", ...)``, ``task.startswith("cart")``), as a
dict key or ``dict(cart=...)`` keyword, looked up (``SCALES["cart"]``, ``SCALES.get("cart")``)
or as an entry of a list, tuple or set literal.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import idcontrol as ic

ROOT = Path(__file__).resolve().parents[1] / "idcontrol"

#: not scanned: the plants' own package (a plant's file holds its facts)
EXCLUDED_DIRS = ("envs",)
SCANNED_IN_EXCLUDED = ()

#: Configuration defaults may name a plant: a configuration dataclass's field defaults (any
#: class-level annotated assignment) and these top-level definitions, each a default
#: configuration (file -> names of the functions or constants).
DEFAULT_CONFIGURATIONS = {
    "benchmark/config.py": {"default_config", "_DEFAULT_GRID"},     # the default and the smoke grid
    "speed/config.py": {"SMOKE"},                                   # the speed suite's reduced run
    "speed/grid.py": {"grid_config"},                               # the speed suite's tiny grid
    "scenarios/__init__.py": {"SCENARIOS"},     # scenario names ("cart", "pendulum"), which happen to be plants'
}


def scanned_files() -> list[Path]:
    files = []
    for path in sorted(ROOT.rglob("*.py")):
        rel = path.relative_to(ROOT).as_posix()
        if rel.split("/")[0] in EXCLUDED_DIRS and rel not in SCANNED_IN_EXCLUDED:
            continue
        files.append(path)
    return files


def _names_in(node, plants) -> list[str]:
    """Plant names that are ``node`` itself or the entries of a list / tuple / set literal ``node``."""
    if isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value in plants:
        return [node.value]
    if isinstance(node, (ast.Tuple, ast.List, ast.Set)):
        return [n for e in node.elts for n in _names_in(e, plants)]
    return []


#: methods whose first argument is compared with or looked up: ``name.startswith("cart")``, ``table.get("cart")``
_LOOKUPS = {"startswith": "compared with", "endswith": "compared with", "get": "a subscript"}


class PlantNames(ast.NodeVisitor):
    """Collects (line, how, name) for every use of a plant name as a key of a fact."""

    def __init__(self, plants, allowed_defs):
        self.plants, self.allowed_defs = set(plants), set(allowed_defs)
        self.found: list[tuple[int, str, str]] = []
        self._depth = 0

    def _add(self, node, how, names):
        self.found.extend((node.lineno, how, n) for n in names)

    def _top_level(self, node, name):
        if self._depth == 0 and name in self.allowed_defs:
            return          # a default configuration: may name plants
        self._depth += 1
        self.generic_visit(node)
        self._depth -= 1

    def visit_FunctionDef(self, node):
        self._top_level(node, node.name)

    visit_AsyncFunctionDef = visit_FunctionDef

    def visit_ClassDef(self, node):
        self._depth += 1
        for stmt in node.body:
            if isinstance(stmt, ast.AnnAssign):
                continue    # a field default of a configuration dataclass
            self.visit(stmt)
        self._depth -= 1

    def visit_Assign(self, node):
        names = [t.id for t in node.targets if isinstance(t, ast.Name)]
        if self._depth == 0 and any(n in self.allowed_defs for n in names):
            return
        self.generic_visit(node)

    def visit_AnnAssign(self, node):
        if self._depth == 0 and isinstance(node.target, ast.Name) and node.target.id in self.allowed_defs:
            return
        self.generic_visit(node)

    def visit_Compare(self, node):
        for operand in [node.left, *node.comparators]:
            names = _names_in(operand, self.plants)
            self._add(node, "compared with", names)
            if not names:
                self.visit(operand)

    def visit_Dict(self, node):
        self._add(node, "a dict key", [n for k in node.keys if k is not None for n in _names_in(k, self.plants)])
        for v in node.values:
            self.visit(v)
        for k in node.keys:
            if k is not None and not _names_in(k, self.plants):
                self.visit(k)

    def visit_Call(self, node):
        if isinstance(node.func, ast.Name) and node.func.id == "dict":
            self._add(node, "a dict(...) key", [kw.arg for kw in node.keywords if kw.arg in self.plants])
        elif isinstance(node.func, ast.Attribute) and node.func.attr in _LOOKUPS and node.args:
            self._add(node, _LOOKUPS[node.func.attr], _names_in(node.args[0], self.plants))
        self.generic_visit(node)

    def visit_Subscript(self, node):
        self._add(node, "a subscript", _names_in(node.slice, self.plants))
        self.generic_visit(node)

    def _collection(self, node):
        names = _names_in(node, self.plants)
        self._add(node, "a table entry", names)
        for e in node.elts:
            if not _names_in(e, self.plants):
                self.visit(e)

    visit_List = visit_Tuple = visit_Set = _collection


def plant_name_uses(source: str, rel: str, plants) -> list[str]:
    """``"rel:line: 'name' as ..."`` for each use of a plant name as a fact's key in ``source``."""
    visitor = PlantNames(plants, DEFAULT_CONFIGURATIONS.get(rel, ()))
    visitor.visit(ast.parse(source, filename=rel))
    seen, out = set(), []
    for line, how, name in sorted(visitor.found):
        item = f"{rel}:{line}: {name!r} {how}"
        if item not in seen:
            seen.add(item)
            out.append(item)
    return out


def test_no_module_above_the_plants_names_a_plant_in_its_logic_or_its_tables():
    plants = set(ic.envs.PLANTS)
    found = [use for path in scanned_files()
             for use in plant_name_uses(path.read_text(), path.relative_to(ROOT).as_posix(), plants)]
    assert not found, ("plant facts belong in the plant's PlantSpec (envs/) and a task's start in its preset "
                       "(Task.x0); found plant names used as keys:\n" + "\n".join(found))


@pytest.mark.parametrize("source, expected", [
    ("if plant == 'pendulum':\n    pass\n", ["m.py:1: 'pendulum' compared with"]),
    ("ok = plant in ('cart', 'other')\n", ["m.py:1: 'cart' compared with"]),
    ("SCALES = {'cart': (30.0, 10.0)}\n", ["m.py:1: 'cart' a dict key"]),
    ("SCALES = dict(cart=(30.0, 10.0))\n", ["m.py:1: 'cart' a dict(...) key"]),
    ("def f(t):\n    return t['pendulum']\n", ["m.py:2: 'pendulum' a subscript"]),
    ("x = SCALES.get('cart', 1.0)\n", ["m.py:1: 'cart' a subscript"]),
    ("p = 'cart' if task.startswith('cart') else 'other'\n", ["m.py:1: 'cart' compared with"]),
    ("PLANTS = ['cart', 'pendulum']\n", ["m.py:1: 'cart' a table entry", "m.py:1: 'pendulum' a table entry"]),
    ("env = make_env('cart')\nx = 'cart'\n", []),                              # naming one to make it: no fact
    ("@dataclass\nclass C:\n    plants: tuple = ('cart',)\n", []),              # a configuration default
    ("def default_config():\n    return C(plants=('cart',))\n", []),           # an allowed default configuration
])
def test_the_scan_finds_each_kind_of_use_and_allows_configuration_defaults(source, expected):
    rel = "m.py"
    DEFAULT_CONFIGURATIONS[rel] = {"default_config"}
    try:
        assert plant_name_uses(source, rel, {"cart", "pendulum"}) == expected
    finally:
        del DEFAULT_CONFIGURATIONS[rel]
