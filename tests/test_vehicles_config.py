"""The [vehicles] table: defaults, and bad input named by key and value."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarmsim.errors import ScenarioError
from swarmsim.factory import Factory, cycle
from swarmsim.vehicles import VehicleConfig

SOURCE = "floor.toml"


@pytest.fixture
def factory() -> Factory:
    return Factory.from_graph(
        cycle(3), h=0.1, input_levels=[5.0, 10.0, 0.0], output_levels=[2.0, 0.0, 30.0]
    )


def cfg(table, factory):
    return VehicleConfig.from_table(table, source=SOURCE, factory=factory)


def test_defaults(factory):
    c = cfg({}, factory)
    assert c.mode == "aggregate"
    assert c.fleet is None  # auto
    assert c.speed == 10.0
    assert np.all(np.isinf(c.capacity_input)) and np.all(np.isinf(c.capacity_output))
    assert c.transit.model == "transport"
    assert c.breakdowns is None
    assert c.position_interval == 1.0


def test_good_table(factory):
    c = cfg(
        {
            "mode": "physical",
            "fleet": 7,
            "speed": 2.5,
            "capacity": {"input": [10, 20, 30], "output": 40},
            "transit": {"model": "distance", "jitter": 0.2},
            "breakdowns": {"rate": 0.01, "mttr": 5},
        },
        factory,
    )
    assert (c.mode, c.fleet, c.speed) == ("physical", 7, 2.5)
    assert c.capacity_input.tolist() == [10.0, 20.0, 30.0]
    assert c.capacity_output.tolist() == [40.0] * 3
    assert c.transit.jitter == 0.2
    assert c.breakdowns.mtbf == pytest.approx(100.0) and c.breakdowns.mttr == 5.0


@pytest.mark.parametrize(
    ("table", "key", "value"),
    [
        ({"fleet": 0}, "vehicles.fleet", 0),
        ({"fleet": -3}, "vehicles.fleet", -3),
        ({"fleet": 2.5}, "vehicles.fleet", 2.5),
        ({"fleet": 10**9}, "vehicles.fleet", 10**9),  # above MAX_FLEET
        ({"speed": -1.0}, "vehicles.speed", -1.0),
        ({"speed": 0}, "vehicles.speed", 0),
        ({"speed": math.inf}, "vehicles.speed", math.inf),
        ({"capacity": 20}, "vehicles.capacity", 20),  # PP 3 starts with 30 in its output
        ({"capacity": {"input": [5, 9, 1]}}, "vehicles.capacity.input", [5, 9, 1]),
        ({"capacity": -1}, "vehicles.capacity", -1),
        ({"capacity": {"inbox": 5}}, "vehicles.capacity.inbox", 5),
        ({"breakdowns": {"rate": 1.5, "mttr": 3}}, "vehicles.breakdowns.rate", 1.5),
        ({"breakdowns": {"rate": -0.1, "mttr": 3}}, "vehicles.breakdowns.rate", -0.1),
        ({"breakdowns": {"rate": 0, "mttr": 3}}, "vehicles.breakdowns.rate", 0),
        ({"breakdowns": {"mtbf": 0, "mttr": 3}}, "vehicles.breakdowns.mtbf", 0),
        ({"breakdowns": {"mtbf": 0.5, "mttr": 3}}, "vehicles.breakdowns.mtbf", 0.5),  # rate 2
        ({"breakdowns": {"mtbf": 10, "mttr": -2}}, "vehicles.breakdowns.mttr", -2),
        ({"breakdowns": "often"}, "vehicles.breakdowns", "often"),
        ({"mode": "phisical"}, "vehicles.mode", "phisical"),
        ({"mode": "Aggregate"}, "vehicles.mode", "Aggregate"),
        ({"transit": {"model": "teleport"}}, "vehicles.transit.model", "teleport"),
        ({"transit": {"model": "trip", "min": 5, "max": 2}}, "vehicles.transit.max", 2),
        ({"transit": {"model": "fixed", "steps": -1}}, "vehicles.transit.steps", -1),
        ({"transit": {"model": "fixed", "steps": 2, "jitter": 1}}, "vehicles.transit.jitter", 1),
        ({"transit": {"model": "distance"}}, "vehicles.transit.model", "distance"),  # aggregate
        ({"position_interval": 0}, "vehicles.position_interval", 0),
        ({"fleeet": 3}, "vehicles.fleeet", 3),
    ],
)
def test_bad_input_names_key_and_value(factory, table, key, value):
    with pytest.raises(ScenarioError) as info:
        cfg(table, factory)
    err = info.value
    assert err.source == SOURCE
    assert err.key == key
    assert err.value == value
    msg = str(err)
    assert SOURCE in msg and key in msg and repr(value) in msg


def test_capacity_message_names_the_pp(factory):
    with pytest.raises(ScenarioError, match=r"PP 3 starts with 30 units in its output"):
        cfg({"capacity": 20}, factory)


def test_physical_rejects_negative_initial_stock():
    f = Factory.from_graph(cycle(3), h=0.1, input_levels=[1.0, -2.0, 0.0], output_levels=0.0)
    assert cfg({}, f).mode == "aggregate"  # the aggregate model allows it
    with pytest.raises(ScenarioError, match="PP 2 starts with input level -2"):
        cfg({"mode": "physical"}, f)


def test_overrides(factory):
    c = cfg({"mode": "physical", "fleet": 3}, factory)
    assert c.with_overrides(fleet=9).fleet == 9
    assert c.with_overrides(mode="aggregate").mode == "aggregate"
    with pytest.raises(ScenarioError, match=r"vehicles\.fleet"):
        c.with_overrides(fleet=0)
    with pytest.raises(ScenarioError, match=r"vehicles\.mode"):
        c.with_overrides(mode="physics")


def test_aggregate_mode_reports_ignored_keys(factory):
    c = cfg({"capacity": 50, "breakdowns": {"mtbf": 10, "mttr": 1}}, factory)
    assert c.ignored_in_aggregate() == ["capacity", "breakdowns"]
    assert cfg({"mode": "physical", "capacity": 50}, factory).ignored_in_aggregate() == []


def test_an_automatic_fleet_too_large_to_build_is_refused(factory):
    # A speed of 1e-6 m/step makes every layout trip last about 10^7 steps: "auto" would
    # build one vehicle per step of it, per route. The error comes before any is built.
    import dataclasses

    from swarmsim.control.spec import ControlSpec
    from swarmsim.scenario.model import Scenario, TransportSpec
    from swarmsim.vehicles import simulate_vehicles

    table = {"mode": "physical", "speed": 1e-6, "transit": {"model": "distance"}}
    sc = Scenario(
        name="slow",
        steps=5,
        seed=1,
        factory=factory,
        control=ControlSpec(law="consensus", normalizer="arctan", gain=0.3),
        transport=TransportSpec("fixed", np.zeros(factory.n_routes, dtype=np.int64)),
        vehicles=table,
        source=SOURCE,
    )
    with pytest.raises(ScenarioError, match=r"automatic fleet would be .* vehicles") as info:
        simulate_vehicles(sc)
    assert (info.value.source, info.value.key, info.value.value) == (
        SOURCE,
        "vehicles.fleet",
        "auto",
    )
    # With a fleet given, the same floor runs.
    res = simulate_vehicles(dataclasses.replace(sc, vehicles={**table, "fleet": 3}))
    assert res.summary()["fleet"] == 3
