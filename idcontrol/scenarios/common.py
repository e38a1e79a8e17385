"""What every scenario shares: its command-line options, config loading, tables, output files.

Every scenario module ``idcontrol.scenarios.NAME`` has the same shape:

* ``Config``: a frozen dataclass of its settings (any field may be set in a TOML file;
  an unknown key is an error naming it);
* ``run(config, *, out=None, workers=1) -> Result``: the scenario from Python, no argv;
  with ``out`` it writes ``results.json`` and its figures there;
* ``Result``: :class:`idcontrol.scenarios.base.Result`, the one result of every scenario:
  its rows (dataclasses), findings, ``to_dict()`` (what ``results.json`` holds),
  ``summary()`` (the short text ``main`` prints) and ``write(out, figures)``;
* ``main(argv=None) -> int``: the command line, one call to :func:`cli_main`.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

from ..config import from_mapping, read_toml
from ..control import CONTROLLERS, TASKS
from ..envs import make_env
from ..errors import ConfigError, IdcontrolError, check_int, check_name
from ..models import IDENTIFIERS
from ..signals import SIGNALS, make_signal
from ..storage import atomic_write_text, json_default

#: options every scenario takes, and the config field each one overrides
COMMON_OPTIONS = ("identifier", "controller", "signal", "seed")


class UsageError(IdcontrolError, ValueError):
    """A bad command line: reported in one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, no usage dump: exit status 2
        raise UsageError(f"{self.prog}: {message}")


def parser(prog: str, description: str, *, workers: bool = True) -> argparse.ArgumentParser:
    """The options every scenario takes (``--workers`` only where its runs are independent)."""
    p = _Parser(prog=prog, description=description)
    p.add_argument("--config", type=Path, help="TOML file with the scenario's settings (validated strictly)")
    p.add_argument("--identifier", help="identification method (idcontrol list)")
    p.add_argument("--controller", help="controller (idcontrol list)")
    p.add_argument("--signal", help="excitation signal (idcontrol list)")
    p.add_argument("--seed", type=int, help="seed (data, plant reset, noise)")
    p.add_argument("--out", type=Path, default=None, help="output folder for results and figures")
    p.add_argument("--smoke", action="store_true", help="a reduced run (what the tests use)")
    if workers:
        p.add_argument("--workers", type=int, default=None, help="parallel processes for grids")
    return p


def resolve_config(base, args, smoke_overrides: dict | None = None):
    """The scenario's config: ``base`` defaults, then the ``--config`` file, then the
    ``--smoke`` reductions, then command-line flags; validated strictly at every layer."""
    cls = type(base)
    doc = dataclasses.asdict(base)
    if args.config is not None:
        file_doc = read_toml(args.config)
        from_mapping(cls, {**doc, **file_doc}, where=str(args.config))  # names the file in any error
        doc.update(file_doc)
    if args.smoke and smoke_overrides:
        doc.update(smoke_overrides)
    fields = {f.name for f in dataclasses.fields(cls)}
    for name in COMMON_OPTIONS:
        value = getattr(args, name, None)
        if value is None:
            continue
        if name in fields:
            doc[name] = value
        elif f"{name}s" in fields:  # a sweep over a list: the flag picks one
            doc[f"{name}s"] = [value]
        else:
            raise UsageError(f"--{name} does not apply to this scenario")
    return from_mapping(cls, doc, where="command line")


def fmt(value: Any, digits: int = 4) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        if math.isinf(value):
            return "inf"
        if math.isnan(value):
            return "nan"
        if value != 0 and (abs(value) >= 1e5 or abs(value) < 1e-3):
            return f"{value:.{digits - 1}e}"
        return f"{value:.{digits}g}" if abs(value) >= 1 else f"{value:.{digits}f}"
    return str(value)


def table(rows: Sequence[dict], columns: Sequence[tuple[str, str]] | None = None) -> str:
    """A plain-text (Markdown-compatible) table of ``rows``; ``columns`` = (key, header)."""
    if not rows:
        return "(no rows)"
    columns = columns or [(k, k) for k in rows[0]]
    cells = [[fmt(r.get(k)) for k, _ in columns] for r in rows]
    widths = [max(len(h), *(len(c[i]) for c in cells)) for i, (_, h) in enumerate(columns)]
    line = lambda vals: "| " + " | ".join(v.ljust(w) for v, w in zip(vals, widths)) + " |"  # noqa: E731
    out = [line([h for _, h in columns]), "|" + "|".join("-" * (w + 2) for w in widths) + "|"]
    out += [line(c) for c in cells]
    return "\n".join(out)


def write_json(path: Path, doc: Any) -> Path:
    """Write ``doc`` as indented JSON to ``path``, atomically (numpy values and dataclasses converted)."""
    return atomic_write_text(path, json.dumps(doc, indent=2, default=json_default))


def default_out(name: str) -> Path:
    """The output folder of scenario ``name`` when no ``--out`` is given: ``out/NAME``."""
    return Path("out") / name


def main_wrapper(run, argv=None) -> int:
    """Run a scenario's ``run(argv)``; bad input -> one line on stderr and exit status 2.

    ``run`` may return an int: the exit status (e.g. 1 when a scenario's check failed).
    """
    try:
        status = run(argv)
    except (UsageError, ConfigError, IdcontrolError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return status if isinstance(status, int) and not isinstance(status, bool) else 0


@dataclass(frozen=True)
class Flag:
    """A scenario-specific command-line flag that sets one config field.

    ``kind`` is ``int``, ``float``, ``str`` or ``bool`` (a switch that sets True).
    """

    flag: str
    field: str
    kind: type
    help: str


def parse(name: str, description: str, base, argv=None, *, smoke: dict | None = None, workers: bool = True,
          flags: Sequence[Flag] = ()):
    """``(config, out, workers)`` of a scenario's command line (see :func:`resolve_config`).

    ``out`` is ``--out`` or ``out/NAME``; ``workers`` is ``--workers`` (None when not
    given, 1 for a scenario that takes no ``--workers``).  Raises :class:`UsageError`
    or :class:`~idcontrol.errors.ConfigError`.
    """
    p = parser(f"idcontrol run {name}", description, workers=workers)
    for f in flags:
        if f.kind is bool:
            p.add_argument(f.flag, action="store_true", default=None, help=f.help)
        else:
            p.add_argument(f.flag, type=f.kind, default=None, help=f.help)
    args = p.parse_args(argv)
    cfg = resolve_config(base, args, smoke_overrides=smoke)
    extra = {f.field: getattr(args, f.flag.lstrip("-").replace("-", "_")) for f in flags}
    extra = {k: v for k, v in extra.items() if v is not None}
    if extra:
        cfg = from_mapping(type(cfg), {**dataclasses.asdict(cfg), **extra}, where="command line")
    out = Path(args.out) if args.out else default_out(name)
    n_workers = getattr(args, "workers", None) if workers else 1
    if n_workers is not None:
        check_int(f"idcontrol run {name}", "--workers", n_workers, 1, error=UsageError)
    return cfg, out, n_workers


def cli_main(name: str, description: str, base, run: Callable, argv=None, *, smoke: dict | None = None,
             workers: bool = True, default_workers: int = 1, flags: Sequence[Flag] = ()) -> int:
    """What every scenario's ``main(argv)`` does: parse, ``run(config, out=, workers=)``, print the summary.

    Returns the exit status: 0; 1 when the result says its check failed (``result.ok``
    is False); 2 with one line on stderr for a bad option or config.
    """
    def go(argv):
        cfg, out, n_workers = parse(name, description, base, argv, smoke=smoke, workers=workers, flags=flags)
        result = run(cfg, out=out, workers=n_workers or default_workers)
        print(result.summary())
        print(f"\nresults and figures in {out}/")
        return 0 if getattr(result, "ok", True) else 1
    return main_wrapper(go, argv)


def check_workers(name: str, workers) -> None:
    """For a scenario whose runs depend on each other: only ``workers=1``."""
    if workers != 1:
        raise UsageError(f"--workers does not apply to scenario {name!r} (its runs depend on each other); "
                         f"expected 1, received {workers!r}")


def prepare_out(out) -> Path | None:
    """``out`` as a created folder, or None."""
    if out is None:
        return None
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    return out


def save_figure(fig, path: Path) -> None:
    """Write ``fig`` to ``path`` (110 dpi) and close it."""
    import matplotlib.pyplot as plt
    fig.savefig(path, dpi=110)
    plt.close(fig)


# --- checks shared by the scenarios' configs --------------------------------------------------------

_REGISTRIES = {"task": TASKS, "identifier": IDENTIFIERS, "controller": CONTROLLERS, "signal": SIGNALS,
               "dither_signal": SIGNALS}


def check_names(**names) -> None:
    """Each ``field=value`` must be a registered name (``task``, ``identifier``, ``controller``, ``signal``)."""
    for field_name, value in names.items():
        check_name(field_name.replace("_", " "), value, _REGISTRIES[field_name])


def check_signal_options(field_name: str, signal: str, options: dict) -> None:
    """The options must build the signal (unknown keys and bad values named)."""
    try:
        make_signal(signal, **options)
    except IdcontrolError as exc:
        raise ConfigError(f"{field_name}: {exc}") from None


def check_plant_params(field_name: str, changes: dict, plant: str) -> None:
    """Plant parameters to change must exist and be valid."""
    try:
        make_env(plant, **changes)
    except (IdcontrolError, ValueError) as exc:
        raise ConfigError(f"{field_name}: {exc}") from None


def check_positive_ints(cfg, *names) -> None:
    """Each named field of ``cfg`` must be an int >= 1."""
    for name in names:
        check_int(type(cfg).__name__, name, getattr(cfg, name), 1, error=ConfigError)
