"""Provenance: every row names the code that produced it, and rows from other code are not silently reused."""

import dataclasses
import json
import platform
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


# --- the numerical stack: library versions and the BLAS kernel ------------------------------------

def _stack_of_subprocess(env_update) -> Provenance:
    """current_provenance() of a fresh process with ``env_update`` in its environment."""
    import os
    import sys

    from idcontrol.results.json_values import read_dataclass
    code = ("import json; from idcontrol.provenance import current_provenance; "
            "print(json.dumps(current_provenance().to_dict()))")
    out = subprocess.run([sys.executable, "-c", code], env={**os.environ, **env_update}, capture_output=True,
                         text=True, check=True).stdout
    return read_dataclass(Provenance, json.loads(out.strip().splitlines()[-1]), "subprocess", "provenance")


def test_every_row_records_the_numerical_stack_and_run_json_the_blas_of_the_machine(tmp_path):
    from idcontrol.provenance import NUMERICAL_PACKAGES, BLASLibrary, blas_libraries
    here = current_provenance()
    assert here.blas == blas_libraries() and all(isinstance(b, BLASLibrary) for b in here.blas)
    assert {"numpy", "scipy", "osqp", "daqp", "casadi", "torch"} <= set(NUMERICAL_PACKAGES)
    assert here.libraries["daqp"] and here.libraries["threadpoolctl"]
    run = run_benchmark(from_mapping(BenchmarkConfig, GRID), tmp_path, workers=1, executor="serial", progress=False)
    rows = load_results(run.results)

    def kernels(blas):      # the thread count is the runner's (one BLAS thread per cell)
        return [(b.library, b.api, b.version, b.architecture) for b in blas]
    assert rows and all(kernels(r.provenance.blas) == kernels(here.blas) for r in rows)     # read back as records
    assert all(isinstance(b, BLASLibrary) for r in rows for b in r.provenance.blas)
    doc = json.loads(run.results.read_text().splitlines()[0])
    assert doc["provenance"]["blas"] == [dataclasses.asdict(b) for b in rows[0].provenance.blas]
    machine = json.loads((tmp_path / "run.json").read_text())["machine"]
    assert kernels(BLASLibrary(**b) for b in machine["blas"]) == kernels(blas_libraries())
    # a row written before the BLAS was recorded loads with none
    del doc["provenance"]["blas"]
    (tmp_path / "old.jsonl").write_text(json.dumps(doc) + "\n")
    (old,) = read_results(tmp_path / "old.jsonl").values()
    assert old.provenance.blas == () and here.stack_differences(old.provenance) == []


def test_another_blas_kernel_is_named_as_a_difference_of_the_stack():
    """A process started with another OPENBLAS_CORETYPE records another kernel, and the comparison says so."""
    here = current_provenance()
    mine = {b.architecture for b in here.blas if b.api == "openblas"}
    if len(mine) != 1 or platform.machine() not in ("x86_64", "AMD64"):
        pytest.skip("needs OpenBLAS on an x86-64 CPU (OPENBLAS_CORETYPE picks among its kernels)")
    (kernel,) = mine
    other = "Prescott" if kernel != "Katmai" else "SandyBridge"
    there = _stack_of_subprocess({"OPENBLAS_CORETYPE": other})
    assert here.same_code(there)
    diff = here.stack_differences(there)
    assert diff and all(f"openblas kernel {b.architecture} (here: {kernel}) in {b.library}" in diff
                        for b in there.blas if b.library in {h.library for h in here.blas})
    assert here.stack_differences(dataclasses.replace(there, blas=here.blas)) == []


def test_rows_of_another_numerical_stack_are_refused_recomputed_or_reused_only_when_asked(tmp_path):
    from idcontrol.provenance import BLASLibrary
    cfg = from_mapping(BenchmarkConfig, GRID)
    first = run_benchmark(cfg, tmp_path, workers=1, executor="serial", progress=False)
    here = current_provenance()
    lib = BLASLibrary(library="libopenblas_test.so", api="openblas", version="0.3.31", architecture="Haswell")
    mine = dataclasses.replace(here, blas=here.blas + (lib,))
    other_kernel = dataclasses.replace(here, blas=here.blas + (dataclasses.replace(lib, architecture="SandyBridge",
                                                                                   num_threads=8),))
    assert mine.stack_differences(dataclasses.replace(mine, blas=mine.blas[:-1])) == []    # loaded in one only
    assert mine.stack_differences(dataclasses.replace(mine, blas=mine.blas[:-1] + (
        dataclasses.replace(lib, num_threads=8),))) == []                                    # threads are not compared
    assert mine.stack_differences(other_kernel) == [
        "openblas kernel SandyBridge (here: Haswell) in libopenblas_test.so"]
    old_osqp = dataclasses.replace(here, libraries={**here.libraries, "osqp": "0.6.3"})
    _rewrite_provenance(tmp_path / RESULTS_FILE, old_osqp.to_dict())
    n, version = first.n_cells, here.libraries["osqp"]
    said = (rf"{n} stored row\(s\) of this grid .* computed by this code on another numerical stack "
            rf"\({n} row\(s\) with osqp 0\.6\.3 \(here: {version}\)\).*--recompute-stale.*--reuse-stale")
    with pytest.raises(StaleResultsError, match=said):
        run_benchmark(cfg, tmp_path, workers=1, executor="serial", progress=False)
    reused = run_benchmark(cfg, tmp_path, workers=1, executor="serial", progress=False, stale="reuse")
    assert reused.n_reused == first.n_cells and all(r.provenance == old_osqp for r in load_results(tmp_path))
    redone = run_benchmark(cfg, tmp_path, workers=1, executor="serial", progress=False, stale="recompute")
    assert redone.n_computed == first.n_cells and all(r.provenance == here for r in load_results(tmp_path))
    # other code and another stack at once: the message names both
    docs = [json.loads(line) for line in (tmp_path / RESULTS_FILE).read_text().splitlines()]
    keys = sorted({d["key"] for d in docs})
    other_code = dataclasses.replace(here, source_hash="0" * 16)
    for d in docs:
        d["provenance"] = (other_code if d["key"] == keys[0] else old_osqp).to_dict()
    (tmp_path / RESULTS_FILE).write_text("".join(json.dumps(d) + "\n" for d in docs))
    with pytest.raises(StaleResultsError, match=r"1 stored row\(s\) .* other code .*; and 1 stored row\(s\) .* another "
                                                r"numerical stack"):
        run_benchmark(cfg, tmp_path, workers=1, executor="serial", progress=False)
