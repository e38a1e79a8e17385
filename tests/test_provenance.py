"""Provenance: every row names the code that produced it, and rows from other code are not silently reused."""

import dataclasses
import json
import shutil
import subprocess
from pathlib import Path

import pytest

from idcontrol.benchmark import BenchmarkConfig, load_results, run_benchmark
from idcontrol.config import from_mapping
from idcontrol.provenance import Provenance, code_fingerprint, current_provenance, source_hash
from idcontrol.report import write_report
from idcontrol.results import RESULTS_FILE, StaleResultsError, read_results

OLD_ROWS = Path(__file__).resolve().parent / "data" / "results_before_schema.jsonl"
GRID = dict(plants=["cart"], identifiers=["dmdc"], controllers=["lqr"], seeds=1, conditions=[{"name": "nominal"}],
            plant_options={"cart": {"n_steps": 30}}, evaluate=False, save_trajectories=False)


def _package(tmp_path) -> Path:
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "a.py").write_text("x = 1\n")
    (pkg / "sub").mkdir()
    (pkg / "sub" / "b.py").write_text("y = 2\n")
    return pkg


def test_the_source_hash_changes_with_any_source_file(tmp_path):
    pkg = _package(tmp_path)
    h = source_hash(pkg)
    assert h == source_hash(pkg) and len(h) == 16
    (pkg / "sub" / "b.py").write_text("y = 3\n")
    assert source_hash(pkg) != h
    (pkg / "sub" / "b.py").write_text("y = 2\n")
    assert source_hash(pkg) == h
    (pkg / "c.py").write_text("")
    assert source_hash(pkg) != h  # a new module is new code


def test_the_fingerprint_is_the_commit_of_a_clean_checkout_else_the_source_hash(tmp_path):
    pkg = _package(tmp_path)
    assert code_fingerprint(pkg) == f"sources:{source_hash(pkg)}"  # not a git checkout
    if shutil.which("git") is None:
        pytest.skip("no git on this machine")

    def git(*args):
        return subprocess.run(["git", "-C", str(tmp_path), *args], check=True, capture_output=True,
                              text=True).stdout.strip()
    git("init", "-q")
    git("add", ".")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "x")
    assert code_fingerprint(pkg) == f"git:{git('rev-parse', 'HEAD')}"
    (pkg / "a.py").write_text("x = 2\n")  # an uncommitted change: the commit no longer names the code
    assert code_fingerprint(pkg) == f"sources:{source_hash(pkg)}"


def test_every_row_records_the_code_and_rows_without_provenance_still_load(tmp_path):
    run = run_benchmark(from_mapping(BenchmarkConfig, GRID), tmp_path, workers=1, executor="serial", progress=False)
    here = current_provenance()
    rows = load_results(run.results)
    assert rows and all(r.provenance == here for r in rows)
    assert here.libraries["numpy"] and here.idcontrol and here.fingerprint.split(":")[0] in ("git", "sources")
    # written and read back field by field
    doc = json.loads(run.results.read_text().splitlines()[0])
    assert doc["provenance"]["source_hash"] == here.source_hash
    old = list(read_results(OLD_ROWS).values())
    assert len(old) == 3 and all(r.provenance is None for r in old)


def _rewrite_provenance(path: Path, provenance):
    lines = []
    for line in path.read_text().splitlines():
        doc = json.loads(line)
        doc["provenance"] = provenance
        lines.append(json.dumps(doc))
    path.write_text("\n".join(lines) + "\n")


def test_rows_of_other_code_are_refused_recomputed_or_reused_only_when_asked(tmp_path):
    cfg = from_mapping(BenchmarkConfig, GRID)
    first = run_benchmark(cfg, tmp_path, workers=1, executor="serial", progress=False)
    n = first.n_cells
    assert first.n_computed == n
    again = run_benchmark(cfg, tmp_path, workers=1, executor="serial", progress=False)
    assert again.n_reused == n and again.n_computed == 0  # same code: reused
    other = dataclasses.replace(current_provenance(), source_hash="0" * 16, fingerprint="git:" + "0" * 40)
    _rewrite_provenance(tmp_path / RESULTS_FILE, other.to_dict())
    with pytest.raises(StaleResultsError, match=r"2 stored row\(s\) of this grid .* computed by other code "
                                                r"\(2 row\(s\) from .* @ git:000000000000\).*--recompute-stale.*"
                                                r"--reuse-stale"):
        run_benchmark(cfg, tmp_path, workers=1, executor="serial", progress=False)
    reused = run_benchmark(cfg, tmp_path, workers=1, executor="serial", progress=False, stale="reuse")
    assert reused.n_reused == n and reused.n_computed == 0
    assert all(r.provenance == other for r in load_results(tmp_path))
    # the report says which code produced its rows
    md = write_report(tmp_path).markdown.read_text()
    assert "git:000000000000" in md and "| rows |" in md
    redone = run_benchmark(cfg, tmp_path, workers=1, executor="serial", progress=False, stale="recompute")
    assert redone.n_computed == n and redone.n_reused == 0
    assert all(r.provenance == current_provenance() for r in load_results(tmp_path))
    # rows written before provenance existed count as other code
    _rewrite_provenance(tmp_path / RESULTS_FILE, None)
    with pytest.raises(StaleResultsError, match="unrecorded"):
        run_benchmark(cfg, tmp_path, workers=1, executor="serial", progress=False)
    with pytest.raises(Exception, match="stale"):
        run_benchmark(cfg, tmp_path, workers=1, executor="serial", progress=False, stale="maybe")


def test_the_cli_passes_the_options_that_reuse_or_recompute(tmp_path, monkeypatch, capsys):
    import idcontrol.benchmark as bm
    from idcontrol.commands import benchmark
    seen = {}

    def fake(cfg, out, **kw):
        seen.update(kw)
        return "ran"
    monkeypatch.setattr(bm, "run_benchmark", fake)
    assert benchmark(["--smoke", "--out", str(tmp_path), "--reuse-stale"]) == 0
    assert seen["stale"] == "reuse"
    assert benchmark(["--smoke", "--out", str(tmp_path), "--recompute-stale"]) == 0
    assert seen["stale"] == "recompute"
    assert benchmark(["--smoke", "--out", str(tmp_path)]) == 0
    assert seen["stale"] == "refuse"


def test_provenance_label_and_same_code():
    p = Provenance(idcontrol="1.0", fingerprint="git:abcdef0123456789", source_hash="s1")
    assert p.label == "1.0 @ git:abcdef012345"
    assert p.same_code(dataclasses.replace(p, fingerprint="git:other"))  # same sources, another commit
    assert not p.same_code(dataclasses.replace(p, source_hash="s2")) and not p.same_code(None)
