"""Sweep files: a base scenario, the points of a design space, replicates and a seed.

::

    scenario = "paper/case-2-2"     # a built-in name, or a path relative to this file
    model = "aggregate"             # or "vehicle" (then mode and fleet apply)
    replicates = 400
    seed = 7                        # default: each point's scenario seed
    steps = 300                     # default: the scenario's
    reduce = false                  # true: per-step statistics instead of trajectories
    chunk = 4096                    # replicates per task (default: from the work, see below)
    [grid]                          # the cartesian product of these lists
    "control.gain" = [0.5, 0.75]
    "transport.delay" = [3, 5]
    [[points]]                      # explicit points, after the grid's
    "control.gain" = 1.0

``[[grid]]`` (an array of tables) gives several products, one after the other. Points are
numbered from 0: the grid's first (last key varying fastest), then ``[[points]]`` in file
order. Every point is validated like a scenario file when the sweep is loaded, so a
bad value fails the sweep before anything runs, naming the point, the key and the value.

The default ``chunk`` (:func:`default_chunk`) follows the size of the work: at the vehicle
level 10 replicates; for the aggregate model about :data:`TASK_WORK` buffer-steps per task (a
tenth of a second or so on one core: a task's fixed cost, a few milliseconds, stays small
beside it), with full trajectories at most :data:`TASK_LEVEL_BYTES` of levels per task, and
at most a ``MIN_TASKS``-th of the sweep's replicates so that every worker gets tasks; reduced,
a multiple of the 64-replicate blocks (so that a point's statistics are those of ``run
--reduce`` to the bit).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from swarmsim.errors import ScenarioError
from swarmsim.scenario import resolve_scenario
from swarmsim.scenario.builtin import SWEEPS_FOLDER, builtin_root
from swarmsim.scenario.checks import Checker
from swarmsim.scenario.model import Scenario
from swarmsim.sweep.overrides import apply_overrides

__all__ = [
    "MODELS",
    "Point",
    "SweepSpec",
    "default_chunk",
    "load_sweep",
    "make_sweep",
    "resolve_sweep",
]

MODELS = ("aggregate", "vehicle")
#: Default replicates per task at the vehicle level (a replicate is a SimPy run: seconds).
VEHICLE_CHUNK = 10
#: Buffer-steps (replicates x steps x buffers) a default task of the aggregate model holds:
#: about 0.1 s of one core (case 2-2 streams 2-3e8 buffer-steps/s on one), against a fixed
#: cost of a few milliseconds per task (building the point's scenario and design, sending
#: the result back).
TASK_WORK = 30_000_000
#: Bytes of levels (float64) a default task with full trajectories may hold.
TASK_LEVEL_BYTES = 128 * 2**20
#: A default chunk leaves the sweep at least this many tasks (all points together).
MIN_TASKS = 8
#: Replicates of the reductions' blocks (swarmsim.reduction.BLOCK, not imported here: this
#: module is loaded by every pool worker, the reductions only by reducing ones).
_BLOCK = 64


def default_chunk(model: str, reduce: bool, replicates: int, points: int, cells: int) -> int:
    """Replicates per task when the sweep file sets no ``chunk``; ``cells``: the largest
    point's steps x buffers. Fixed by the sweep file, not by the executor or the machine:
    the same chunks give the same bits on any executor (and the chunk enters the sweep's
    fingerprint, so a sweep resumes only with its own)."""
    if model == "vehicle":
        return VEHICLE_CHUNK
    chunk = TASK_WORK // max(1, cells)
    if not reduce:
        chunk = min(chunk, TASK_LEVEL_BYTES // (8 * max(1, cells)))
    chunk = min(chunk, -(-replicates * points // MIN_TASKS))
    block = _BLOCK if reduce else 1  # reduced: whole blocks
    chunk = max(block, chunk // block * block)
    # as many tasks per point, of sizes as even as whole blocks allow (not a short last one)
    tasks = -(-replicates // chunk)
    even = -(-replicates // tasks)
    return -(-even // block) * block


_KEYS = (
    "scenario",
    "model",
    "replicates",
    "seed",
    "steps",
    "reduce",
    "chunk",
    "mode",
    "fleet",
    "detail",
    "grid",
    "points",
)
#: Top-level tables of a scenario file: a nested (unquoted dotted) key of [grid] or
#: [[points]] is read through them down to the value it sets.
_SECTIONS = ("factory", "control", "transport", "vehicles")


@dataclass(frozen=True)
class Point:
    """One point: its index, its overrides (dotted key -> value) and its validated scenario
    with the TOML table it was built from."""

    index: int
    overrides: dict[str, Any]
    scenario: Scenario = field(repr=False)
    table: dict[str, Any] = field(repr=False)


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep (see the module docstring for the file's keys)."""

    source: str
    scenario_name: str
    base_table: dict[str, Any] = field(repr=False)
    model: str
    replicates: int
    seed: int | None
    steps: int | None
    reduce: bool
    chunk: int
    mode: str | None
    fleet: int | None
    detail: tuple[int, ...]
    keys: tuple[str, ...]
    points: tuple[Point, ...] = field(repr=False)
    text: str = ""

    def run_seed(self, point: Point) -> int:
        return point.scenario.seed if self.seed is None else self.seed

    def run_steps(self, point: Point) -> int:
        return point.scenario.steps if self.steps is None else self.steps

    def chunks(self) -> list[tuple[int, int]]:
        """``(first, count)`` of each task's replicates, the same for every point."""
        return [
            (a, min(self.chunk, self.replicates - a)) for a in range(0, self.replicates, self.chunk)
        ]

    def fingerprint(self) -> str:
        """A digest of everything that determines the sweep's results: a directory holding
        another sweep's results is never resumed with this one."""
        blob = {
            "base": self.base_table,
            "model": self.model,
            "replicates": self.replicates,
            "seed": self.seed,
            "steps": self.steps,
            "reduce": self.reduce,
            "chunk": self.chunk,
            "mode": self.mode,
            "fleet": self.fleet,
            "detail": list(self.detail),
            "points": [p.overrides for p in self.points],
        }
        text = json.dumps(blob, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def _flatten(table: dict[str, Any]) -> dict[str, Any]:
    """Unquoted dotted keys back to dotted keys: in TOML ``control.gain = 1`` is
    ``{"control": {"gain": 1}}``. Only the scenario's sections are opened, one level, so
    ``transport.delay = {min = 8, max = 12, per = "trip"}`` sets the whole delay table."""
    out: dict[str, Any] = {}
    for key, value in table.items():
        if key in _SECTIONS and isinstance(value, dict):
            out.update({f"{key}.{k}": v for k, v in value.items()})
        else:
            out[key] = value
    return out


def resolve_sweep(name_or_path: str | Path) -> Path:
    """An existing file, or a shipped example named ``sweeps/<name>`` (``.toml`` optional)."""
    path = Path(name_or_path).expanduser()
    if path.is_file():
        return path
    root = builtin_root()
    name = str(name_or_path).strip("/").removesuffix(".toml")
    if root is not None and name.startswith(f"{SWEEPS_FOLDER}/"):
        candidate = root / f"{name}.toml"
        if candidate.is_file():
            return candidate
    return path  # reported as unreadable by load_sweep


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and validate the sweep file ``path`` (or a shipped example such as
    ``sweeps/gain-deadzone``); every point's scenario is built."""
    path = resolve_sweep(path)
    source = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(source, "<file>", source, f"a readable file ({exc.strerror})") from exc
    except UnicodeDecodeError as exc:
        raise ScenarioError(source, "<file>", source, "UTF-8 encoded TOML") from exc
    try:
        table = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(source, "<syntax>", str(exc), "valid TOML 1.0") from exc
    return make_sweep(table, source, base_dir=path.parent, text=text)


def make_sweep(
    table: dict[str, Any], source: str, *, base_dir: Path | None = None, text: str = ""
) -> SweepSpec:
    """Validate a parsed sweep table (see :func:`load_sweep`); ``source`` names it in errors.

    ``table["scenario"]`` may also be a parsed scenario table (a dict) instead of a name.
    """
    ctx = Checker(source)
    ctx.check_keys("", table, _KEYS, required=("scenario", "replicates"))
    base_table, scenario_name = _base_table(ctx, table["scenario"], base_dir)
    model = ctx.choice("model", table.get("model", "aggregate"), MODELS)
    replicates = ctx.integer("replicates", table["replicates"], minimum=1)
    seed = None if "seed" not in table else ctx.integer("seed", table["seed"], minimum=0)
    steps = None if "steps" not in table else ctx.integer("steps", table["steps"], minimum=1)
    reduce = table.get("reduce", False)
    if not isinstance(reduce, bool):
        ctx.fail("reduce", reduce, "true or false")
    chunk = None if "chunk" not in table else ctx.integer("chunk", table["chunk"], minimum=1)
    mode = fleet = None
    if model == "aggregate":
        for key in ("mode", "fleet"):
            if key in table:
                ctx.fail(key, table[key], 'applies to model = "vehicle" only')
    else:
        if "mode" in table:
            mode = ctx.choice("mode", table["mode"], ("aggregate", "physical"))
        if "fleet" in table:
            fleet = ctx.integer("fleet", table["fleet"], minimum=1)
        if reduce:
            ctx.fail("reduce", reduce, 'streaming reductions are for model = "aggregate" only')
    detail_raw = table.get("detail", [0])
    if not isinstance(detail_raw, list):
        ctx.fail("detail", detail_raw, "a list of replicate indices")
    detail = tuple(
        ctx.integer(f"detail[{k}]", v, minimum=0, maximum=replicates - 1)
        for k, v in enumerate(detail_raw, start=1)
    )
    overrides = _point_overrides(ctx, table)
    keys = tuple(dict.fromkeys(k for o in overrides for k in o))
    points = []
    for index, over in enumerate(overrides):
        where = f"{source}, point {index}"
        scenario, new = apply_overrides(base_table, over, where)
        points.append(Point(index, over, scenario, new))
    if chunk is None:
        cells = max(
            ((steps or p.scenario.steps) * p.scenario.factory.n_buffers for p in points), default=1
        )
        chunk = default_chunk(model, reduce, replicates, len(points), cells)
    return SweepSpec(
        source=source,
        scenario_name=scenario_name,
        base_table=base_table,
        model=model,
        replicates=replicates,
        seed=seed,
        steps=steps,
        reduce=reduce,
        chunk=chunk,
        mode=mode,
        fleet=fleet,
        detail=detail,
        keys=keys,
        points=tuple(points),
        text=text,
    )


def _base_table(ctx: Checker, value: Any, base_dir: Path | None) -> tuple[dict, str]:
    if isinstance(value, dict):
        return value, str(value.get("name", "<table>"))
    name = ctx.string("scenario", value)
    candidate = Path(name)
    if base_dir is not None and not candidate.is_absolute() and (base_dir / candidate).is_file():
        candidate = base_dir / candidate
    try:
        file = resolve_scenario(candidate if candidate.is_file() else name)
        return tomllib.loads(file.read_text(encoding="utf-8")), name
    except ScenarioError as exc:
        ctx.fail("scenario", name, f"a built-in scenario name or a scenario file ({exc.allowed})")
    except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        ctx.fail("scenario", name, f"a readable scenario file ({exc})")


def _point_overrides(ctx: Checker, table: dict[str, Any]) -> list[dict[str, Any]]:
    """The overrides of each point: the grid's product, then the explicit points."""
    out: list[dict[str, Any]] = []
    raw = table.get("grid", {})
    # [grid] is one product; [[grid]] tables are several, their points one after the other
    grids = (
        [("grid", raw)]
        if isinstance(raw, dict)
        else [(f"grid[{k}]", g) for k, g in enumerate(ctx.array_of_tables("grid", raw), start=1)]
    )
    for where, g in grids:
        grid = _flatten(ctx.table(where, g))
        for key, values in grid.items():
            if not isinstance(values, list) or not values:
                ctx.fail(f"{where}.{key}", values, "a non-empty list of values (one per grid line)")
        if grid:
            names = list(grid)
            out.extend(
                dict(zip(names, combo, strict=True)) for combo in itertools.product(*grid.values())
            )
    for k, item in enumerate(ctx.array_of_tables("points", table.get("points", [])), start=1):
        over = _flatten(item)
        if not over:
            ctx.fail(f"points[{k}]", item, "at least one dotted scenario key = value")
        out.append(over)
    if not out:
        out.append({})  # no grid and no points: the base scenario alone
    return out
