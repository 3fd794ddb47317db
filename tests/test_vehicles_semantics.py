"""The vehicle level's building blocks and its step semantics, traced deterministically.

With the linear normalizer saturated (``theta_max`` tiny) the guidance is exactly +-1 or 0,
so the actuator is deterministic and the trajectory can be compared, to rounding, with the
recursion (34) written out independently here.
"""

from __future__ import annotations

import numpy as np
import pytest

from swarmsim.control import RouteControllers
from swarmsim.control.laws import guidance
from swarmsim.control.spec import ControlSpec
from swarmsim.factory import Factory, line
from swarmsim.scenario.model import Flow, Scenario, TransportSpec
from swarmsim.theory.compensator import DelayCompensator
from swarmsim.vehicles import simulate_vehicles
from swarmsim.vehicles.guidance import LocalSensor, route_law

EXACT = 1e-12


@pytest.mark.parametrize("normalizer", ["arctan", "tanh", "linear"])
def test_scalar_guidance_matches_route_controllers(normalizer):
    rng = np.random.default_rng(5)
    m = 7
    ctl = RouteControllers(
        normalizer, rng.uniform(0.1, 2.0, m), rng.uniform(0.0, 3.0, m), theta_max=2.0
    )
    y = rng.normal(0.0, 4.0, (200, m))
    y[:5] = ctl.delta  # on the dead-zone edge: outside (|y| < delta is inside)
    want = ctl.guidance(y)
    got = np.array([[guidance(v, *route_law(ctl, e)) for e, v in enumerate(row)] for row in y])
    np.testing.assert_array_equal(got, want)  # one law: plain Python and its ufunc agree
    assert np.count_nonzero(got == 0.0) > 0  # the dead zone was exercised


@pytest.mark.parametrize(("h", "d"), [(0.1, 1), (0.1, 5), (0.3, 12)])
def test_local_sensor_matches_compensator_output(h, d):
    comp = DelayCompensator(h, d)
    sensor = LocalSensor(comp)
    rng = np.random.default_rng(d)
    steps = 40
    u = rng.integers(-2, 3, size=(steps, 2)).astype(float)
    x = rng.normal(10.0, 5.0, size=(steps, 2))
    for t in range(steps):
        prev = (0.0, 0.0) if t == 0 else tuple(u[t - 1])
        got = sensor.read(x[t, 0], x[t, 1], prev)
        hist = np.zeros((d, 2))  # hist[j] = u(t - d + j), zero before the run
        for j in range(d):
            k = t - d + j
            if k >= 0:
                hist[j] = u[k]
        np.testing.assert_allclose(got, comp.output(x[t], hist), atol=1e-12)


def two_pp(delay: int, xo1: float, xi2: float, steps: int = 12, mode: str = "aggregate"):
    """PP 1 -> PP 2, h = 0.1, saturated linear guidance: u_c = sign(y_c) outside |y_c| < 1."""
    f = Factory.from_graph(line(2), h=0.1, input_levels=[0.0, xi2], output_levels=[xo1, 0.0])
    spec = ControlSpec(law="procedure1", normalizer="linear", gain=1.0, delta=1.0, theta_max=1e-9)
    return Scenario(
        name="two-pp",
        steps=steps,
        seed=3,
        factory=f,
        control=spec,
        transport=TransportSpec("fixed", np.array([delay])),
        flows=(Flow(0, "input", 0.25),),
        vehicles={"mode": mode},
    )


def recursion_34(sc: Scenario, delay: int) -> tuple[np.ndarray, np.ndarray]:
    """x(t+1) = A x(t) + flows + B_O u(t) + B_I u(t - d) with u = sign(y_c) outside the dead zone."""
    f = sc.factory
    x = f.x0.copy()
    a = f.A.toarray()
    flow = sc.flow_vector()
    levels = [x.copy()]
    sent = []
    for t in range(sc.steps):
        y = x[1] - x[2]  # x_O^1 - x_I^2
        u = 0.0 if abs(y) < 1.0 else float(np.sign(y))
        sent.append(u)
        nxt = a @ x + flow
        nxt[1] -= u
        if t - delay >= 0:
            nxt[2] += sent[t - delay]
        x = nxt
        levels.append(x.copy())
    return np.array(levels), np.array(sent)


@pytest.mark.parametrize("delay", [0, 1, 3])
def test_loaded_unit_arrives_after_exactly_d_steps(delay):
    sc = two_pp(delay, xo1=20.0, xi2=0.0)
    res = simulate_vehicles(sc, replicates=1, seed=1)
    want, sent = recursion_34(sc, delay)
    assert sent[0] == 1.0  # the actuator fires at step 0
    np.testing.assert_allclose(res.levels[0], want, rtol=0, atol=EXACT)
    trips = res.trips()
    first = trips.iloc[0]
    assert (first["kind"], first["direction"]) == ("loaded", 1)
    assert first["depart"] == 0.125 and first["arrive"] == delay + 0.125


def test_virtual_minus_one_follows_34():
    # x_I^2 far above x_O^1: y_c < 0, u_a = -1 every step outside the dead zone.
    delay = 2
    sc = two_pp(delay, xo1=0.0, xi2=30.0)
    res = simulate_vehicles(sc, replicates=1, seed=1)
    want, sent = recursion_34(sc, delay)
    assert sent[0] == -1.0
    np.testing.assert_allclose(res.levels[0], want, rtol=0, atol=EXACT)
    # O^1 gains the virtual unit at once: x_O^1(1) = 0.9 * 0 + 0.1 * 0 + 1.
    assert res.levels[0, 1, 1] == pytest.approx(1.0)
    trips = res.trips()
    assert set(trips["kind"]) == {"virtual"} and set(trips["direction"]) == {-1}


def test_delay_offset_hook_breaks_the_trace():
    sc = two_pp(1, xo1=20.0, xi2=0.0)
    want, _ = recursion_34(sc, 1)
    bad = simulate_vehicles(sc, replicates=1, seed=1, _delay_offset=1)
    assert np.abs(bad.levels[0] - want).max() > 0.5


def test_physical_trace_with_ample_fleet_matches_34_for_loaded_trips():
    # Only +1 trips, stock never short, enough vehicles: the physical floor moves the same units.
    delay = 2
    sc = two_pp(delay, xo1=40.0, xi2=0.0, steps=8)
    sc = Scenario(**{**sc.__dict__, "vehicles": {"mode": "physical", "fleet": 10}})
    res = simulate_vehicles(sc, replicates=1, seed=1)
    want, sent = recursion_34(sc, delay)
    assert (sent == 1.0).all()
    np.testing.assert_allclose(res.levels[0], want, rtol=0, atol=1e-9)
