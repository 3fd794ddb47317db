"""Helpers of the recording tests: record a vehicle-level run's tables, read a .rrd back.

Imported as ``import rrd_helpers`` (pytest puts tests/ on sys.path)."""

from __future__ import annotations

import pyarrow as pa
from rerun.chunk import RrdReader

from swarmsim.recording import record_run
from swarmsim.recording.directory import levels_from_trajectories


def rrd_table(path, entity: str, component: str) -> pa.Table:
    """The temporal rows of ``component`` logged at ``entity`` in the recording ``path``:
    columns ``step``, ``sim_time`` and the component, in order of sim time."""
    chunks = (
        RrdReader(path)
        .stream()
        .filter(content=entity, is_static=False, components=component)
        .to_chunks()
    )
    t = pa.concat_tables(
        [
            pa.Table.from_batches([c.to_record_batch()]).select(["step", "sim_time", component])
            for c in chunks
        ]
    )
    return t.sort_by([("sim_time", "ascending")])


def record_vehicle_tables(path, factory, tables: dict, steps: int) -> None:
    """Record replicate 0 of a vehicle-level run from its ``tables()`` into ``path``."""
    record_run(
        path,
        factory=factory,
        levels=levels_from_trajectories(tables["trajectories"], 0, "trajectories"),
        steps=steps,
        routes_frame=tables["routes"],
        segments_frame=tables["segments"],
        trips_frame=tables["trips"],
        events_frame=tables["events"],
    )
