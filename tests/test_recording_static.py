"""The static part of a recording read back: graph, floor, vehicle labels, legend, blueprint."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pyarrow as pa
import pytest
import rerun as rr
from rerun.chunk import RrdReader

from swarmsim.factory import Factory, star
from swarmsim.recording import record_run
from swarmsim.recording.floor import STATE_RGB, STATES

T = 4


pytestmark = pytest.mark.usefixtures("strict_rerun")


@pytest.fixture
def star4() -> Factory:
    """Fork-join 1 -> 2, 1 -> 3, 2 -> 4, 3 -> 4 (PP ids 1..4)."""
    return Factory.from_graph(star(4), h=0.1, input_levels=1.0, output_levels=2.0)


@pytest.fixture
def rrd(tmp_path, star4):
    # vehicles 12 and 5, idle all run long at PP 1 and PP 4
    (x1, y1), (x4, y4) = star4.positions[0], star4.positions[3]
    segments = pd.DataFrame(
        [(12, 0.0, T, "idle", 0, x1, y1, x1, y1), (5, 0.0, T, "idle", 0, x4, y4, x4, y4)],
        columns=["vehicle", "t0", "t1", "state", "route", "ax", "ay", "bx", "by"],
    )
    path = tmp_path / "static.rrd"
    levels = np.arange((T + 1) * 8, dtype=float).reshape(T + 1, 8)
    record_run(path, factory=star4, levels=levels, steps=T, segments_frame=segments)
    return path


def static(path, entity: str) -> pa.Table:
    (chunk,) = RrdReader(path).stream().filter(content=entity, is_static=True).to_chunks()
    return pa.Table.from_batches([chunk.to_record_batch()])


def cell(table: pa.Table, component: str):
    return table.column(component).to_pylist()[0]


def test_graph_nodes_and_edges_are_the_factory(rrd, star4):
    g = static(rrd, "/factory/graph")
    assert cell(g, "GraphNodes:node_ids") == ["1", "2", "3", "4"]
    assert cell(g, "GraphNodes:labels") == ["PP 1", "PP 2", "PP 3", "PP 4"]
    edges = sorted((e["first"], e["second"]) for e in cell(g, "GraphEdges:edges"))
    assert edges == [("1", "2"), ("1", "3"), ("2", "4"), ("3", "4")]
    assert cell(g, "GraphEdges:graph_type") == [rr.components.GraphType.Directed.value]


def test_floor_routes_frames_and_vehicle_labels(rrd, star4):
    strips = np.array(cell(static(rrd, "/factory/floor/routes"), "LineStrips2D:strips"))
    xy = star4.positions
    want = np.stack([xy[star4.route_source], xy[star4.route_dest]], axis=1)
    np.testing.assert_allclose(strips, want, atol=1e-5)  # float32 in the file
    frames = static(rrd, "/factory/floor/pps")
    np.testing.assert_allclose(np.array(cell(frames, "Boxes2D:centers")), xy, atol=1e-5)
    assert cell(frames, "Boxes2D:labels") == ["PP 1", "PP 2", "PP 3", "PP 4"]
    # labels are the vehicle ids, in the order of the points (ids sorted)
    assert cell(static(rrd, "/factory/floor/vehicles"), "Points2D:labels") == ["5", "12"]


def test_state_legend_maps_class_ids_to_names_and_colours(rrd):
    (ctx,) = cell(static(rrd, "/factory/floor"), "AnnotationContext:context")
    assert len(ctx) == len(STATES)
    for k, entry in enumerate(sorted(ctx, key=lambda e: e["class_id"])):
        name = STATES[k]
        info = entry["class_description"]["info"]
        assert (entry["class_id"], info["label"]) == (k, name)
        r, g, b = STATE_RGB[name]
        assert info["color"] == (r << 24) | (g << 16) | (b << 8) | 0xFF


def test_default_blueprint_has_the_four_views(rrd):
    reader = RrdReader(rrd)
    (bp,) = reader.blueprints()
    views = set()
    for chunk in reader.stream(store=bp).to_chunks():
        t = pa.Table.from_batches([chunk.to_record_batch()])
        if "ViewBlueprint:class_identifier" in t.column_names:
            views.add(
                (
                    t.column("ViewBlueprint:class_identifier").to_pylist()[0][0],
                    t.column("ViewBlueprint:display_name").to_pylist()[0][0],
                    t.column("ViewBlueprint:space_origin").to_pylist()[0][0],
                )
            )
    assert views == {
        ("2D", "Floor", "/factory"),
        ("Graph", "Topology", "/factory/graph"),
        ("TimeSeries", "Buffers", "/buffers"),
        ("TimeSeries", "Routes", "/routes"),
        ("TimeSeries", "Stability", "/stability"),
        ("TextLog", "Events", "/events"),
    }
