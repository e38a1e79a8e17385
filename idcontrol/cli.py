"""The ``idcontrol`` command.

``idcontrol list`` · ``idcontrol demo`` · ``idcontrol run SCENARIO [options]`` ·
``idcontrol benchmark [options]`` · ``idcontrol report RESULTS [--out DIR]`` ·
``idcontrol speed [options]``.  ``--help`` after any of them (and after ``run`` alone)
prints its usage and exits 0.  Bad options or configs exit with status 2 and one line
on stderr, never a traceback.
"""

from __future__ import annotations

import sys

# The registries are light (numpy only): imported here, at the top.  The scenarios' registry
# names their modules without importing them; a scenario's module, and the benchmark, report
# and speed modules behind ``commands`` (matplotlib, OSQP, CasADi, python-control), are loaded
# only by the command that runs them, so that ``idcontrol --help`` and ``idcontrol list`` stay fast.
from .control import CONTROLLERS
from .envs import PLANT_DESCRIPTIONS
from .errors import IdcontrolError
from .models import IDENTIFIERS
from .scenarios import SCENARIOS, run_scenario
from .signals import SIGNALS


def _list() -> int:
    def first_line(cls):
        return (cls.__doc__ or "").strip().splitlines()[0] if cls.__doc__ else ""

    sections = [
        ("plants", PLANT_DESCRIPTIONS),
        ("signals", {k: first_line(v) for k, v in SIGNALS.items()}),
        ("identifiers", {k: v[2] for k, v in IDENTIFIERS.items()}),
        ("controllers", {k: v[2] for k, v in CONTROLLERS.items()}),
        ("scenarios", {k: v[2] for k, v in SCENARIOS.items()}),
    ]
    for title, items in sections:
        print(f"{title}:")
        width = max(len(k) for k in items)
        for k, desc in items.items():
            print(f"  {k.ljust(width)}  {desc}")
    return 0


#: command -> (its arguments, what it does), in the order ``idcontrol --help`` lists them
COMMANDS = {
    "list": ("", "plants, signals, identifiers, controllers and scenarios"),
    "demo": ("[--full] [options]", "a short cart run: DMDc + MPC against the oracle"),
    "run": ("SCENARIO [options]", "run a scenario (idcontrol run SCENARIO --help)"),
    "benchmark": ("[options]", "the closed-loop benchmark grid and its report"),
    "report": ("RESULTS [--out D]", "the report of a benchmark's results"),
    "speed": ("[options]", "controller speed against the peers"),
}

USAGE = "usage: idcontrol COMMAND [options]\n\ncommands:\n" + "".join(
    f"  {f'{name} {args}'.strip():<26}{desc}\n" for name, (args, desc) in COMMANDS.items()) + \
    "\n`idcontrol COMMAND --help` describes a command's options.\n"

HELP = ("-h", "--help")


def _usage(command: str) -> str:
    """The usage of the commands that have no option parser of their own: list, demo, run."""
    args, desc = COMMANDS[command]
    text = f"usage: idcontrol {command} {args}".rstrip() + f"\n\n{desc}\n"
    if command == "demo":
        text += ("\nThe cart scenario's smoke run (idcontrol run cart --smoke); --full runs it in full.  The other "
                 "options are those of idcontrol run cart (idcontrol run cart --help).\n")
    if command == "run":
        width = max(len(k) for k in SCENARIOS)
        text += "\nscenarios:\n" + "".join(f"  {k.ljust(width)}  {v[2]}\n" for k, v in SCENARIOS.items())
    return text


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in HELP:
        print(USAGE)
        return 0 if argv else 2
    cmd, rest = argv[0], argv[1:]
    try:
        if cmd in ("list", "demo", "run") and rest[:1] and rest[0] in HELP:
            print(_usage(cmd))
            return 0
        if cmd == "list":
            if rest:
                raise IdcontrolError(f"list: expected no arguments, received {' '.join(rest)!r}")
            return _list()
        if cmd == "demo":
            return run_scenario("cart", ["--smoke", *rest] if "--full" not in rest
                                else [a for a in rest if a != "--full"])
        if cmd == "run":
            if not rest:
                raise IdcontrolError("run: expected a scenario name (idcontrol list shows them)")
            return run_scenario(rest[0], rest[1:])
        if cmd in ("benchmark", "report", "speed"):
            from . import commands  # lazily: see the note at the imports
            return getattr(commands, cmd)(rest)
        raise IdcontrolError(f"unknown command {cmd!r}; expected one of: {', '.join(COMMANDS)}")
    except IdcontrolError as exc:
        print(f"idcontrol: error: {exc}", file=sys.stderr)
        return 2
    except SystemExit as exc:       # an option parser's --help (status 0)
        return exc.code if isinstance(exc.code, int) else 0
    except KeyboardInterrupt:
        print("idcontrol: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
