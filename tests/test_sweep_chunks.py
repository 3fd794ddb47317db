"""Replicates computed in chunks (``first_replicate``) concatenate bit for bit to one run.

The sweep's tasks are (point, chunk of replicates); its outputs are the same for any
chunking only because of this property, at both levels and with both aggregate backends.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest

from swarmsim.aggregate import simulate_aggregate
from swarmsim.scenario import load_scenario
from swarmsim.vehicles import simulate_vehicles

#: Chunk boundaries of a run of 7 replicates (uneven on purpose, one chunk of one replicate).
CHUNKS = ((0, 3), (3, 4), (4, 7))


def _chunks_aggregate(sc, backend, detail):
    return [
        simulate_aggregate(sc, b - a, 5, 60, detail=detail, backend=backend, first_replicate=a)
        for a, b in CHUNKS
    ]


@pytest.mark.parametrize("backend", ["compiled", "numpy"])
@pytest.mark.parametrize("case", ["paper/case-2-2", "paper/case-3-3"])
def test_aggregate_chunks_concatenate_to_the_single_run(case, backend):
    sc = load_scenario(case)
    detail = (1, 3, 5)
    whole = simulate_aggregate(sc, 7, 5, 60, detail=detail, backend=backend)
    parts = _chunks_aggregate(sc, backend, detail)
    np.testing.assert_array_equal(np.concatenate([p.levels for p in parts]), whole.levels)
    np.testing.assert_array_equal(np.concatenate([p.in_transit for p in parts]), whole.in_transit)
    # the detailed replicates land in the chunk that holds them, under their own index
    assert [p.detail for p in parts] == [(1,), (3,), (5,)]
    np.testing.assert_array_equal(np.concatenate([p.u_c for p in parts]), whole.u_c)
    np.testing.assert_array_equal(np.concatenate([p.u_a for p in parts]), whole.u_a)
    frames = pd.concat([p.trajectories() for p in parts], ignore_index=True)
    pd.testing.assert_frame_equal(frames, whole.trajectories(), check_exact=True)
    routes = pd.concat([p.routes_frame() for p in parts], ignore_index=True)
    pd.testing.assert_frame_equal(routes, whole.routes_frame(), check_exact=True)


def test_aggregate_chunk_differs_from_the_chunk_at_zero():
    """The property is not vacuous: a chunk from 3 is not the chunk from 0."""
    sc = load_scenario("paper/case-2-2")
    at0 = simulate_aggregate(sc, 2, 5, 60)
    at3 = simulate_aggregate(sc, 2, 5, 60, first_replicate=3)
    assert not np.array_equal(at0.levels, at3.levels)
    assert at3.trajectories()["replicate"].unique().tolist() == [3, 4]


def test_first_replicate_must_not_be_negative():
    sc = load_scenario("paper/case-2-2")
    with pytest.raises(ValueError, match="first_replicate = -1"):
        simulate_aggregate(sc, 2, 5, 10, first_replicate=-1)


@pytest.mark.parametrize("mode", ["aggregate", "physical"])
def test_vehicle_chunks_concatenate_to_the_single_run(mode):
    sc = load_scenario("paper/case-3-2")
    if mode == "physical":
        sc = dataclasses.replace(sc, vehicles={"mode": "physical", "fleet": 9, "capacity": 45})
    whole = simulate_vehicles(sc, replicates=4, seed=3, steps=50, detail=(0, 2))
    parts = [
        simulate_vehicles(sc, replicates=b - a, seed=3, steps=50, detail=(0, 2), first_replicate=a)
        for a, b in ((0, 1), (1, 4))
    ]
    np.testing.assert_array_equal(np.concatenate([p.levels for p in parts]), whole.levels)
    np.testing.assert_array_equal(np.concatenate([p.in_transit for p in parts]), whole.in_transit)
    for name in ("trajectories", "trips", "routes"):
        got = pd.concat([p.tables()[name] for p in parts], ignore_index=True)
        pd.testing.assert_frame_equal(got, whole.tables()[name], check_exact=True)
