"""swarmsim.aggregate.draws: the compiled PCG64 gives NumPy's Generator.random(dtype=float32)
numbers bit for bit, block after block, from the seed states swarmsim.rng hashes; and the
aggregate model's runs that use it still equal the NumPy reference (which uses Generators)."""

from __future__ import annotations

import numpy as np
import pytest

from swarmsim.aggregate import simulate_aggregate, stream_aggregate
from swarmsim.aggregate.draws import PAIRS, STATE_ROWS, fill_uniform_f32, pcg64_seeded
from swarmsim.rng import ChildSeed, ReplicateSeeds
from swarmsim.scenario import parse_scenario

SEEDS = (0, 1, 7, 2**32 - 1, 2**64 + 5, 2**200 + 12345)
#: first replicate of a batch: the start, the middle, and the last indices below 2**32
FIRSTS = (0, 123_456, 2**32 - 70)
#: steps per block, odd and even, one step included; the last, the whole buffer, longer than
#: the draw loop's chunk of 2 * PAIRS uniforms (with 6 or 7 routes)
BLOCKS = (3, 1, 4, 7, 2, 8, 41)


def numpy_generators(seeds: ReplicateSeeds, stream: int, count: int) -> list:
    """NumPy's own generators of the batch: PCG64 on SeedSequence(seed, spawn_key=(r, k)),
    the SeedSequence built afresh (not the precomputed state) so that the reference does
    not rest on swarmsim.rng's hashing."""
    return [
        np.random.Generator(
            np.random.PCG64(np.random.SeedSequence(seeds.seed, spawn_key=(seeds.first + j, stream)))
        )
        for j in range(count)
    ]


def numpy_state(gen: np.random.Generator) -> tuple[int, int, int, int]:
    st = gen.bit_generator.state
    return st["state"]["state"], st["state"]["inc"], st["has_uint32"], st["uinteger"]


def our_state(gen: np.ndarray, j: int) -> tuple[int, int, int, int]:
    hi, lo, ihi, ilo, has, half = (int(v) for v in gen[:, j])
    return (hi << 64) | lo, (ihi << 64) | ilo, has, half


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("first", FIRSTS)
def test_seeded_state_is_numpys_pcg64(seed, first):
    """pcg64_seeded leaves each replicate's 128-bit state and increment, and an empty
    buffered half, as PCG64(SeedSequence) does."""
    seeds = ReplicateSeeds(seed, 40, ("actuator", "delay"), first=first)
    for stream, name in enumerate(seeds.names):
        gen = pcg64_seeded(seeds.stream_states(name, 0, 40))
        assert gen.shape == (STATE_ROWS, 40) and gen.dtype == np.uint64
        want = [numpy_state(g) for g in numpy_generators(seeds, stream, 40)]
        assert [our_state(gen, j) for j in range(40)] == want


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("first", FIRSTS)
@pytest.mark.parametrize("routes", [1, 6, 7])
@pytest.mark.parametrize("count", [1, 5, 64])
def test_blocks_of_draws_are_numpys_float32_uniforms(seed, first, routes, count):
    """Consecutive blocks of 3, 1, 4, 7, 2, 8, 41 steps of ``routes`` uniforms (odd counts
    leave a half buffered across blocks) into a (count, 41, routes) buffer, against
    Generator.random(dtype=np.float32, out=...) per replicate and block; the state after
    every block, the buffered half included, is NumPy's too. Values outside a block's steps
    are left as they were."""
    seeds = ReplicateSeeds(seed, count, ("actuator",), first=first)
    gen = pcg64_seeded(seeds.stream_states("actuator", 0, count))
    ref = numpy_generators(seeds, 0, count)
    block = max(BLOCKS)
    assert block * 6 > 2 * PAIRS
    out = np.full((count, block, routes), -1.0, dtype=np.float32)
    want = np.full_like(out, -1.0)
    for nb in BLOCKS:
        out[:] = -1.0
        want[:] = -1.0
        fill_uniform_f32(gen, out, nb)
        for j, g in enumerate(ref):
            g.random(dtype=np.float32, out=want[j, :nb])
        np.testing.assert_array_equal(out, want)
        assert [our_state(gen, j) for j in range(count)] == [numpy_state(g) for g in ref]
    assert (out[:, :nb] >= 0).all() and (out[:, :nb] < 1).all()


def test_a_batch_whose_buffered_halves_differ_is_refused():
    """Replicates that drew different counts (one with a buffered half, one without) cannot
    be stepped together: refused, not drawn out of phase."""
    seeds = ReplicateSeeds(5, 9, ("actuator",), first=70)
    gen = pcg64_seeded(seeds.stream_states("actuator", 0, 9))
    sub = gen[:, 2:3].copy()  # replicate 2 draws one uniform alone first
    fill_uniform_f32(sub, np.empty((1, 1, 1), dtype=np.float32), 1)
    assert sub[4, 0] == 1
    gen[:, 2] = sub[:, 0]
    with pytest.raises(ValueError, match="drawn different counts"):
        fill_uniform_f32(gen, np.empty((9, 5, 3), dtype=np.float32), 5)


def test_the_comparison_sees_a_changed_state_word_or_a_lost_half():
    """Negative controls: one bit of any state word, or dropping the buffered half between
    blocks, changes the draws the tests above compare."""
    seeds = ReplicateSeeds(7, 4, ("actuator",))
    states = seeds.stream_states("actuator", 0, 4)
    out = np.empty((4, 3, 5), dtype=np.float32)
    fill_uniform_f32(pcg64_seeded(states), out, 3)
    for word in range(4):
        changed = states.copy()
        changed[1, word] ^= np.uint64(1 << 40)
        other = np.empty_like(out)
        fill_uniform_f32(pcg64_seeded(changed), other, 3)
        np.testing.assert_array_equal(other[[0, 2, 3]], out[[0, 2, 3]])
        assert not np.array_equal(other[1], out[1]), f"word {word}"
    gen = pcg64_seeded(states)
    fill_uniform_f32(gen, out, 1)  # 5 uniforms: a half is buffered
    assert (gen[4] == 1).all()
    kept = gen.copy()
    lost = gen.copy()
    lost[4] = 0
    a, b = np.empty_like(out), np.empty_like(out)
    fill_uniform_f32(kept, a, 2)
    fill_uniform_f32(lost, b, 2)
    assert not np.array_equal(a, b)
    np.testing.assert_array_equal(a[:, 0, 1:], b[:, 0, :-1])  # the same words, one behind


def test_streams_of_the_seeds_are_their_generators():
    """ReplicateSeeds.stream_states / generators pick stream k of each replicate, as streams
    does; an unknown stream is named."""
    seeds = ReplicateSeeds(11, 6, ("actuator", "delay"), first=3)
    whole = seeds.streams(2, 3)
    for k, name in enumerate(seeds.names):
        rows = seeds.stream_states(name, 2, 3)
        assert rows.flags.c_contiguous and rows.shape == (3, 4)
        np.testing.assert_array_equal(rows, seeds.states[[(2 + j) * 2 + k for j in range(3)]])
        for g, st in zip(seeds.generators(name, 2, 3), whole, strict=True):
            np.testing.assert_array_equal(g.random(4), st[name].random(4))
    assert isinstance(whole[0]["delay"].bit_generator.seed_seq, ChildSeed)
    with pytest.raises(ValueError, match=r"stream 'fleet'.*'actuator', 'delay'"):
        seeds.stream_states("fleet", 0, 1)


def cycle(size: int, delay, steps: int):
    return parse_scenario(
        {
            "name": "d",
            "steps": steps,
            "seed": 4,
            "factory": {
                "topology": "cycle",
                "size": size,
                "production_gain": 0.2,
                "input_levels": [float((5 * i) % 17) for i in range(size)],
                "output_levels": [float((9 * i + 2) % 19) for i in range(size)],
            },
            "control": {"law": "procedure1", "normalizer": "arctan", "gain": 0.7},
            "transport": {"delay": delay},
        },
        source="<test>",
    )


@pytest.mark.parametrize("delay", [2, {"min": 0, "max": 3, "per": "trip"}])
@pytest.mark.parametrize("batch", [3, 16])
def test_runs_in_odd_blocks_equal_the_numpy_reference(monkeypatch, delay, batch):
    """The whole model, compiled (batches of 3: run_rows; of 16: run_block) with blocks of 3
    steps of 5 routes (15 uniforms: a half carried across every block), against the NumPy
    reference's Generators; trip delays still through Generators; streamed the same."""
    import swarmsim.aggregate.compiled as compiled

    sc = cycle(5, delay, 23)
    monkeypatch.setattr(compiled, "BATCH_REPLICATES", batch)
    monkeypatch.setattr(compiled, "UNIFORM_BYTES", 4 * 5 * batch * 3)
    ref = simulate_aggregate(sc, 40, seed=21, backend="numpy", first_replicate=2**32 - 50)
    got = simulate_aggregate(sc, 40, seed=21, threads=2, first_replicate=2**32 - 50)
    np.testing.assert_array_equal(got.levels, ref.levels)
    np.testing.assert_array_equal(got.in_transit, ref.in_transit)
    assert np.abs(np.diff(got.levels, axis=1)).max() > 0.5  # the draws move the levels
    monkeypatch.setattr(compiled, "STREAM_BATCH", batch)
    seen: dict[int, np.ndarray] = {}
    stream_aggregate(
        sc,
        40,
        seed=21,
        first_replicate=2**32 - 50,
        threads=2,
        on_batch=lambda a, lv, tr: seen.__setitem__(a, lv.copy()),
    )
    streamed = np.concatenate([seen[a] for a in sorted(seen)])
    np.testing.assert_array_equal(streamed, ref.levels)


def test_shapes_that_would_write_out_of_bounds_are_refused():
    gen = pcg64_seeded(ReplicateSeeds(1, 3, ("actuator",)).stream_states("actuator", 0, 3))
    out = np.empty((3, 4, 2), dtype=np.float32)
    for bad_gen, steps in ((gen, 5), (gen, -1), (gen[:, :2].copy(), 4), (gen[:5].copy(), 4)):
        with pytest.raises(ValueError, match="0 <= steps <= block"):
            fill_uniform_f32(bad_gen, out, steps)
    fill_uniform_f32(gen, out, 4)  # the largest block it accepts
