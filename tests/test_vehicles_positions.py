"""Sampling the vehicles' state segments: ``sample_segments`` against a plain loop."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from swarmsim.errors import SwarmsimError
from swarmsim.vehicles.floor import BLOCKED, STATES
from swarmsim.vehicles.positions import POSITION_STATES, sample_positions, sample_segments


def random_segments(rng: np.random.Generator, n_vehicles: int, horizon: float) -> list:
    """Segments tiling [0, horizon] per vehicle, with zero-length ones and every state."""
    out = []
    for _ in range(n_vehicles):
        cuts = np.sort(rng.choice(np.arange(1, 4 * horizon) / 4, size=rng.integers(0, 12)))
        edges = np.concatenate([[0.0], cuts, cuts[:2], [horizon]])  # repeated cuts: zero-length
        edges.sort()
        rows = []
        for t0, t1 in itertools.pairwise(edges):
            a, b = rng.uniform(0, 50, 2), rng.uniform(0, 50, 2)
            state = int(rng.integers(0, len(STATES)))
            rows.append([t0, t1, state, rng.integers(0, 5), *a, *b])
        out.append(np.array(rows))
    out.insert(2, np.empty((0, 8)))  # a vehicle without segments is left out
    return out


def by_loop(segments: list, t: float, v: int) -> tuple[float, float, int, int]:
    seg = segments[v]
    k = max(0, int(np.searchsorted(seg[:, 0], t, side="right")) - 1)  # last with t0 <= t
    t0, t1, state, route, ax, ay, bx, by = seg[k]
    frac = 1.0 if t1 == t0 else min(max((t - t0) / (t1 - t0), 0.0), 1.0)
    state = 1 if state == BLOCKED else state  # waiting at a full buffer: still loaded
    return ax + (bx - ax) * frac, ay + (by - ay) * frac, int(state), int(route)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_sample_segments_equals_a_loop(seed):
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    segments = random_segments(rng, 7, 10.0)
    times = np.concatenate([np.arange(41) / 4, rng.uniform(-1, 11, 30)])  # before, after too
    s = sample_segments(segments, times)
    assert s.vehicles.tolist() == [v for v, seg in enumerate(segments) if len(seg)]
    assert np.all(np.diff(s.times) >= 0)
    for i, t in enumerate(s.times):
        for j, v in enumerate(s.vehicles):
            x, y, state, route = by_loop(segments, t, v)
            assert s.x[i, j] == pytest.approx(x, abs=1e-9)
            assert s.y[i, j] == pytest.approx(y, abs=1e-9)
            assert (s.state[i, j], s.route[i, j]) == (state, route)
    assert set(np.unique(s.state)) <= set(range(len(POSITION_STATES)))


def test_sample_positions_rows_are_the_samples_time_major():
    rng = np.random.default_rng(np.random.SeedSequence(5))
    segments = random_segments(rng, 4, 6.0)
    times = np.arange(25) / 4
    s, frame = sample_segments(segments, times), sample_positions(segments, times)
    assert len(frame) == s.x.size
    np.testing.assert_array_equal(frame["x"].to_numpy().reshape(s.x.shape), s.x)
    np.testing.assert_array_equal(frame["vehicle"].to_numpy()[: s.vehicles.size], s.vehicles)
    np.testing.assert_array_equal(frame["time"].to_numpy()[:: s.vehicles.size], times)
    assert frame["state"].astype(str).tolist()[: s.vehicles.size] == [
        POSITION_STATES[k] for k in s.state[0]
    ]


def test_no_segments_or_no_times_give_empty_samples():
    assert sample_segments([], np.arange(3.0)).x.shape == (3, 0)
    assert len(sample_positions([np.empty((0, 8))], np.arange(3.0))) == 0
    assert sample_segments(random_segments(np.random.default_rng(1), 2, 3.0), []).x.shape[0] == 0


def test_position_samples_of_a_replicate_without_detail_is_an_error():
    from swarmsim.scenario.builtin import resolve_scenario
    from swarmsim.scenario.loader import load_scenario
    from swarmsim.vehicles import simulate_vehicles

    res = simulate_vehicles(load_scenario(resolve_scenario("paper/case-1")), 2, steps=5)
    assert res.position_samples(0, np.arange(6.0)).x.shape[0] == 6
    with pytest.raises(SwarmsimError, match=r"replicate = 1: no vehicle detail.*\[0\]"):
        res.position_samples(1, np.arange(6.0))


def test_segment_state_codes_are_position_state_codes():
    """The segments' state codes are used as POSITION_STATES codes without a lookup (only
    ``blocked`` is mapped, to ``loaded``): the two tuples must agree name by name."""
    assert STATES[: len(POSITION_STATES)] == POSITION_STATES
    assert STATES[BLOCKED] == "blocked" and len(POSITION_STATES) <= BLOCKED


def test_segments_table_round_trip_samples_the_same():
    """segments.parquet rows give back segments that sample exactly as the originals, in
    any row order (a zero-length segment still comes before the one starting with it)."""
    from swarmsim.vehicles.positions import SEGMENT_COLUMNS, segments_frame, segments_from_frame

    rng = np.random.default_rng(np.random.SeedSequence(9))
    segments = random_segments(rng, 6, 8.0)
    frame = segments_frame(segments)
    assert tuple(frame.columns) == SEGMENT_COLUMNS
    assert "blocked" not in set(frame["state"].astype(str))  # written as loaded
    times = np.arange(33) / 4
    want = sample_segments(segments, times)
    for rows in (frame, frame.sample(frac=1.0, random_state=1)):
        got = sample_segments(segments_from_frame(rows), times)
        for field in ("vehicles", "x", "y", "state", "route"):
            np.testing.assert_array_equal(getattr(got, field), getattr(want, field))


def test_the_recording_checks_the_columns_the_vehicle_level_writes():
    """segments.parquet's columns are named twice: where they are written and where a
    recording checks them (swarmsim.recording.inputs must not import the vehicle level)."""
    from swarmsim.recording import inputs
    from swarmsim.vehicles import positions

    assert inputs.SEGMENT_COLUMNS == positions.SEGMENT_COLUMNS
    assert tuple(positions.segments_frame([]).columns) == positions.SEGMENT_COLUMNS
