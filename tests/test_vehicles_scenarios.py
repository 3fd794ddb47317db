"""The shipped vehicle scenarios load, validate and run with a sound ledger."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from swarmsim.scenario.loader import load_scenario
from swarmsim.vehicles import VehicleConfig, simulate_vehicles

FOLDER = Path(__file__).resolve().parents[1] / "scenarios" / "vehicles"
FILES = sorted(FOLDER.glob("*.toml"))


def test_there_are_vehicle_scenarios():
    assert len(FILES) >= 4


@pytest.mark.parametrize("path", FILES, ids=[p.stem for p in FILES])
def test_vehicle_scenario_runs(path):
    sc = load_scenario(path)
    cfg = VehicleConfig.from_table(sc.vehicles, source=sc.source, factory=sc.factory)
    assert cfg.mode == sc.vehicles.get("mode", "aggregate")
    res = simulate_vehicles(sc, replicates=2, seed=1, steps=60, config=cfg)
    assert res.levels.shape == (2, 61, sc.factory.n_buffers)
    assert np.abs(res.ledger_error()).max() <= 1e-9
    if cfg.mode == "physical":
        assert res.levels.min() >= 0.0
    s = res.summary()
    assert s["mode"] == cfg.mode and s["des_events"] > 0


def test_builtin_name_resolves():
    sc = load_scenario("vehicles/case-2-3-floor")
    assert sc.vehicles["mode"] == "physical"
