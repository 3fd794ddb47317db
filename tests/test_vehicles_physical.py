"""What a physical floor adds: a finite fleet, lost dispatches, full buffers, breakdowns."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from swarmsim.scenario.loader import load_scenario
from swarmsim.vehicles import simulate_vehicles

#: Two-sided z for the statistical checks below (false alarm about 6e-5 each).
Z = 4.0


@pytest.fixture(scope="module")
def case():
    return load_scenario("paper/case-2-3")


def physical(sc, **table):
    return dataclasses.replace(sc, vehicles={"mode": "physical", **table})


def test_small_fleet_lowers_the_transport_rate_and_is_reported(case):
    small = simulate_vehicles(physical(case, fleet=2), replicates=4, seed=1).summary()
    large = simulate_vehicles(physical(case, fleet=80), replicates=4, seed=1).summary()
    # Each trip takes 5 steps, so 2 vehicles move at most 2/5 of a unit per step.
    assert small["transport_rate"] <= 2 / 5 + 1e-12
    assert small["transport_rate"] < large["transport_rate"]
    assert small["lost_no_vehicle"] > 0
    assert small["service_ratio"] < 0.5 < large["service_ratio"]
    assert small["lost_dispatches"] == small["lost_no_vehicle"] + small["lost_empty"]
    assert small["dispatch_fired"] == small["dispatched"] + small["lost_dispatches"]
    # The little fleet works most of the time, the large one rarely. (How much of the rest
    # the little fleet drives empty or waits is the fleet policy's choice: it parks a vehicle
    # at a PP whose guidance may fire rather than chase a lost dispatch elsewhere.)
    assert small["utilisation"] > 0.5
    assert small["utilisation"] > 5 * large["utilisation"]
    assert small["state_fractions"]["loaded"] > 0.3
    trips = simulate_vehicles(physical(case, fleet=2), replicates=1, seed=1).trips()
    lost = trips[trips["kind"] == "lost"]
    assert len(lost) > 0 and lost["arrive"].isna().all() and (lost["vehicle"] == -1).all()
    assert set(lost["reason"]) <= {"no_vehicle", "empty"}


def scarce(sc):
    """Little stock: output buffers start empty, inputs small, product still ships from O^6."""
    f = sc.factory.with_levels([1.0, 0.5, 2.0, 0.0, 1.0, 0.5], [0.0] * 6)
    return dataclasses.replace(sc, factory=f, disturbances=())


def test_empty_buffers_give_lost_dispatches_never_negative_stock():
    # The consensus law has no dead zone: it fires on imbalances below one unit too.
    sc = scarce(load_scenario("paper/case-2-1"))
    phys = simulate_vehicles(physical(sc, fleet=40), replicates=4, seed=2)
    s = phys.summary()
    assert s["lost_empty"] > 0
    assert phys.levels.min() >= 0.0
    assert s["negative_stock_min"] == 0.0
    assert s["refused"]["outflow"] > 0  # shipping O^6 could not always take its 0.05
    assert np.abs(phys.ledger_error()).max() <= 1e-9
    # The aggregate model, on the same input, lets stock go negative.
    agg = simulate_vehicles(sc, replicates=4, seed=2)
    assert agg.levels.min() < 0.0


def test_reverse_trips_are_real(case):
    res = simulate_vehicles(physical(case, fleet=40), replicates=1, seed=3)
    trips = res.trips()
    rev = trips[(trips["direction"] == -1) & (trips["kind"] == "loaded")]
    assert len(rev) > 0
    routes = case.factory.routes
    # A reverse trip picks at the route's destination PP and delivers to its source PP.
    assert (rev["origin"].to_numpy() == routes[rev["route"].to_numpy() - 1, 1] + 1).all()
    assert (rev["destination"].to_numpy() == routes[rev["route"].to_numpy() - 1, 0] + 1).all()
    assert "virtual" not in set(trips["kind"])


def test_full_buffers_block(case):
    # Input buffers hold one unit more than they start with: vehicles wait at full ones.
    cap = [float(x) + 1.0 for x in case.factory.input_levels]
    res = simulate_vehicles(physical(case, fleet=40, capacity={"input": cap}), replicates=2, seed=4)
    s = res.summary()
    assert s["state_fractions"]["blocked"] > 0
    assert (res.levels[:, :, 0::2] <= np.array(cap) + 1e-9).all()
    free = simulate_vehicles(physical(case, fleet=40), replicates=2, seed=4).summary()
    assert free["state_fractions"]["blocked"] == 0


def broken_fraction(mtbf: float, mttr: float, horizon: float) -> float:
    """Mean over [0, T] of P(broken at t) for the two-state chain that starts working."""
    lam, mu = 1.0 / mtbf, 1.0 / mttr
    k = lam + mu
    return lam / k * (1.0 - (1.0 - math.exp(-k * horizon)) / (k * horizon))


def test_breakdowns_reduce_utilisation(case):
    mtbf, mttr = 30.0, 20.0
    ok = simulate_vehicles(physical(case, fleet=3), replicates=8, seed=5)
    bd = simulate_vehicles(
        physical(case, fleet=3, breakdowns={"mtbf": mtbf, "mttr": mttr}), replicates=8, seed=5
    )
    u_ok, u_bd = ok.summary()["utilisation"], bd.summary()["utilisation"]
    want = broken_fraction(mtbf, mttr, case.steps)
    assert u_ok > 0.7  # a busy fleet, so that broken time takes from busy time
    assert u_bd < u_ok - want / 2
    # Failures run in calendar time, whatever the vehicle does (no capacities here): the
    # broken fraction per replicate matches the two-state chain.
    per_rep = np.array([r.state_time["broken"] / (r.fleet * case.steps) for r in bd.runs])
    se = per_rep.std(ddof=1) / math.sqrt(per_rep.size)
    assert abs(per_rep.mean() - want) <= Z * se
    events = bd.events()
    assert {"breakdown", "repair"} <= set(events["kind"])
    pos = bd.positions()
    assert "broken" in set(pos["state"])


def test_breakdown_check_can_fail(case):
    # The same statistic rejects a wrong MTTR: the check has power.
    bd = simulate_vehicles(
        physical(case, fleet=3, breakdowns={"mtbf": 30.0, "mttr": 20.0}), replicates=8, seed=5
    )
    per_rep = np.array([r.state_time["broken"] / (r.fleet * case.steps) for r in bd.runs])
    se = per_rep.std(ddof=1) / math.sqrt(per_rep.size)
    assert abs(per_rep.mean() - broken_fraction(30.0, 5.0, case.steps)) > Z * se


def test_positions_stay_on_the_floor(case):
    res = simulate_vehicles(
        physical(case, fleet=6, transit={"model": "distance", "jitter": 0.2}, speed=2.0), seed=6
    )
    pos = res.positions()
    xy = case.factory.positions
    assert pos["x"].between(xy[:, 0].min() - 1e-9, xy[:, 0].max() + 1e-9).all()
    assert pos["y"].between(xy[:, 1].min() - 1e-9, xy[:, 1].max() + 1e-9).all()
    assert len(pos) == 6 * (case.steps + 1)
    moving = pos[pos["state"].isin(["loaded", "empty"])]
    assert len(moving) > 0 and (moving["route"] > 0).all()
    trips = res.trips()
    done = trips[(trips["kind"] == "loaded") & trips["arrive"].notna()]
    assert done["arrive"].sub(done["depart"]).nunique() > 10  # jittered, real-valued transits


def saturated_line(n: int, outputs: list[float], fleet: int, steps: int = 12):
    """A line 1 -> ... -> n with transits of 2 steps and guidance exactly 0 or +-1."""
    from swarmsim.control.spec import ControlSpec
    from swarmsim.factory import Factory, line
    from swarmsim.scenario.model import Scenario, TransportSpec

    f = Factory.from_graph(line(n), h=0.1, input_levels=0.0, output_levels=outputs)
    spec = ControlSpec(law="procedure1", normalizer="linear", gain=1.0, delta=1.0, theta_max=1e-9)
    return Scenario(
        name="line",
        steps=steps,
        seed=1,
        factory=f,
        control=spec,
        transport=TransportSpec("fixed", np.full(n - 1, 2)),
        vehicles={"mode": "physical", "fleet": fleet},
    )


def served(trips):
    rows = trips[trips["kind"] != "lost"]
    return [
        (r.vehicle, r.route, r.origin, r.destination, r.direction, r.kind, r.depart, r.arrive)
        for r in rows.itertuples()
    ]


def test_trace_one_vehicle_serves_two_routes_and_returns_empty():
    # Routes 1 -> 2 and 2 -> 3 both fire every step; the only vehicle starts at PP 1.
    res = simulate_vehicles(saturated_line(3, [30.0, 30.0, 0.0], fleet=1), seed=1)
    got = served(res.trips())
    assert got[:5] == [
        (0, 1, 1, 2, 1, "loaded", 0.125, 2.125),  # PP 2 needs a vehicle: it parks there
        (0, 2, 2, 3, 1, "loaded", 2.125, 4.125),  # and takes route 2's next dispatch
        (0, 2, 3, 2, -1, "empty", 4.125, 6.125),  # PP 3 has no demand: back to PP 2
        (0, 2, 2, 3, 1, "loaded", 6.125, 8.125),
        (0, 2, 3, 2, -1, "empty", 8.125, 10.125),
    ]
    lost = res.trips().query("kind == 'lost'")
    assert (lost["reason"] == "no_vehicle").all() and len(lost) > 10


def test_trace_a_vehicle_is_called_from_two_routes_away():
    # Only PP 3 holds stock: route 3 -> 4 fires +1 and, once production has moved part of
    # O^3 into I^3 (x_I^3(1) = 3), route 2 -> 3 fires -1: both pick up at PP 3. The vehicle
    # parked at PP 1 is called there, two routes away, and serves route 2's reverse trip
    # first (ties go in route order): a real unit from I^3 to O^2.
    res = simulate_vehicles(saturated_line(4, [0.0, 0.0, 30.0, 0.0], fleet=1), seed=1)
    got = served(res.trips())
    assert got[:3] == [
        (0, 1, 1, 2, 1, "empty", 0.125, 2.125),
        (0, 2, 2, 3, 1, "empty", 2.125, 4.125),
        (0, 2, 3, 2, -1, "loaded", 4.125, 6.125),
    ]
    assert res.levels[0, 7, 3] == pytest.approx(res.levels[0, 6, 3] * 0.9 + 1.0)  # O^2 got it


def parked_per_pp(res, time: float) -> np.ndarray:
    """``(R, N)`` vehicles idle at each PP at floor time ``time`` (detailed replicates)."""
    pos = res.positions()
    now = pos[(pos["time"] == time) & (pos["state"] == "idle")]
    xy = res.scenario.factory.positions
    gap = np.hypot(now["x"].to_numpy()[:, None] - xy[:, 0], now["y"].to_numpy()[:, None] - xy[:, 1])
    out = np.zeros((res.replicates, res.scenario.factory.n_pp), dtype=int)
    np.add.at(out, (now["replicate"].to_numpy(), gap.argmin(axis=1)), 1)
    return out


def test_an_ample_fleet_loses_no_dispatch_for_want_of_a_vehicle(case):
    # 60 vehicles for at most 6 dispatches per step on routes of 5 steps: a fleet policy
    # that keeps D_k (1 + L_k) vehicles at or on their way to each PP, and spreads the idle
    # ones, serves every dispatch. (A policy that only kept D_k there, and called one
    # vehicle per loss, lost about a third of them with most of the fleet idle.)
    res = simulate_vehicles(physical(case, fleet=60), replicates=10, seed=1, detail=range(10))
    s = res.summary()
    assert s["dispatch_fired"] > 500
    assert s["lost_no_vehicle"] <= 0.01 * s["dispatch_fired"]
    # After the transient the guidance rests in the dead zone: every PP holds its reserve,
    # min(1 + L_k, fleet // N) = min(6, 10) vehicles.
    assert not res.routes().query("step == 299")["u_c"].any()
    assert (parked_per_pp(res, 300.0) >= 6).all()


def test_a_small_fleet_is_short_during_the_transient(case):
    # 30 vehicles: the dispatches still lost for want of a vehicle fall in the transient,
    # when most of the fleet is on the road; after step 30 nearly every dispatch is served.
    res = simulate_vehicles(physical(case, fleet=30), replicates=10, seed=1)
    trips = res.trips()
    fired = trips[trips["kind"].isin(["loaded", "lost"])]  # the served and the lost draws
    late = fired[fired["depart"] >= 30]
    assert (fired["reason"] == "no_vehicle").sum() > 5 * (late["reason"] == "no_vehicle").sum()
    assert (late["reason"] == "no_vehicle").mean() <= 0.1


def test_trace_idle_vehicles_spread_to_the_reserves():
    # No stock, no guidance: 6 vehicles start round-robin at the routes' sources (3 at PP 1,
    # 3 at PP 2). Each PP's reserve is min(1 + L, 6 // 3) = 2 vehicles (L = 2 steps): PP 3
    # calls one spare vehicle from PP 2, then one from PP 1, two routes away; then nothing
    # moves.
    res = simulate_vehicles(saturated_line(3, [0.0, 0.0, 0.0], fleet=6), seed=1)
    assert served(res.trips()) == [
        (5, 2, 2, 3, 1, "empty", 0.125, 2.125),
        (4, 1, 1, 2, 1, "empty", 0.125, 2.125),
        (4, 2, 2, 3, 1, "empty", 2.125, 4.125),
    ]


@pytest.mark.parametrize("fleet", [3, 4, 6])
def test_a_saturated_route_needs_its_round_trip_in_vehicles(fleet):
    # Route 1 -> 2 fires every step (2-step trips, 300 units to move): a vehicle is back at
    # PP 1 after 4 steps, so 4 vehicles serve every dispatch and 3 serve at most 3 in 4.
    steps = 40
    res = simulate_vehicles(saturated_line(2, [300.0, 0.0], fleet=fleet, steps=steps), seed=1)
    s = res.summary()
    assert s["dispatch_fired"] == steps
    if fleet >= 4:
        assert s["lost_no_vehicle"] == 0
    else:
        assert s["dispatched"] <= fleet / 4 * steps + fleet
        assert s["lost_no_vehicle"] >= steps / 4 - fleet
    trips = res.trips()
    empty = trips[trips["kind"] == "empty"]
    assert (empty["origin"] == 2).all() and (empty["destination"] == 1).all()  # only returns
