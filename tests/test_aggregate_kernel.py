"""The compiled step loop (replicates innermost, chunks of steps) against the NumPy reference,
bit for bit, on every path it takes: each normalizer, dead zones, fixed delays with and
without zero-delay routes, per-trip delays, the swarm actuator, compensators, flows and
disturbances, batches of one replicate, chunks cut short, detail rows."""

from __future__ import annotations

import numpy as np
import pytest

from swarmsim.aggregate import simulate_aggregate
from swarmsim.scenario import load_scenario, parse_scenario, resolve_scenario


def table(law="procedure1", delay=3, normalizer="arctan", actuator=None, size=5, steps=50):
    ctl = {"law": law, "normalizer": normalizer, "gain": 0.6}
    if normalizer == "linear":
        ctl["theta_max"] = 4.0
    if law == "procedure2":
        ctl["nominal_delay"] = 3
    transport = {"delay": delay}
    if actuator is not None:
        transport["actuator"] = actuator
    return {
        "name": "k",
        "steps": steps,
        "seed": 2,
        "factory": {
            "topology": "cycle",
            "size": size,
            "production_gain": 0.15,
            "input_levels": [float((7 * i) % 23) for i in range(size)],
            "output_levels": [float((11 * i + 5) % 29) for i in range(size)],
        },
        "control": ctl,
        "transport": transport,
        "flows": [
            {"pp": 1, "buffer": "input", "rate": 0.05},
            {"pp": size, "buffer": "output", "rate": -0.07},
        ],
        "disturbances": [
            {"step": 0, "pp": 2, "buffer": "input", "amount": 1.5},
            {"step": steps // 2, "pp": 2, "buffer": "output", "amount": -4.0},
            {"step": steps, "pp": 1, "buffer": "output", "amount": 2.25},
        ],
    }


def same(sc, replicates=70, detail=(0, 3, 69), threads=None):
    a = simulate_aggregate(sc, replicates, seed=13, detail=detail, threads=threads)
    b = simulate_aggregate(sc, replicates, seed=13, backend="numpy", detail=detail)
    np.testing.assert_array_equal(a.levels, b.levels)
    np.testing.assert_array_equal(a.in_transit, b.in_transit)
    np.testing.assert_array_equal(a.u_c, b.u_c)
    np.testing.assert_array_equal(a.u_a, b.u_a)
    assert np.abs(a.u_a).sum() > 0  # dispatches happen
    return a


CASES = {
    "arctan-d3": table(),
    "tanh-d3": table(normalizer="tanh"),
    "linear-d3": table(normalizer="linear"),
    "dead-zone": {**table(), "control": {**table()["control"], "dead_zone": 2.0}},
    "d0": table(delay=0),
    "route0-4": table(delay={"min": 0, "max": 4, "per": "route"}),
    "trip0-4": table(delay={"min": 0, "max": 4, "per": "trip"}),
    "trip-procedure2": table("procedure2", delay={"min": 1, "max": 5, "per": "trip"}),
    "procedure2": table("procedure2"),
    "consensus": table("consensus"),
    "swarm-3": table(actuator={"model": "swarm", "vehicles": 3}),
    "swarm-trip": table(
        actuator={"model": "swarm", "vehicles": 4}, delay={"min": 0, "max": 3, "per": "trip"}
    ),
    "swarm-procedure2-tanh": table(
        "procedure2", normalizer="tanh", actuator={"model": "swarm", "vehicles": 2}
    ),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_kernel_equals_reference_bit_for_bit(name, monkeypatch):
    """Batches of 17 replicates (the vector loop, run_block), then of 3 (run_rows)."""
    import swarmsim.aggregate.compiled as compiled
    import swarmsim.aggregate.kernel as kernel

    sc = parse_scenario(CASES[name], source="<test>")
    same(sc, threads=1)
    monkeypatch.setattr(compiled, "BATCH_REPLICATES", 3)
    assert 3 < kernel.ROW_LANES <= 17
    same(sc, threads=1)


@pytest.mark.parametrize("name", ["paper/case-2-2", "paper/case-2-3", "paper/case-3-3"])
def test_paper_cases_bit_for_bit(name):
    same(load_scenario(resolve_scenario(name)), replicates=40, detail=(1, 39))


def test_one_replicate_and_one_step():
    sc = parse_scenario(table("procedure2"), source="<test>")
    same(sc, replicates=1, detail=(0,))
    one = simulate_aggregate(sc, 3, seed=1, steps=1)
    ref = simulate_aggregate(sc, 3, seed=1, steps=1, backend="numpy")
    np.testing.assert_array_equal(one.levels, ref.levels)
    assert one.levels.shape == (3, 2, 10)


def test_chunks_cut_short_give_the_same_bits(monkeypatch):
    """Steps run in chunks of at most CHUNK_VALUES values (31 steps here, so 50 steps make
    a full and a short chunk), cut shorter by blocks of draws (5 steps) and by progress
    slices (3 steps): the same bits each way."""
    import swarmsim.aggregate.compiled as compiled
    import swarmsim.aggregate.kernel as kernel

    sc = parse_scenario(table("procedure2", delay={"min": 0, "max": 4, "per": "trip"}), "<t>")
    assert kernel.CHUNK_VALUES // ((2 * 5 + 5 + 1) * 33) < 50
    base = simulate_aggregate(sc, 33, seed=3, detail=(0, 32), threads=1)
    monkeypatch.setattr(compiled, "UNIFORM_BYTES", 4 * 5 * 33 * 5)
    blocks = simulate_aggregate(sc, 33, seed=3, detail=(0, 32), threads=2)
    monkeypatch.setattr(compiled, "UNIFORM_BYTES", 2**20)
    monkeypatch.setattr(compiled, "WORK_PER_UPDATE", 1)
    calls: list[int] = []
    sliced = simulate_aggregate(sc, 33, seed=3, detail=(0, 32), progress=calls.append)
    assert len(calls) >= 17 and sum(calls) == 33 * 50
    for r in (blocks, sliced):
        np.testing.assert_array_equal(r.levels, base.levels)
        np.testing.assert_array_equal(r.in_transit, base.in_transit)
        np.testing.assert_array_equal(r.u_a, base.u_a)


def test_steps_zero_is_refused():
    sc = parse_scenario(table(), source="<test>")
    with pytest.raises(ValueError, match="steps = 0"):
        simulate_aggregate(sc, 2, steps=0)


def test_bit_for_bit_check_fails_on_a_changed_draw():
    """The comparison above can fail: a different seed in one backend changes the bits."""
    sc = parse_scenario(table(), source="<test>")
    a = simulate_aggregate(sc, 8, seed=13)
    b = simulate_aggregate(sc, 8, seed=14, backend="numpy")
    assert not np.array_equal(a.levels, b.levels)
