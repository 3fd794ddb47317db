"""``record_directory``: a recording from a results directory already on disk.

Reads the files of docs/architecture.md ("Result files") for one replicate and calls
:func:`~swarmsim.recording.record.record_run`. Only ``summary.json`` and
``trajectories.parquet`` are required; routes, segments (the vehicles), trips (their lost
dispatches) and events are drawn when present. The factory (layout included) and the
disturbances come from the directory's ``scenario.toml`` through the scenario loader (see
:func:`load_factory` for the fallbacks).
"""

from __future__ import annotations

import json
import os
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import networkx as nx
import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from swarmsim.errors import ScenarioError
from swarmsim.factory.factory import Factory
from swarmsim.recording.inputs import EVENT_COLUMNS, RESULT_TABLES, RecordingError, check_rrd_target
from swarmsim.recording.motion import VehicleTracks
from swarmsim.recording.record import record_run
from swarmsim.scenario.builtin import resolve_scenario
from swarmsim.scenario.loader import load_scenario
from swarmsim.scenario.model import Scenario

__all__ = ["RESULT_TABLES", "levels_from_trajectories", "load_factory", "record_directory"]


def record_directory(
    result_dir: str | os.PathLike,
    rrd_path: str | os.PathLike,
    replicate: int = 0,
    *,
    samples_per_step: int = 4,
    spawn: bool = False,
    scenario: Scenario | None = None,
    tables: Mapping[str, pd.DataFrame | None] | None = None,
    vehicle_tracks: VehicleTracks | None = None,
    summary: Mapping[str, Any] | None = None,
) -> Path:
    """Record replicate ``replicate`` of the run in ``result_dir`` to ``rrd_path``.

    ``scenario``, the run's scenario when the caller has it, stands for ``scenario.toml``
    (its factory and its disturbances). ``tables`` maps result file names without
    ``.parquet`` (:data:`RESULT_TABLES`) to frames already in memory, e.g. the
    ``result.tables()`` that ``swarmsim run`` has just written: those files are then not read
    back (``None`` for a table the run does not have: the file is not looked for either).
    ``vehicle_tracks`` are vehicle positions already sampled at the recording's ticks (see
    :func:`record_run`); ``segments.parquet`` is then not read. ``summary`` is the content of
    ``summary.json`` when the caller has it: with it, ``scenario`` and every table the
    recording draws given, nothing is read from ``result_dir`` (``swarmsim run --rerun``
    records from memory). Sim time per step is ``summary["step_seconds"]`` when the summary
    has it, else 1 s.
    """
    check_rrd_target(rrd_path, "record_directory", "rrd_path")  # before reading anything
    root = Path(result_dir)
    if summary is None:
        if not root.is_dir():
            raise RecordingError(
                str(root), "result_dir", str(root), "an existing results directory"
            )
        summary = _read_summary(root / "summary.json")
    else:
        summary = dict(summary)
    steps = summary.get("steps")
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
        raise RecordingError(str(root / "summary.json"), "steps", steps, "an integer >= 1")
    design = summary.get("design") or {}
    given = dict(tables or {})
    unknown = sorted(set(given) - set(RESULT_TABLES))
    if unknown:
        raise RecordingError(
            "record_directory", "tables", unknown, f"names among {', '.join(RESULT_TABLES)}"
        )

    def table(name: str, required: bool = False) -> pd.DataFrame | None:
        if name in given:
            return given[name]
        # only the recorded replicate's rows are read (a file may hold thousands)
        return _read(root / f"{name}.parquet", required=required, replicate=replicate)

    traj = table("trajectories", required=True)
    levels = levels_from_trajectories(traj, replicate, root / "trajectories.parquet")
    if scenario is None:
        factory, scenario = load_factory(root, summary, levels[0])
    else:
        factory = scenario.factory
    delays = _delays(design, factory, root / "summary.json")
    frames = dict.fromkeys(RESULT_TABLES[1:])
    for name in ("routes", "segments", "trips", "events"):
        if name != "segments" or vehicle_tracks is None:
            frames[name] = _replicate_rows(table(name), replicate)
    # a vehicle-level directory written before segments.parquet existed
    before_segments = (root / "positions.parquet").is_file() and not (
        root / "segments.parquet"
    ).is_file()
    if vehicle_tracks is None and "segments" not in given and before_segments:
        raise RecordingError(
            str(root),
            "segments.parquet",
            None,
            "a vehicle-level results directory with this file (the vehicles' motion; "
            "positions.parquet is not recorded): run `swarmsim run --model vehicle` again",
        )
    events = _with_disturbances(frames["events"], scenario, steps)
    try:
        return record_run(
            rrd_path,
            factory=factory,
            levels=levels,
            steps=steps,
            routes_frame=frames["routes"],
            segments_frame=frames["segments"],
            trips_frame=frames["trips"],
            events_frame=events,
            vehicle_tracks=vehicle_tracks,
            samples_per_step=samples_per_step,
            spawn=spawn,
            delays=delays,
            step_seconds=float(summary.get("step_seconds", 1.0)),
            name=f"{summary.get('scenario', factory.name)} (replicate {replicate})",
        )
    except RecordingError as exc:
        if exc.source in RESULT_TABLES and exc.source not in given:
            # record_run names a frame ("trips"); here it came from a file: name the file
            file = str(root / f"{exc.source}.parquet")
            raise RecordingError(file, exc.key, exc.value, exc.allowed) from None
        raise


def levels_from_trajectories(
    frame: pd.DataFrame, replicate: int, source: str | os.PathLike
) -> np.ndarray:
    """``(T+1, 2N)`` levels of one replicate from ``trajectories.parquet`` rows."""
    src = str(source)
    for col in ("replicate", "step", "pp", "buffer", "level"):
        if col not in frame.columns:
            raise RecordingError(src, "columns", sorted(frame.columns), f"must include {col}")
    rows = frame[frame["replicate"] == replicate]
    if rows.empty:
        raise RecordingError(
            src,
            "replicate",
            replicate,
            f"one of the replicates in the file: {_listed(frame['replicate'])}",
        )
    buffer = rows["buffer"].astype(str)
    if not buffer.isin(("input", "output")).all():
        raise RecordingError(
            src, "buffer", buffer[~buffer.isin(("input", "output"))].iloc[0], "input or output"
        )
    step = rows["step"].to_numpy(dtype=np.int64)
    col = 2 * (rows["pp"].to_numpy(dtype=np.int64) - 1) + (buffer == "output").to_numpy(
        dtype=np.int64
    )
    n_steps, n_buf = int(step.max()) + 1, int(col.max()) + 1
    if step.min() < 0 or col.min() < 0 or len(rows) != n_steps * n_buf:
        raise RecordingError(
            src, "rows", len(rows), f"one row per step 0..{n_steps - 1}, PP and buffer"
        )
    levels = np.full((n_steps, n_buf), np.nan)
    levels[step, col] = rows["level"].to_numpy(dtype=float)
    if np.isnan(levels).any():
        raise RecordingError(
            src, "(step, pp, buffer)", "duplicate rows", "one row per step, PP and buffer"
        )
    return levels


def load_factory(
    root: Path, summary: dict[str, Any], initial: np.ndarray
) -> tuple[Factory, Scenario | None]:
    """The factory of the run in ``root`` and its scenario when one is found.

    The scenario is the directory's ``scenario.toml`` when it holds a ``[factory]`` table,
    else ``summary["source"]`` (a file or built-in name, e.g. for a built-in scenario whose
    copy is only a comment). Without either, the factory is built from
    ``summary.design.routes`` with a seeded spring layout. The routes must match
    ``design.routes`` when the summary lists them.
    """
    scenario = _find_scenario(root, summary)
    routes = (summary.get("design") or {}).get("routes")
    if scenario is not None:
        factory = scenario.factory
    elif routes:
        g = nx.DiGraph()
        g.add_nodes_from(range(1, initial.size // 2 + 1))
        g.add_edges_from(tuple(r) for r in routes)
        # The recording draws the layout only; the gain is a valid placeholder.
        factory = Factory.from_graph(
            g, h=0.5, input_levels=initial[0::2], output_levels=initial[1::2]
        )
    else:
        raise RecordingError(
            str(root), "scenario.toml", None, "a scenario with a [factory] table or design.routes"
        )
    if routes is not None and _labels(routes) != _labels(factory.route_labels()):
        raise RecordingError(
            str(root / "summary.json"),
            "design.routes",
            routes,
            f"the scenario's routes {factory.route_labels()}",
        )
    return factory, scenario


def _listed(replicates: pd.Series) -> str:
    """The replicates of a file, short: ``0..1999`` when they run without a gap."""
    have = sorted(int(r) for r in pd.unique(replicates))
    if have and have == list(range(have[0], have[-1] + 1)) and len(have) > 3:
        return f"{have[0]}..{have[-1]}"
    return str(have[:10]) + (f" and {len(have) - 10} more" if len(have) > 10 else "")


def _labels(routes) -> list[list[str]]:
    return [[str(p) for p in r] for r in routes]


def _find_scenario(root: Path, summary: dict[str, Any]) -> Scenario | None:
    copy = root / "scenario.toml"
    if copy.is_file():
        with copy.open("rb") as fh:
            if "factory" in tomllib.load(fh):
                return load_scenario(copy)
    source = summary.get("source")
    if isinstance(source, str) and source:
        try:
            return load_scenario(resolve_scenario(source))
        except ScenarioError:
            return None  # e.g. a file that has moved since the run: fall back to the routes
    return None


def _read_summary(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise RecordingError(
            str(path.parent), "summary.json", None, "a results directory with summary.json"
        )
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise RecordingError(str(path), "json", str(exc), "valid JSON") from None


def _read(path: Path, required: bool = False, replicate: int | None = None) -> pd.DataFrame | None:
    """A result file as a frame (None when absent and not ``required``); with ``replicate``,
    only that replicate's rows when the file has a ``replicate`` column, and for a required
    file without them a RecordingError listing the replicates it has."""
    if not path.is_file():
        if required:
            raise RecordingError(
                str(path.parent), path.name, None, "a results directory with this file"
            )
        return None
    try:
        has_replicate = "replicate" in pq.read_schema(path).names
        if replicate is None or not has_replicate:
            return pd.read_parquet(path)
        frame = pd.read_parquet(path, filters=[("replicate", "==", int(replicate))])
        if required and frame.empty:
            have = pd.read_parquet(path, columns=["replicate"])["replicate"]
            raise RecordingError(
                str(path),
                "replicate",
                replicate,
                f"one of the replicates in the file: {_listed(have)}",
            )
        return frame
    except (pa.ArrowException, OSError) as exc:
        raise RecordingError(
            str(path), "parquet", str(exc).split("\n")[0], "a parquet file written by swarmsim"
        ) from None


def _replicate_rows(frame: pd.DataFrame | None, replicate: int) -> pd.DataFrame | None:
    if frame is None or "replicate" not in frame.columns:
        return frame
    rows = frame[frame["replicate"] == replicate]
    return rows if len(rows) else None


def _delays(design: dict[str, Any], factory: Factory, source: Path) -> np.ndarray | None:
    delays = design.get("delays")
    if delays is None:
        return None
    arr = np.asarray(delays, dtype=float)
    if arr.shape != (factory.n_routes,) or (arr < 0).any() or not np.all(arr == np.round(arr)):
        raise RecordingError(
            str(source), "design.delays", delays, f"{factory.n_routes} integer delays >= 0 (steps)"
        )
    return arr.astype(np.int64)


def _with_disturbances(
    events: pd.DataFrame | None, scenario: Scenario | None, steps: int
) -> pd.DataFrame | None:
    """Add the scenario's disturbances when ``events.parquet`` does not list any (those after
    the last step, e.g. of a run shortened with ``--steps``, are left out)."""
    if events is not None and (events["kind"].astype(str) == "disturbance").any():
        return events
    rows = [
        (
            float(d.step),
            "disturbance",
            f"disturbance: {d.amount:+g} units at PP "
            f"{scenario.factory.pp_ids[d.pp]} {d.buffer} buffer",
        )
        for d in (scenario.disturbances if scenario is not None else ())
        if 0 <= d.step <= steps
    ]
    if not rows:
        return events
    extra = pd.DataFrame(rows, columns=list(EVENT_COLUMNS))
    return extra if events is None else pd.concat([events[list(EVENT_COLUMNS)], extra])
