"""The documentation's promises: CI runs the README's test command, and the API reference covers the public API."""

import importlib.util
import re
import sys
import types
from pathlib import Path

import pytest

import idcontrol

ROOT = Path(__file__).resolve().parents[1]


def _readme_commands() -> list[str]:
    readme = (ROOT / "README.md").read_text()
    block = re.search(r"<!-- quick-start.*?-->\s*```bash\n(.*?)```\s*<!-- /quick-start -->", readme, re.S)
    assert block, "README.md: expected the quick-start block between <!-- quick-start --> markers"
    return [line for line in block.group(1).splitlines() if line.strip() and not line.startswith("#")]


def test_ci_runs_exactly_the_readme_test_command():
    benchmark, checks = _readme_commands()
    assert "idcontrol benchmark" in benchmark
    ci = [line for line in (ROOT / ".ci" / "run").read_text().splitlines() if line.startswith("python3 -m venv")]
    assert len(ci) == 1, ".ci/run: expected one command line starting 'python3 -m venv'"
    # CI installs quietly; otherwise the two are the same command.
    assert ci[0].replace("pip install -q ", "pip install ") == checks
    for step in ("ruff check", "sphinx-build", "-W", "python -m pytest -q"):
        assert step in checks


@pytest.fixture(scope="module")
def conf() -> types.ModuleType:
    pytest.importorskip("sphinx", reason="the docs extra is not installed")
    spec = importlib.util.spec_from_file_location("idcontrol_docs_conf", ROOT / "docs" / "conf.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    try:
        spec.loader.exec_module(module)
    finally:
        del sys.modules[spec.name]
    return module


def test_api_reference_documents_every_public_name_once(conf):
    pages, documented = conf.collect_api()
    names = [name for _, sections in pages for section in sections for name in section.names + section.constants]
    assert len(names) == len(set(names))
    top = {name for page, sections in pages if page == "idcontrol" for name in sections[0].names}
    for name in idcontrol.__all__:
        obj = getattr(idcontrol, name)
        if not isinstance(obj, types.ModuleType) and not conf._is_constant(obj):
            assert f"idcontrol.{name}" in top, name
    # every public subpackage has a page, and each object appears under one name only
    assert {"idcontrol.signals", "idcontrol.control", "idcontrol.learning"} <= {page for page, _ in pages}
    objects = [id(conf._lookup(name)) for name in names if not conf._is_constant(conf._lookup(name))]
    assert len(objects) == len(set(objects))


def test_gymnasium_markdown_in_docstrings_becomes_rst(conf):
    lines = ["## Observation Space", "| index | unit |", "|---|---|", "| 0 | m |", "",
             "Terminated when |x| > 3, not in ``|x|``."]
    out = conf.markdown_to_rst(lines)
    assert ".. rubric:: Observation Space" in out
    assert ".. list-table::" in out and "   * - index" in out and "   * - 0" in out
    assert out[-1] == r"Terminated when \|x\| > 3, not in ``|x|``."
