"""Floor geometry and colours of the recording, checked by hand."""

from __future__ import annotations

import numpy as np
import pytest

from swarmsim.factory import Factory, cycle, line
from swarmsim.recording.floor import (
    GRAPH_EXTENT_POINTS,
    NEGATIVE_RGB,
    STOCK_EMPTY_RGB,
    STOCK_FULL_RGB,
    FloorLayout,
    stock_bars,
    stock_colors,
)
from swarmsim.recording.record import storage, trailing_mean


@pytest.fixture
def line3() -> Factory:
    """PPs at x = 0, 10, 20 m on y = 0 (routes 1->2, 2->3)."""
    return Factory.from_graph(line(3), h=0.1, input_levels=0.0, output_levels=0.0)


def rgba(rgb, alpha=0xE6) -> int:
    r, g, b = rgb
    return (r << 24) | (g << 16) | (b << 8) | alpha


def test_layout_of_a_line(line3):
    lay = FloorLayout.from_factory(line3)
    assert lay.half_side == pytest.approx(2.0)  # 0.2 x the 10 m to the nearest PP
    np.testing.assert_allclose(lay.segments, [[[0, 0], [10, 0]], [[10, 0], [20, 0]]])
    # graph: centred, 400 UI points wide
    np.testing.assert_allclose(lay.graph_xy[:, 0], [-200, 0, 200])
    assert np.ptp(lay.graph_xy[:, 0]) == GRAPH_EXTENT_POINTS


def test_stock_bars_by_hand(line3):
    lay = FloorLayout.from_factory(line3)
    levels = np.array([[10.0, 5.0, 0.0, -5.0, 2.5, 10.0]])  # PP1 in/out, PP2 in/out, PP3 in/out
    centres, halves = stock_bars(lay, levels, scale=10.0)
    a = 2.0
    # PP 1 input: full bar, 2a high, standing on y = a (the frame's bottom on screen)
    np.testing.assert_allclose(centres[0, 0], [-a / 2, a - a])
    np.testing.assert_allclose(halves[0, 0], [0.4 * a, a])
    # PP 1 output: half full, right of centre
    np.testing.assert_allclose(centres[0, 1], [a / 2, a - a / 2])
    np.testing.assert_allclose(halves[0, 1], [0.4 * a, a / 2])
    # PP 2 output: -5 hangs below the frame by half its height
    np.testing.assert_allclose(centres[0, 3], [10 + a / 2, a + a / 2])
    assert halves[0, 2, 1] == 0.0


def test_stock_colors():
    c = stock_colors(np.array([0.0, 10.0, 20.0, -1.0]), scale=10.0)
    assert c.tolist() == [
        rgba(STOCK_EMPTY_RGB),
        rgba(STOCK_FULL_RGB),
        rgba(STOCK_FULL_RGB),
        rgba(NEGATIVE_RGB),
    ]


def test_storage_and_trailing_mean_by_hand():
    assert storage(np.array([[1.0, 3.0]])).tolist() == [1.0]  # 0.5 * (1 + 1)
    v = trailing_mean(np.array([1.0, 0.0, 0.0, 2.0]), window=2)
    np.testing.assert_allclose(v, [1.0, 0.5, 0.0, 1.0])


def test_layout_when_all_pps_coincide():
    g = cycle(3)
    for v in g.nodes:
        g.nodes[v]["pos"] = (5.0, 5.0)
    f = Factory.from_graph(g, h=0.1, input_levels=0.0, output_levels=0.0)
    lay = FloorLayout.from_factory(f)
    assert lay.half_side == 1.0
    assert np.isfinite(lay.graph_xy).all()


def test_nearest_distance_brute_force_equals_kd_tree(monkeypatch):
    """The numpy path (small floors) and the k-d tree path (large floors) agree, and ignore
    PPs that share a point."""
    import swarmsim.recording.floor as floor

    rng = np.random.default_rng(np.random.SeedSequence(7))
    xy = rng.uniform(0.0, 50.0, (300, 2))
    xy[17] = xy[3]  # two PPs at one point: not a distance of 0
    pairs = np.linalg.norm(xy[:, None] - xy[None], axis=2)
    want = pairs[pairs > 0].min()
    assert floor._nearest_positive_distance(xy) == pytest.approx(want, rel=1e-12)
    monkeypatch.setattr(floor, "_BRUTE_FORCE_MAX_PP", 10)
    assert floor._nearest_positive_distance(xy) == pytest.approx(want, rel=1e-12)
    assert floor._nearest_positive_distance(np.zeros((4, 2))) is None
