"""Property-based: random factories and floors never crash, keep the ledger, respect bounds."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarmsim.control.spec import ControlSpec
from swarmsim.factory import build_topology
from swarmsim.scenario.model import Disturbance, Flow, Scenario, TransportSpec
from swarmsim.vehicles import simulate_vehicles

LEDGER_TOL = 1e-9


@st.composite
def scenarios(draw):
    kind = draw(st.sampled_from(["cycle", "line", "star", "grid", "random"]))
    n = draw(st.integers(3, 7))
    rng = np.random.default_rng(draw(st.integers(0, 2**31)))
    f = build_topology(
        kind,
        n,
        h=float(draw(st.floats(0.05, 0.6))),
        input_levels=rng.integers(0, 30, n).astype(float),
        output_levels=rng.integers(0, 30, n).astype(float),
        seed=int(rng.integers(100)),
    )
    m = f.n_routes
    delays = draw(st.one_of(st.just("trip"), st.integers(0, 4)))
    if delays == "trip":
        transport = TransportSpec("trip", np.full(m, 4), low=1, high=4)
        law = draw(st.sampled_from(["consensus", "procedure1", "procedure2"]))
    else:
        transport = TransportSpec("fixed", np.full(m, delays))
        law = draw(
            st.sampled_from(["consensus", "procedure1"] + (["procedure2"] if delays else []))
        )
    control = ControlSpec(
        law=law,
        normalizer=draw(st.sampled_from(["arctan", "tanh"])),
        gain=float(draw(st.floats(0.1, 1.5))),
        nominal_delay=4 if law == "procedure2" and delays == "trip" else None,
    )
    flows = (Flow(0, "input", 0.2), Flow(n - 1, "output", -0.3))
    disturbances = (Disturbance(10, int(rng.integers(n)), "output", -8.0),)
    mode = draw(st.sampled_from(["aggregate", "physical"]))
    table: dict = {"mode": mode}
    if mode == "physical":
        table["fleet"] = draw(st.integers(1, 25))
        if draw(st.booleans()):
            table["capacity"] = float(
                max(f.input_levels.max(), f.output_levels.max()) + draw(st.integers(1, 10))
            )
        if draw(st.booleans()):
            table["breakdowns"] = {"mtbf": float(draw(st.integers(5, 100))), "mttr": 3.0}
        if draw(st.booleans()):
            table["transit"] = {"model": "distance", "jitter": 0.3}
            table["speed"] = float(draw(st.integers(2, 20)))
    return Scenario(
        name="prop",
        steps=30,
        seed=1,
        factory=f,
        control=control,
        transport=transport,
        flows=flows,
        disturbances=disturbances,
        vehicles=table,
    )


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(sc=scenarios(), seed=st.integers(0, 1000))
def test_random_floors(sc, seed):
    a = simulate_vehicles(sc, replicates=2, seed=seed)
    assert np.abs(a.ledger_error()).max() <= LEDGER_TOL
    s = a.summary()
    assert s["dispatch_fired"] == s["dispatched"] + s["lost_dispatches"]
    if a.mode == "physical":
        assert a.levels.min() >= -LEDGER_TOL
        cap = np.empty(sc.factory.n_buffers)
        cap[0::2], cap[1::2] = a.config.capacity_input, a.config.capacity_output
        assert (a.levels <= cap + LEDGER_TOL).all()
        assert (a.in_transit >= 0).all() and (a.in_transit <= s["fleet"]).all()
    else:
        assert s["lost_dispatches"] == 0
        np.testing.assert_allclose(
            a.external[:, -1], sc.flow_vector().sum() * 30 - 8.0, atol=LEDGER_TOL
        )
    b = simulate_vehicles(sc, replicates=2, seed=seed)
    np.testing.assert_array_equal(a.levels, b.levels)
