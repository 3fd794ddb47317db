"""The autonomous vehicles' decisions in a rerun recording: each is a line of /events."""

from __future__ import annotations

import pytest
from rrd_helpers import record_vehicle_tables, rrd_table

from swarmsim.scenario.loader import load_scenario
from swarmsim.vehicles import simulate_vehicles

pytestmark = pytest.mark.usefixtures("strict_rerun")


def event_texts(path) -> list[str]:
    t = rrd_table(path, "/events", "TextLog:text")
    return [v[0] for v in t.column("TextLog:text").to_pylist()]


def test_decisions_are_recorded_as_events(tmp_path):
    sc = load_scenario("paper/case-2-3")
    sc = sc.with_overrides(
        {"vehicles": {"mode": "physical", "dispatch": "autonomous", "fleet": 12}}
    )
    res = simulate_vehicles(sc, replicates=1, seed=2, steps=60)
    tabs = res.tables()
    path = tmp_path / "auto.rrd"
    record_vehicle_tables(path, sc.factory, tabs, 60)
    texts = event_texts(path)
    decisions = [t for t in texts if t.startswith("[decision] ")]
    s = res.summary()
    assert sum("takes a unit on route" in t for t in decisions) == s["dispatched"] > 0
    assert sum("moves on to PP" in t for t in decisions) == s["trips_empty"] > 0
    assert len(texts) == len(tabs["events"])
