"""Benchmark grids: many experiments, run in parallel, stored one row per cell.

A benchmark is a grid over plant x excitation signal x identification method x
controller x condition x seed (conditions are named sets of
:class:`~idcontrol.experiment.Experiment` overrides: "low-data", "noisy", ...; the
optional axes ``n_train``, ``train_noise``, ``noise`` and ``mismatch`` multiply it
further).  The package holds one concept per module:

* :mod:`.config` -- :class:`BenchmarkConfig` (strictly validated) and the built-in grids;
* :mod:`.grid` -- :class:`Cell`, :class:`Grid`, :func:`expand_grid` (cells and their shared oracles);
* :mod:`.store` -- :class:`ResultStore`, the resumable JSON-lines store;
* :mod:`.executors` -- where cells run: serial, local processes, Dask;
* :mod:`.compute` -- one cell in a worker; :mod:`.progress` -- the progress bar;
* :mod:`.run` -- :func:`run_benchmark`, which ties them together.

Each stored row is an :class:`idcontrol.results.CellResult` (the schema the report
reads too); the benchmark never imports the report: ``idcontrol benchmark`` writes the
report after the run (:func:`idcontrol.report.write_report`).

Example
-------
>>> from idcontrol.benchmark import default_config, run_benchmark
>>> from idcontrol.report import write_report
>>> run = run_benchmark(default_config(smoke=True), "results/smoke", workers=2,
...                     report=write_report)  # doctest: +SKIP
>>> run.n_computed, run.report.html  # doctest: +SKIP
"""

from __future__ import annotations

from ..envs import default_task  # the plant registry's: a plant's default task is a fact of its PlantSpec
from ..provenance import VERSIONED_PACKAGES, library_versions, machine_info
from ..results import RESULTS_FILE, CellResult
from .compute import ComputedCell, OracleSummary, compute_cell
from .config import BenchmarkConfig, default_config
from .executors import EXECUTORS
from .grid import Cell, Grid, expand_grid
from .record import RUN_FILE, load_results
from .run import CONFIG_FILE, TRAJECTORY_DIR, BenchmarkRun, run_benchmark
from .store import ResultStore

__all__ = ["BenchmarkConfig", "BenchmarkRun", "Cell", "CellResult", "Grid", "ResultStore", "default_config",
           "default_task", "expand_grid", "run_benchmark", "load_results", "compute_cell", "ComputedCell",
           "OracleSummary", "machine_info", "library_versions", "VERSIONED_PACKAGES", "EXECUTORS", "RESULTS_FILE",
           "RUN_FILE", "CONFIG_FILE", "TRAJECTORY_DIR"]
