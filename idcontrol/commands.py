"""The ``benchmark``, ``report`` and ``speed`` sub-commands of ``idcontrol``.

The benchmark, report and speed modules are imported inside their command (the heavy
ones: matplotlib, the peers' solvers): only the command that needs one loads it.
"""

from __future__ import annotations

import shlex
import sys
from pathlib import Path

from .config import load_config
from .scenarios.common import _Parser


def benchmark(argv) -> int:
    p = _Parser(prog="idcontrol benchmark", description="the closed-loop benchmark grid and its report")
    p.add_argument("--config", type=Path, help="TOML grid (default: the built-in default grid)")
    p.add_argument("--smoke", action="store_true", help="the small grid the tests run")
    p.add_argument("--workers", type=int, default=2, help="parallel worker processes (default 2)")
    p.add_argument("--executor", default="process", choices=["process", "serial", "dask"],
                   help="where cells run: local processes (default), in this process, or Dask")
    p.add_argument("--scheduler-address", default=None, help="Dask scheduler to connect to (default: a local cluster)")
    p.add_argument("--out", type=Path, default=None, help="results folder (default out/benchmark[-smoke])")
    p.add_argument("--no-progress", action="store_true", help="no progress line on stderr")
    p.add_argument("--reuse-stale", dest="stale", action="store_const", const="reuse", default="refuse",
                   help="reuse stored rows that other code, or another numerical stack (library versions, BLAS "
                        "kernel), computed (default: refuse to run)")
    p.add_argument("--recompute-stale", dest="stale", action="store_const", const="recompute",
                   help="compute stored rows that other code or another numerical stack computed again")
    args = p.parse_args(argv)
    from . import benchmark as bm
    cfg = load_config(args.config, bm.BenchmarkConfig) if args.config else bm.default_config(smoke=args.smoke)
    out = args.out or Path("out") / ("benchmark-smoke" if args.smoke else "benchmark")
    if args.workers < 1:
        p.error(f"--workers: expected an int >= 1, received {args.workers}")
    command = "idcontrol benchmark " + " ".join(shlex.quote(a) for a in argv)
    from .report import write_report
    run = bm.run_benchmark(cfg, out, workers=args.workers, executor=args.executor, smoke=args.smoke,
                           progress=not args.no_progress, scheduler_address=args.scheduler_address,
                           command=command, report=write_report, stale=args.stale)
    print(run.summary() if hasattr(run, "summary") else run)
    return 0


def report(argv) -> int:
    p = _Parser(prog="idcontrol report", description="Markdown and HTML report of benchmark results")
    p.add_argument("results", type=Path, help="a benchmark's results folder or its results.jsonl")
    p.add_argument("--out", type=Path, default=None, help="where to write the report (default: beside the results)")
    args = p.parse_args(argv)
    from .report import write_report
    paths = write_report(args.results, args.out)
    print(paths)
    return 0


def speed(argv) -> int:
    from .speed import main as speed_main
    return speed_main(argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(benchmark(sys.argv[1:]))
