"""What every scenario shares: its command-line options, config loading, tables, output files."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from pathlib import Path
from typing import Any, Sequence

from ..config import from_mapping, read_toml
from ..errors import ConfigError, IdcontrolError
from ..storage import atomic_write_text, json_default

#: options every scenario takes, and the config field each one overrides
COMMON_OPTIONS = ("identifier", "controller", "signal", "seed")


class UsageError(IdcontrolError, ValueError):
    """A bad command line: reported in one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, no usage dump: exit status 2
        raise UsageError(f"{self.prog}: {message}")


def parser(prog: str, description: str) -> argparse.ArgumentParser:
    p = _Parser(prog=prog, description=description)
    p.add_argument("--config", type=Path, help="TOML file with the scenario's settings (validated strictly)")
    p.add_argument("--identifier", help="identification method (idcontrol list)")
    p.add_argument("--controller", help="controller (idcontrol list)")
    p.add_argument("--signal", help="excitation signal (idcontrol list)")
    p.add_argument("--seed", type=int, help="seed (data, plant reset, noise)")
    p.add_argument("--out", type=Path, default=None, help="output folder for results and figures")
    p.add_argument("--smoke", action="store_true", help="a reduced run (what the tests use)")
    p.add_argument("--workers", type=int, default=None, help="parallel processes for grids (default 2)")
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
    return atomic_write_text(path, json.dumps(doc, indent=2, default=json_default))


def default_out(name: str) -> Path:
    return Path("out") / name


def main_wrapper(run, argv=None) -> int:
    """Run a scenario's ``run(argv)``; bad input -> one line on stderr and exit status 2."""
    try:
        run(argv)
        return 0
    except (UsageError, ConfigError, IdcontrolError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
