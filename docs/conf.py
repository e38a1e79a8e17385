"""Sphinx configuration for idcontrol's documentation.

The API reference is generated here, at build time, from the package itself: every name in
``idcontrol.__all__`` and in the ``__all__`` of each public subpackage and module (public: no
leading underscore), each object documented once, under the shortest public name it has. No
list of module files is kept by hand, so moving code between modules moves its documentation
with it, and a name that disappears from the package disappears from the reference.

References written in the hand-written pages (``{py:func}`idcontrol.identify``` and the like)
must resolve: a reference to an ``idcontrol`` name that is not documented is a warning, and
``sphinx-build -W`` makes it an error.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import re
import types
from dataclasses import dataclass, field
from pathlib import Path

from sphinx.util import logging

import idcontrol

DOCS = Path(__file__).resolve().parent
API = DOCS / "api"
PACKAGE = "idcontrol"

project = "idcontrol"
author = "idcontrol contributors"
copyright = "idcontrol contributors"
release = idcontrol.__version__
version = release

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build", "build", "Thumbs.db", ".DS_Store"]
root_doc = "index"

myst_enable_extensions = ["colon_fence", "dollarmath"]
myst_heading_anchors = 3

napoleon_google_docstring = False
napoleon_numpy_docstring = True
napoleon_use_rtype = False
napoleon_use_ivar = True

# The tables link to the entries on the same page; no page per object (a few pages build fast).
autosummary_generate = False
autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_member_order = "bysource"
autodoc_typehints = "none"
autoclass_content = "both"
templates_path = ["_templates"]
# Shapes in type fields ("(n_steps, n_x) array") are read as names; n_x is an attribute of
# several classes, which is ambiguous, not broken.
suppress_warnings = ["ref.python"]

html_theme = "furo"
html_title = f"idcontrol {release}"
html_static_path: list[str] = []


# --------------------------------------------------------------------------- the API pages


@dataclass
class Section:
    """One module's part of an API page: its docstring, its classes and functions, its constants."""

    module: str
    names: list[str] = field(default_factory=list)
    constants: list[str] = field(default_factory=list)


def _public_modules(package: types.ModuleType) -> list[str]:
    """Names of the public modules directly inside ``package`` (no leading underscore), sorted."""
    return sorted(f"{package.__name__}.{info.name}" for info in pkgutil.iter_modules(package.__path__)
                  if not info.name.startswith("_"))


def _exported(module: types.ModuleType) -> list[str]:
    """The names a module offers: its ``__all__``, or else what it defines without a leading underscore."""
    if hasattr(module, "__all__"):
        return list(module.__all__)
    return [name for name, obj in vars(module).items()
            if not name.startswith("_") and (inspect.isclass(obj) or inspect.isfunction(obj))
            and getattr(obj, "__module__", None) == module.__name__]


def _key(obj) -> int | tuple:
    """Identity of a documented object: two names of one object are documented once.

    Small immutable values (numbers, strings) are shared by unrelated names, so they are told
    apart by name as well.
    """
    if isinstance(obj, (int, float, complex, str, bytes, bool, type(None))):
        return (id(obj), object())
    return id(obj)


def _is_constant(obj) -> bool:
    return not (inspect.isclass(obj) or callable(obj))


def collect_api() -> tuple[list[tuple[str, list[Section]]], dict[int, str]]:
    """Walk the package: one page per public top-level module, one section per module inside it.

    Returns the pages (``(page module, sections)``) and, for every documented object, the
    public name it is documented under (used to resolve references to its other names).
    """
    top = importlib.import_module(PACKAGE)
    documented: dict[int, str] = {}
    pages: list[tuple[str, list[Section]]] = []

    def take(module: types.ModuleType, section: Section) -> None:
        for name in _exported(module):
            obj = getattr(module, name)
            if isinstance(obj, types.ModuleType) or _key(obj) in documented:
                continue
            documented[_key(obj)] = f"{module.__name__}.{name}"
            (section.constants if _is_constant(obj) else section.names).append(f"{module.__name__}.{name}")

    top_section = Section(PACKAGE)
    take(top, top_section)
    pages.append((PACKAGE, [top_section]))
    for modname in _public_modules(top):
        module = _import(modname)
        if module is None:
            continue
        sections = [Section(modname)]
        take(module, sections[0])
        if hasattr(module, "__path__"):
            for subname in _public_modules(module):
                sub = _import(subname)
                if sub is not None:
                    sections.append(Section(subname))
                    take(sub, sections[-1])
        pages.append((modname, sections))
    return pages, documented


def _import(modname: str) -> types.ModuleType | None:
    """Import a module; None (and a note) when it needs an optional library that is not installed.

    A module of an optional extra (``render``, ``peers``, ...) may import its library at the top;
    the docs are built without the extras. Any other import error is a broken package and fails
    the build.
    """
    try:
        return importlib.import_module(modname)
    except ModuleNotFoundError as exc:
        if exc.name is None or exc.name.split(".")[0] == PACKAGE:
            raise
        print(f"docs: {modname} left out of the API reference: it needs {exc.name!r}, which is not installed")
        return None


def _lookup(target: str):
    """The object a dotted ``idcontrol`` name points to, or None."""
    parts = target.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        try:
            for attr in parts[i:]:
                obj = getattr(obj, attr)
        except AttributeError:
            return None
        return obj
    return None


def _underline(title: str, char: str) -> str:
    return f"{title}\n{char * len(title)}\n"


_KINDS = {"autofunction": "Functions", "autoclass": "Classes", "autoexception": "Exceptions and warnings"}


def render_page(page: str, sections: list[Section]) -> str:
    """The reStructuredText of one API page: per module, a table per kind, then the entries."""
    lines = [_underline(f"``{page}``", "="), ""]
    for i, section in enumerate(sections):
        if i:
            lines += [_underline(f"``{section.module}``", "-"), ""]
        lines += [f".. automodule:: {section.module}", "   :no-members:", ""]
        lines += [f".. currentmodule:: {section.module}", ""]
        by_kind = {kind: [name for name in section.names if _directive(_lookup(name)) == kind] for kind in _KINDS}
        for kind, names in by_kind.items():
            if names:
                lines += [f".. rubric:: {_KINDS[kind]}", "", ".. autosummary::", "   :nosignatures:", ""]
                lines += [f"   {name.rsplit('.', 1)[1]}" for name in names] + [""]
        if section.constants:
            lines += [".. rubric:: Constants and registries", ""]
        for name in section.constants:
            lines += [f".. py:data:: {name}", "", f"   {describe_constant(_lookup(name))}", ""]
        for kind, names in by_kind.items():
            lines += [line for name in names for line in (f".. {kind}:: {name}", "")]
    return "\n".join(lines)


def _directive(obj) -> str:
    if inspect.isclass(obj):
        return "autoexception" if issubclass(obj, BaseException) else "autoclass"
    return "autofunction"


def describe_constant(value) -> str:
    """One line of reStructuredText for a module-level constant (a registry: its keys)."""
    if isinstance(value, dict):
        keys = ", ".join(f"``{key}``" for key in value) or "none"
        return f"A ``dict`` of {len(value)} entries; keys: {keys}."
    if isinstance(value, (list, tuple, set, frozenset)):
        return f"A ``{type(value).__name__}`` of {len(value)} entries."
    text = repr(value)
    return f"``{text}``" if len(text) <= 80 else f"A ``{type(value).__name__}``."


def render_index(pages: list[tuple[str, list[Section]]]) -> str:
    lines = [_underline("API reference", "="), "",
             "Generated from the package at build time: the names of ``idcontrol.__all__`` first, then each",
             "public subpackage and module with the names of its ``__all__`` that are not documented already",
             "(each object appears once, under its shortest public name). The usual entry points are",
             ":func:`idcontrol.make_env`, :func:`idcontrol.collect`, :func:`idcontrol.identify`,",
             ":func:`idcontrol.evaluate_model`, :class:`idcontrol.Task`, :func:`idcontrol.make_controller`",
             "and :func:`idcontrol.run_closed_loop`.", "",
             ".. toctree::", "   :maxdepth: 1", ""]
    lines += [f"   {page}" for page, _ in pages]
    return "\n".join(lines) + "\n"


def _write(path: Path, text: str) -> None:
    # Unchanged files are left alone so that an incremental build rereads only what changed.
    if not path.exists() or path.read_text() != text:
        path.write_text(text)


def write_api() -> dict[int, str]:
    API.mkdir(exist_ok=True)
    pages, documented = collect_api()
    wanted = {"index.rst"} | {f"{page}.rst" for page, _ in pages}
    for stale in API.glob("*.rst"):
        if stale.name not in wanted:
            stale.unlink()
    _write(API / "index.rst", render_index(pages))
    for page, sections in pages:
        _write(API / f"{page}.rst", render_page(page, sections))
    return documented


#: For every documented object, the name it is documented under (filled when the build starts).
DOCUMENTED: dict[int, str] = {}


def _write_api_pages(app) -> None:
    DOCUMENTED.clear()
    DOCUMENTED.update(write_api())


# ------------------------------------------------------------------- references into the API

log = logging.getLogger(__name__)


def resolve_alias(app, env, node, contnode):
    """Resolve a reference to another name of a documented object; warn on a broken one in the pages.

    ``idcontrol.data.Trajectory`` and ``idcontrol.Trajectory`` are one class, documented under
    the second name: a reference to either goes there. A reference written in a hand-written page
    to an ``idcontrol`` name that is documented under no name is reported as a warning.
    """
    if node.get("refdomain") != "py":
        return None
    target = node.get("reftarget", "")
    if target != PACKAGE and not target.startswith(PACKAGE + "."):
        return None
    obj = _lookup(target)
    if isinstance(obj, types.ModuleType):
        documented = obj.__name__
    elif obj is not None and _key(obj) in DOCUMENTED:
        documented = DOCUMENTED[_key(obj)]
    else:
        documented = None
    if documented is not None and documented != target:
        domain = env.get_domain("py")
        for role in (node["reftype"], "obj"):
            found = domain.resolve_xref(env, node["refdoc"], app.builder, role, documented, node, contnode)
            if found is not None:
                return found
    if not node.get("refdoc", "").startswith("api/"):
        log.warning("reference to %r: no such idcontrol name is documented", target,
                    location=node, type="idcontrol", subtype="ref")
    return None


# ------------------------------------------------------------------------------ docstrings

_HEADING = re.compile(r"^(\s*)#{2,4} (.+?)\s*$")
_TABLE_ROW = re.compile(r"^(\s*)\|(.*)\|\s*$")
_TABLE_RULE = re.compile(r"^\s*\|[\s:|-]+\|\s*$")
# |x| in prose means an absolute value; in reStructuredText it would be a substitution.
_BARS = re.compile(r"(?<![|\w`\\])\|(?=[^|\s`])([^|`\n]*?[^|\s`\\])\|(?![|\w`])")


def _table(rows: list[list[str]], indent: str) -> list[str]:
    out = [f"{indent}.. list-table::", f"{indent}   :header-rows: 1", ""]
    for row in rows:
        for i, cell in enumerate(row):
            out.append(f"{indent}   {'*' if i == 0 else ' '} - {cell or ' '}")
    return out + [""]


def markdown_to_rst(lines: list[str]) -> list[str]:
    """Rewrite the Gymnasium-style Markdown that the plants' docstrings use into reStructuredText.

    The plants follow Gymnasium's docstring layout (``## Action Space`` headings, pipe tables),
    which is Markdown; the rest of the package writes numpydoc. Headings become rubrics, pipe
    tables list tables, and ``|x|`` in prose (an absolute value) is escaped.
    """
    out: list[str] = []
    i = 0
    while i < len(lines):
        line = lines[i]
        heading = _HEADING.match(line)
        row = _TABLE_ROW.match(line)
        if heading:
            out += [f"{heading.group(1)}.. rubric:: {heading.group(2)}", ""]
            i += 1
            if i < len(lines) and lines[i].strip():
                continue
        elif row and i + 1 < len(lines) and _TABLE_RULE.match(lines[i + 1]):
            rows = []
            while i < len(lines) and _TABLE_ROW.match(lines[i]):
                if not _TABLE_RULE.match(lines[i]):
                    rows.append([cell.strip() for cell in _TABLE_ROW.match(lines[i]).group(2).split("|")])
                i += 1
            if out and out[-1].strip():
                out.append("")
            out += _table(rows, row.group(1))
        else:
            # Only outside ``literals``, where a bar is a bar.
            parts = re.split(r"(``.*?``)", line)
            out.append("".join(part if part.startswith("``") else _BARS.sub(r"\|\1\|", part) for part in parts))
            i += 1
    return out


def _join_wrapped_names(lines: list[str]) -> list[str]:
    """Join a numpydoc parameter line that lists names over two lines (``a, b,`` / ``c``)."""
    out: list[str] = []
    for line in lines:
        if (out and out[-1].rstrip().endswith(",") and line.strip() and ":" not in out[-1]
                and len(out[-1]) - len(out[-1].lstrip()) == len(line) - len(line.lstrip())
                and re.fullmatch(r"[\w, ]+,", out[-1].strip())):
            out[-1] = f"{out[-1].rstrip()} {line.strip()}"
        else:
            out.append(line)
    return out


def _foreign_docstring(name: str, obj) -> bool:
    """True when a member has no docstring of its own and would show one inherited from outside."""
    if getattr(obj, "__doc__", None) is None and not inspect.isfunction(obj):
        return False
    owner_name, _, attr = name.rpartition(".")
    owner = _lookup(owner_name)
    if not inspect.isclass(owner) or attr in vars(owner) and getattr(vars(owner)[attr], "__doc__", None):
        return False
    for cls in owner.__mro__:
        member = vars(cls).get(attr)
        if member is not None and getattr(member, "__doc__", None):
            return not cls.__module__.startswith(PACKAGE)
    return False


def process_docstring(app, what, name, obj, options, lines):
    if what in ("method", "attribute", "property") and _foreign_docstring(name, obj):
        lines[:] = []
        return
    lines[:] = markdown_to_rst(_join_wrapped_names(lines))


def setup(app):
    # Before the sources are read, so that the generated pages are among them.
    app.connect("builder-inited", _write_api_pages)
    app.connect("missing-reference", resolve_alias)
    # Before napoleon (priority 500), which reads the numpydoc sections.
    app.connect("autodoc-process-docstring", process_docstring, priority=400)
    return {"parallel_read_safe": True}

