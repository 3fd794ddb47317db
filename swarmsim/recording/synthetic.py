"""Synthetic vehicle traffic for benchmarks and demos (not a simulator).

Vehicles wander the factory's routes: each waits a random whole number of steps at a PP,
then drives one route leaving it (loaded), or drives back against an arriving route
(virtual), taking a random whole number of steps. The output has the columns of
``trips.parquet`` and ``positions.parquet`` so that the recording can be exercised at
scale before (or without) the vehicle-level simulator.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from swarmsim.factory.factory import Factory
from swarmsim.recording.floor import FloorLayout
from swarmsim.recording.motion import sample_ticks, tracks_from_trips
from swarmsim.recording.palette import STATES
from swarmsim.vehicles.replicate import TRIP_COLUMNS

__all__ = ["synthetic_positions", "synthetic_trips"]


def synthetic_trips(
    factory: Factory,
    n_vehicles: int,
    steps: int,
    rng: np.random.Generator,
    *,
    max_wait: int = 2,
    max_trip: int = 5,
) -> pd.DataFrame:
    """``trips.parquet``-like rows of ``n_vehicles`` vehicles over ``steps`` steps."""
    out_routes = [np.flatnonzero(factory.route_source == i) for i in range(factory.n_pp)]
    in_routes = [np.flatnonzero(factory.route_dest == i) for i in range(factory.n_pp)]
    rows: list[tuple] = []
    for v in range(n_vehicles):
        here = int(rng.integers(factory.n_pp))
        t = float(rng.integers(0, max_wait + 1))
        while t < steps:
            virtual = rng.random() < 0.2 and in_routes[here].size > 0
            choices = in_routes[here] if virtual else out_routes[here]
            k = int(rng.choice(choices))
            s, d = factory.routes[k]
            there = int(s if virtual else d)
            arrive = t + float(rng.integers(1, max_trip + 1))
            kind = "virtual" if virtual else "loaded"
            rows.append((v, k + 1, here + 1, there + 1, -1 if virtual else 1, kind, t, arrive))
            here, t = there, arrive + float(rng.integers(0, max_wait + 1))
    return pd.DataFrame(
        rows,
        columns=list(TRIP_COLUMNS),
    )


def synthetic_positions(
    factory: Factory, trips: pd.DataFrame, steps: int, samples_per_step: int
) -> pd.DataFrame:
    """``positions.parquet``-like rows sampled from ``trips`` at ``samples_per_step``."""
    ticks = sample_ticks(steps, samples_per_step)
    tracks = tracks_from_trips(trips, ticks, FloorLayout.from_factory(factory))
    n_ticks, n_veh = tracks.state.shape
    # Route of each sample: the trip under way, 0 when idle (looked up per vehicle).
    route = np.zeros((n_ticks, n_veh), dtype=np.int64)
    for j, vid in enumerate(tracks.ids):
        tv = trips[trips["vehicle"] == vid]
        dep, arr, rt = (tv[c].to_numpy() for c in ("depart", "arrive", "route"))
        idx = np.searchsorted(dep, ticks, side="right") - 1
        ok = (idx >= 0) & (ticks <= arr[np.maximum(idx, 0)])
        route[:, j] = np.where(ok, rt[np.maximum(idx, 0)], 0)
    return pd.DataFrame(
        {
            "time": np.repeat(ticks, n_veh),
            "vehicle": np.tile(tracks.ids, n_ticks),
            "x": tracks.xy[..., 0].ravel().astype(float),
            "y": tracks.xy[..., 1].ravel().astype(float),
            "state": pd.Categorical.from_codes(
                tracks.state.ravel().astype(np.int64), categories=list(STATES)
            ),
            "route": route.ravel(),
        }
    )
