"""What every scenario returns: one generic :class:`Result` of rows and findings, and the plant facts it reads.

A scenario's ``run(config, *, out=None, workers=1)`` returns a :class:`Result`: its
config, its **rows** (frozen dataclasses deriving :class:`Row`, one per line of its
table), its **findings** (a frozen dataclass of what it concluded beside the rows, or
None), its wall time, and the words and columns of its printed table.  The same
:meth:`Result.to_dict` is every scenario's ``results.json``, the same
:meth:`Result.summary` what every ``main`` prints, the same :meth:`Result.write` what
every scenario writes (``results.json`` and its figures).  What a scenario keeps for
Python callers but does not write (closed loops, models) is in ``Result.artifacts``.

The plant facts a scenario needs -- a task's closed-loop start, what one unit of
relative noise means per state -- are its plant's :class:`~idcontrol.envs.PlantSpec`'s
(:func:`task_start`, :func:`state_scales`, :func:`plant_of`), never a table of its own.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, ClassVar, Mapping, Sequence

import numpy as np

from ..envs import PLANT_SPECS
from ..envs.registry import TASK_PLANTS, TASKS
from .common import prepare_out, save_figure, table, write_json

__all__ = ["Row", "Result", "task_start", "state_scales", "plant_of", "to_plain"]


def to_plain(value) -> Any:
    """A value as ``results.json`` holds it: a dataclass by its ``to_dict()`` (or its fields), a tuple as a list."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        to_dict = getattr(value, "to_dict", None)
        if callable(to_dict):
            return to_dict()
        return {f.name: to_plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, tuple):
        return [to_plain(v) for v in value]
    if isinstance(value, list):
        return [to_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: to_plain(v) for k, v in value.items()}
    return value


class Row:
    """A row of a scenario's table: derive a frozen dataclass from it.

    :meth:`to_dict` writes the fields, a nested dataclass (a
    :class:`~idcontrol.scenarios._sweep.Summary`) flattened into the row; a row reads
    like the dict it is written as (``row["cost_ratio"]``, ``row.get("error")``).
    ``KEY`` names the fields :meth:`Result.row` matches, in order; ``OMIT_NONE`` leaves
    the fields that are None out of the written row (a row that failed has no cost).
    """

    KEY: ClassVar[tuple[str, ...]] = ()
    OMIT_NONE: ClassVar[bool] = False

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if dataclasses.is_dataclass(value) and not isinstance(value, type):
                out.update(to_plain(value))
            elif not (self.OMIT_NONE and value is None):
                out[f.name] = to_plain(value)
        return out

    def __getitem__(self, key: str):
        return self.to_dict()[key]

    def get(self, key: str, default=None):
        return self.to_dict().get(key, default)

    def __contains__(self, key: str) -> bool:
        return key in self.to_dict()


@dataclass(frozen=True, eq=False)
class Result:
    """What a scenario found.

    Attributes
    ----------
    name : str
        The scenario.
    config : dataclass
        Its ``Config``.
    rows : tuple of Row
        One per line of its table.
    findings : dataclass or None
        What it concluded beside the rows (``results.json`` holds its fields beside
        ``rows``; they read as attributes of the result: ``result.breaks``).
    wall_time : float
        s.
    header, footer : str
        The text printed before and after the table.
    columns : tuple of (key, header)
        The table's columns (default: every field of the first row).
    artifacts : dict
        What Python callers may want and ``results.json`` does not hold (closed loops,
        models: ``result.runs``); read as attributes of the result too, before a finding
        of the same name.
    """

    name: str
    config: Any
    rows: tuple = ()
    findings: Any = None
    wall_time: float = 0.0
    header: str = ""
    footer: str = ""
    columns: tuple = ()
    artifacts: dict = field(default_factory=dict, repr=False)

    def __post_init__(self):
        object.__setattr__(self, "rows", tuple(self.rows))

    def __getattr__(self, name: str):
        # only reached when the normal lookup fails: a finding or an artifact by its name
        if name.startswith("__"):
            raise AttributeError(name)
        artifacts = self.__dict__.get("artifacts") or {}
        if name in artifacts:
            return artifacts[name]
        findings = self.__dict__.get("findings")
        if findings is not None and name in {f.name for f in dataclasses.fields(findings)}:
            return getattr(findings, name)
        raise AttributeError(f"{type(self).__name__} of scenario {self.__dict__.get('name')!r} has no {name!r}")

    @property
    def ok(self) -> bool:
        """The scenario's own check held (``findings.ok`` where it states one; True otherwise)."""
        return bool(getattr(self.findings, "ok", True))

    def row(self, *values):
        """The first row whose ``KEY`` fields equal ``values`` (``result.row("mpc")``)."""
        for r in self.rows:
            if all(getattr(r, k) == v for k, v in zip(type(r).KEY, values)):
                return r
        raise KeyError(f"{self.name}: no row {values!r}")

    def to_dict(self) -> dict[str, Any]:
        """What ``results.json`` holds: the config, the rows, the findings' fields and the wall time."""
        doc = {"config": dataclasses.asdict(self.config), "rows": [r.to_dict() for r in self.rows]}
        if self.findings is not None:
            doc.update({f.name: to_plain(getattr(self.findings, f.name)) for f in dataclasses.fields(self.findings)})
        doc["wall_time"] = self.wall_time
        return doc

    def summary(self) -> str:
        """The text ``main`` prints: the header, the table of the rows, the footer."""
        rows = [r.to_dict() for r in self.rows]
        parts = (self.header, table(rows, list(self.columns) or None), self.footer)
        return "\n\n".join(p for p in parts if p)

    def write(self, out, figures: Mapping[str, Callable[[], Any]] | None = None) -> Path | None:
        """Write ``results.json`` and each figure (file name -> a function drawing it, None: no figure) to ``out``;
        nothing without ``out``.  Returns the folder."""
        folder = prepare_out(out)
        if folder is None:
            return None
        for name, draw in (figures or {}).items():
            fig = draw()
            if fig is not None:
                save_figure(fig, folder / name)
        write_json(folder / "results.json", self.to_dict())
        return folder


# --- plant facts ----------------------------------------------------------------------------------------

def plant_of(task: str) -> str:
    """The plant a task preset runs on."""
    return TASK_PLANTS[task]


def task_start(task: str, x0: Sequence[float] | None = None) -> tuple | None:
    """``x0`` if given, else the task preset's closed-loop start (``Task.x0``; None: the plant's own reset)."""
    if x0 is not None:
        return tuple(float(v) for v in x0)
    start = TASKS[task]().x0
    return None if start is None else tuple(float(v) for v in start)


def state_scales(plant: str) -> np.ndarray:
    """What one unit of relative noise means per state of ``plant`` (``PlantSpec.state_scale``: ones when it
    states none)."""
    spec = PLANT_SPECS[plant]
    return spec.state_scale(int(np.prod(spec.env_class().observation_space.shape)))


def finite_or_none(value: float | None) -> float | None:
    """``value`` for a table, None for a missing number (NaN)."""
    return None if value is None or (isinstance(value, float) and math.isnan(value)) else value
