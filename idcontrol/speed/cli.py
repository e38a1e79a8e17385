"""``idcontrol speed [options]``: the command line of the speed run."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ..errors import ConfigError, IdcontrolError
from ..scenarios.common import UsageError, _Parser, default_out
from .config import SECTIONS, SMOKE, SpeedConfig
from .run import run_speed
from .sections import supports


def _csv(kind, cast=str):
    def parse(text):
        try:
            values = tuple(cast(v.strip()) for v in text.split(",") if v.strip())
        except ValueError:
            raise UsageError(f"--{kind}: expected a comma-separated list, received {text!r}") from None
        if not values:
            raise UsageError(f"--{kind}: expected a comma-separated list, received {text!r}")
        return values
    return parse


def _noise(text):
    return _csv("noise", float)(text)


def _options(flag):
    """``KEY=VALUE[,KEY=VALUE]`` -> dict (values as JSON where they parse: numbers, true/false; else text)."""
    def parse(text):
        out = {}
        for item in (v.strip() for v in text.split(",") if v.strip()):
            key, sep, value = item.partition("=")
            if not sep or not key.strip():
                raise UsageError(f"--{flag}: expected KEY=VALUE[,KEY=VALUE], received {text!r}")
            try:
                out[key.strip()] = json.loads(value.strip())
            except ValueError:
                out[key.strip()] = value.strip()
        if not out:
            raise UsageError(f"--{flag}: expected KEY=VALUE[,KEY=VALUE], received {text!r}")
        return out
    return parse


def main(argv=None) -> int:
    """``idcontrol speed [options]``: returns the exit status (0; 1 if a same-answer check failed; 2 bad options)."""
    p = _Parser(prog="idcontrol speed", description="controller speed against the peers, measured side by side")
    p.add_argument("--smoke", action="store_true", help="a few states, one pass, the smoke grid: every code path")
    p.add_argument("--out", type=Path, default=None, help="output folder (default out/speed)")
    p.add_argument("--tasks", type=_csv("tasks"), default=None,
                   help="task presets of both controller sections (default: see --linear-tasks, --nmpc-tasks)")
    p.add_argument("--linear-tasks", type=_csv("linear-tasks"), default=None,
                   help="task presets of the linear MPC section (default cart,pendulum)")
    p.add_argument("--nmpc-tasks", type=_csv("nmpc-tasks"), default=None,
                   help="task presets of the NMPC section (default pendulum,pendulum_hard)")
    p.add_argument("--noise", type=_noise, default=None,
                   help="measurement noise of the solved closed loops, fraction of each state's scale "
                        "(default 0,0.01)")
    p.add_argument("--sections", type=_csv("sections"), default=None,
                   help=f"parts to run (default all: {','.join(SECTIONS)})")
    p.add_argument("--states", type=int, default=None, help="closed-loop states per task and noise (default 200)")
    p.add_argument("--repeats", type=int, default=None, help="timed passes over the states (default 3)")
    p.add_argument("--fit-sizes", type=_csv("fit-sizes", int), default=None, help="training samples (default 500,5000)")
    p.add_argument("--fit-repeats", type=int, default=None, help="fits per method and size (default 3)")
    p.add_argument("--grid", default=None, help="benchmark grid: default (the default), smoke, tiny or a TOML file")
    p.add_argument("--workers", type=_csv("workers", int), default=None, help="worker counts (default 2)")
    p.add_argument("--mpc-fast", type=_options("mpc-fast"), default=None,
                   help="options of mpc's near-limit variant, e.g. qp_solver=daqp (default: found)")
    p.add_argument("--nmpc-fast", type=_options("nmpc-fast"), default=None,
                   help="options of nmpc's fast mode, e.g. solver=rti (default: found)")
    p.add_argument("--deepc-cases", type=_csv("deepc-cases"), default=None,
                   help="cases of the DeePC section (default cart_tracking,deepctools_tutorial,pendulum_tracking)")
    p.add_argument("--deepc-steps", type=int, default=None, help="closed-loop steps per DeePC case and peer "
                                                                  "(default 100)")
    try:
        args = p.parse_args(argv)
        overrides = dict(SMOKE) if args.smoke else {}
        if args.tasks is not None:
            overrides["linear_tasks"] = overrides["nmpc_tasks"] = args.tasks
        for flag, name in (("linear_tasks", "linear_tasks"), ("nmpc_tasks", "nmpc_tasks"), ("noise", "noise"),
                           ("sections", "sections"), ("states", "n_states"), ("repeats", "repeats"),
                           ("fit_sizes", "fit_sizes"), ("fit_repeats", "fit_repeats"), ("grid", "grid"),
                           ("workers", "workers"), ("mpc_fast", "mpc_fast"), ("nmpc_fast", "nmpc_fast"),
                           ("deepc_cases", "deepc_cases"), ("deepc_steps", "deepc_steps")):
            value = getattr(args, flag)
            if value is not None:
                overrides[name] = value
        config = SpeedConfig(**overrides)
        for kind, opts in (("mpc", config.mpc_fast), ("nmpc", config.nmpc_fast)):
            if opts is not None and not supports(kind, opts):
                raise UsageError(f"--{kind}-fast: expected options {kind!r} has, received {opts!r}")
    except (UsageError, ConfigError, IdcontrolError) as exc:
        print(f"idcontrol speed: error: {exc}", file=sys.stderr)
        return 2
    command = " ".join(["idcontrol speed", *(str(a) for a in (sys.argv[1:] if argv is None else argv))])
    result = run_speed(config, args.out, command=command)
    print(result.markdown())
    out = args.out or default_out("speed")
    print(f"\nwritten: {out / 'speed.json'}, {out / 'speed.md'} ({result.wall_time:.0f} s)")
    if not result.checks_passed:
        bad = [f"{c.task} {c.noise:g}: {c.a} vs {c.b} ({c.max_du:.3g})" for c in result.checks if not c.passed]
        print("same-answer check FAILED: " + "; ".join(bad), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main(sys.argv[1:]))
