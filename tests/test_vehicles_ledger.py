"""Every unit is accounted for at every step: buffers + on vehicles = initial + flows +
disturbances (to 1e-9), in both modes, with capacities and breakdowns."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from swarmsim.scenario.loader import load_scenario
from swarmsim.scenario.model import TransportSpec
from swarmsim.vehicles import simulate_vehicles

LEDGER_TOL = 1e-9


def nominal_external(sc, steps: int) -> np.ndarray:
    """``(T+1,)`` flows and disturbances the scenario asks for, summed up to x(t)."""
    t = np.arange(steps + 1)
    total = sc.flow_vector().sum() * t
    for d in sc.disturbances:
        total = total + np.where(t >= d.step, d.amount, 0.0)
    return total


def with_vehicles(sc, **table):
    return dataclasses.replace(sc, vehicles=table)


def per_trip(sc):
    """The same factory with a delay drawn anew for every dispatch in [3, 7]."""
    m = sc.factory.n_routes
    tr = TransportSpec("trip", np.full(m, 7), low=3, high=7)
    return dataclasses.replace(sc, transport=tr)


@pytest.mark.parametrize(
    "name", ["paper/case-1", "paper/case-2-3", "paper/case-3-3", "examples/custom-graph"]
)
def test_aggregate_mode_ledger(name):
    sc = load_scenario(name)
    res = simulate_vehicles(sc, replicates=4, seed=9, steps=200)
    want = sc.factory.x0.sum() + nominal_external(sc, 200)
    total = res.levels.sum(axis=2) + res.in_transit
    assert np.abs(total - want).max() <= LEDGER_TOL
    np.testing.assert_allclose(res.external - nominal_external(sc, 200), 0.0, atol=LEDGER_TOL)
    if sc.transport.max_delay > 0:
        assert np.abs(res.in_transit).max() > 0  # units really were on vehicles
    else:  # no delay: every unit is delivered within its step
        assert not res.in_transit.any()


def test_aggregate_mode_ledger_with_per_trip_delays():
    sc = per_trip(load_scenario("paper/case-2-2"))
    res = simulate_vehicles(sc, replicates=3, seed=4, steps=150)
    want = sc.factory.x0.sum() + nominal_external(sc, 150)
    assert np.abs(res.levels.sum(axis=2) + res.in_transit - want).max() <= LEDGER_TOL
    done = res.trips().query("kind != 'lost'").dropna()
    transit = done["arrive"] - done["depart"]
    assert set(np.unique(transit)) <= {3.0, 4.0, 5.0, 6.0, 7.0}
    assert transit.nunique() == 5


PHYSICAL = [
    {"mode": "physical", "fleet": 8},
    {"mode": "physical", "fleet": 8, "capacity": {"input": 41, "output": 41}},
    {"mode": "physical", "fleet": 5, "breakdowns": {"mtbf": 40, "mttr": 15}},
    {
        "mode": "physical",
        "fleet": 30,
        "capacity": 45,
        "breakdowns": {"rate": 0.05, "mttr": 4},
        "transit": {"model": "distance", "jitter": 0.3},
        "speed": 3.0,
    },
]


@pytest.mark.parametrize("table", PHYSICAL)
@pytest.mark.parametrize("name", ["paper/case-2-3", "examples/custom-graph"])
def test_physical_mode_ledger(name, table):
    sc = with_vehicles(load_scenario(name), **table)
    steps = 200
    res = simulate_vehicles(sc, replicates=3, seed=5, steps=steps)
    assert np.abs(res.ledger_error()).max() <= LEDGER_TOL
    # What was applied differs from what was asked only by what a buffer bound refused.
    s = res.summary()
    refused = sum(s["refused"].values())
    asked = nominal_external(sc, steps)[-1] * res.replicates
    got = res.external[:, -1].sum()
    assert abs(asked - got) <= refused + LEDGER_TOL
    if refused == 0:
        assert got == pytest.approx(asked, abs=LEDGER_TOL)
    # A physical floor: no negative stock, no buffer above its capacity, whole units on vehicles.
    assert res.levels.min() >= -LEDGER_TOL
    cap = np.empty(sc.factory.n_buffers)
    cap[0::2], cap[1::2] = res.config.capacity_input, res.config.capacity_output
    assert (res.levels <= cap + LEDGER_TOL).all()
    assert np.array_equal(res.in_transit, np.round(res.in_transit))
    assert (res.in_transit >= 0).all() and (res.in_transit <= s["fleet"]).all()


def units_on_vehicles_from_trips(res) -> np.ndarray:
    """``(R, T+1)`` units on vehicles at each recorded step, rebuilt from ``trips`` alone: a
    loaded trip carries +1 and a virtual one -1 from its departure until its arrival (NaN:
    still under way at the end). States are recorded at whole steps, dispatches and drops
    happen at ``t + 1/8`` or later, so no trip starts or ends exactly at a record."""
    out = np.zeros((res.replicates, res.steps + 1))
    t = np.arange(res.steps + 1)
    trips = res.trips()
    for row in trips[trips["kind"].isin(["loaded", "virtual"])].itertuples():
        sign = 1.0 if row.kind == "loaded" else -1.0
        arrive = np.inf if np.isnan(row.arrive) else row.arrive
        out[row.replicate] += sign * ((t > row.depart) & (t < arrive))
    return out


@pytest.mark.parametrize(
    "name, table",
    [
        ("paper/case-2-3", {}),
        ("paper/case-3-3", {}),
        ("examples/custom-graph", PHYSICAL[1]),
        ("examples/custom-graph", PHYSICAL[3]),
        ("paper/case-2-3", PHYSICAL[2]),
    ],
)
def test_units_on_vehicles_agree_with_the_trips(name, table):
    # The ledger counts the units on vehicles with the floor's own counter; the trip records
    # are written separately (departure at dispatch, arrival at the drop, after any wait at
    # a full buffer or repair): both must tell the same story at every step.
    sc = load_scenario(name)
    if table:
        sc = with_vehicles(sc, **table)
    res = simulate_vehicles(sc, replicates=2, seed=8, steps=150)
    rebuilt = units_on_vehicles_from_trips(res)
    assert np.abs(rebuilt).max() > 0
    np.testing.assert_array_equal(rebuilt, res.in_transit)
