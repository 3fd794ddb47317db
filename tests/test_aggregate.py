"""The aggregate model: semantics, mass balance, backends, reproducibility, statistics."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy import stats

from swarmsim.aggregate import simulate_aggregate
from swarmsim.scenario import load_scenario, parse_scenario, resolve_scenario

#: Mass balance must hold to this (units of material) at every step (issue 2, item 4).
MASS_TOL = 1e-9
#: Family-wise false-alarm rate of the statistical tests in this file.
ALPHA = 1e-3


def scenario(
    law="procedure1", delay=0, topology="cycle", size=4, steps=40, flows=True, seed=3, **control
):
    ctl = {"law": law, "normalizer": "arctan", "gain": 0.75, **control}
    if law == "procedure2" and "nominal_delay" not in ctl:
        ctl["nominal_delay"] = delay if isinstance(delay, int) else 3
    n = size
    table = {
        "name": "t",
        "steps": steps,
        "seed": seed,
        "factory": {
            "topology": topology,
            "size": n,
            "production_gain": 0.2,
            "input_levels": [float((13 * i) % 31) for i in range(n)],
            "output_levels": [float((17 * i + 9) % 37) for i in range(n)],
        },
        "control": ctl,
        "transport": {"delay": delay},
    }
    if flows:
        table["flows"] = [
            {"pp": 1, "buffer": "input", "rate": 0.05},
            {"pp": n, "buffer": "output", "rate": -0.07},
        ]
        table["disturbances"] = [{"step": steps // 2, "pp": 2, "buffer": "output", "amount": -4.0}]
    return parse_scenario(table, source="<test>")


LAWS = ["consensus", "procedure1", "procedure2"]
DELAYS = [0, 3, {"min": 1, "max": 4, "per": "route"}, {"min": 0, "max": 3, "per": "trip"}]


@pytest.mark.parametrize("backend", ["compiled", "numpy"])
@pytest.mark.parametrize("delay", DELAYS, ids=["d0", "d3", "route1-4", "trip0-3"])
@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("topology", ["cycle", "star"])
def test_mass_balance_every_law_and_delay_model(law, delay, topology, backend):
    if law == "procedure2" and delay == 0:
        pytest.skip("procedure2 needs a nominal delay >= 1 for a compensator; covered with d3")
    sc = scenario(law, delay, topology, size=5)
    res = simulate_aggregate(sc, replicates=16, backend=backend)
    err = np.abs(res.mass_balance_error())
    assert err.shape == (16, sc.steps + 1)
    assert err.max() <= MASS_TOL
    # material really moves: otherwise the balance would hold trivially
    assert np.abs(res.u_a).sum() > 0


def test_mass_balance_check_detects_a_leak():
    res = simulate_aggregate(scenario("procedure1", 2), replicates=4)
    res.in_transit[:, 10:] += 1.0  # a unit that vanished from the books
    assert np.abs(res.mass_balance_error()).max() == pytest.approx(1.0)


def reference_trajectory(sc, u_a: np.ndarray) -> np.ndarray:
    """Eqs. (1), (2), (3) and (34) written out PP by PP, route by route (no matrices)."""
    f = sc.factory
    n, steps = f.n_pp, u_a.shape[0]
    xi = f.input_levels.astype(float).copy()
    xo = f.output_levels.astype(float).copy()
    delays = sc.transport.delays
    pending: dict[int, np.ndarray] = {}
    out = [np.ravel(np.column_stack([xi, xo]))]
    flow = sc.flow_vector()
    dist = sc.disturbance_table()
    for t in range(steps):
        p = f.h * (xi - xo)  # eq. (3) as NOTES.md writes it
        new_i = xi - p + flow[0::2]
        new_o = xo + p + flow[1::2]
        for e, (s, d) in enumerate(f.routes.tolist()):
            new_o[s] -= u_a[t, e]
            pending.setdefault(t + int(delays[e]), np.zeros(n))[d] += u_a[t, e]
        new_i += pending.pop(t, np.zeros(n))
        xi, xo = new_i, new_o
        x = np.ravel(np.column_stack([xi, xo]))
        if t + 1 in dist:
            x = x + dist[t + 1]
            xi, xo = x[0::2].copy(), x[1::2].copy()
        out.append(x)
    return np.array(out)


@pytest.mark.parametrize(
    "delay", [0, 1, 4, {"min": 1, "max": 5, "per": "route"}], ids=["d0", "d1", "d4", "route"]
)
@pytest.mark.parametrize("law", ["consensus", "procedure1"])
def test_levels_follow_eq34_given_the_draws(law, delay):
    """Given the actuator draws the run made, the levels are those of (34) written out by hand:
    a unit dispatched at t leaves O^s in x(t+1) and first shows in I^d in x(t+d+1)."""
    sc = scenario(law, delay, size=4, steps=30)
    res = simulate_aggregate(sc, replicates=3, detail=(0, 1, 2))
    for k in range(3):
        expected = reference_trajectory(sc, res.u_a[k])
        np.testing.assert_allclose(res.levels[k], expected, rtol=0, atol=1e-9)


def test_eq34_check_fails_when_a_delay_is_off_by_one():
    sc = scenario("procedure1", 3, size=4, steps=30)
    res = simulate_aggregate(sc, replicates=1)
    shifted = parse_scenario(
        {**_table_of(sc), "transport": {"delay": 4}}, source="<test>"
    )  # the reference with d + 1 must disagree
    expected = reference_trajectory(shifted, res.u_a[0])
    assert np.abs(res.levels[0] - expected).max() > 0.5


def _table_of(sc):
    f = sc.factory
    return {
        "name": "t",
        "steps": sc.steps,
        "seed": sc.seed,
        "factory": {
            "topology": "cycle",
            "size": f.n_pp,
            "production_gain": 0.2,
            "input_levels": f.input_levels.tolist(),
            "output_levels": f.output_levels.tolist(),
        },
        "control": {"law": "procedure1", "normalizer": "arctan", "gain": 0.75},
        "flows": [
            {"pp": 1, "buffer": "input", "rate": 0.05},
            {"pp": f.n_pp, "buffer": "output", "rate": -0.07},
        ],
        "disturbances": [{"step": sc.steps // 2, "pp": 2, "buffer": "output", "amount": -4.0}],
    }


def test_detail_records_the_controller_and_the_actuator():
    sc = scenario("procedure1", 2)
    res = simulate_aggregate(sc, replicates=2, detail=(1,))
    assert res.u_c.shape == (1, sc.steps, sc.factory.n_routes)
    assert set(np.unique(res.u_a)) <= {-1.0, 0.0, 1.0}
    # the actuator never fires against the sign of its guidance, nor without guidance
    assert np.all(res.u_a * res.u_c >= 0)
    assert np.all(res.u_a[res.u_c == 0] == 0)
    assert np.abs(res.u_c).max() <= 1.0


#: The paper's factory (Section V), written out here rather than read from a scenario file.
PAPER_FACTORY = {
    "topology": "cycle",
    "size": 6,
    "production_gain": 0.1,
    "input_levels": [15, 40, 30, 10, 5, 2],
    "output_levels": [27, 25, 2, 15, 30, 17],
}
PAPER = ["case-1", "case-2-1", "case-2-2", "case-2-3", "case-3-1", "case-3-2", "case-3-3"]


@pytest.mark.parametrize(
    "name", [f"paper/{c}" for c in PAPER] + ["examples/custom-graph", "examples/star-fork-join"]
)
def test_compiled_kernel_equals_numpy_reference(name):
    sc = load_scenario(resolve_scenario(name))
    a = simulate_aggregate(sc, replicates=24, seed=11, backend="compiled", detail=(0, 5))
    b = simulate_aggregate(sc, replicates=24, seed=11, backend="numpy", detail=(0, 5))
    np.testing.assert_array_equal(a.u_a, b.u_a)
    np.testing.assert_array_equal(a.levels, b.levels)  # the same bits
    np.testing.assert_array_equal(a.in_transit, b.in_transit)


def test_trip_delays_match_between_backends():
    sc = scenario("procedure1", {"min": 0, "max": 6, "per": "trip"})
    a = simulate_aggregate(sc, replicates=10, backend="compiled")
    b = simulate_aggregate(sc, replicates=10, backend="numpy")
    np.testing.assert_array_equal(a.levels, b.levels)  # the same bits


@pytest.mark.parametrize("delay", [3, {"min": 0, "max": 4, "per": "trip"}], ids=["d3", "trip"])
def test_compiled_results_do_not_depend_on_threads_or_blocks(delay, monkeypatch):
    """The compiled backend's batches of replicates on 1, 2 or 3 threads, and its uniforms
    drawn in blocks of a few steps (a long run's), give the same bits, every detailed
    replicate's route signals included."""
    import swarmsim.aggregate.compiled as compiled

    sc = scenario("procedure2", delay, size=5, steps=60)
    runs = [
        simulate_aggregate(sc, replicates=37, seed=4, threads=k, detail=(0, 20, 36))
        for k in (1, 2, 3)
    ]
    monkeypatch.setattr(compiled, "UNIFORM_BYTES", 4 * 5 * 7)  # 7 steps per block of draws
    monkeypatch.setattr(compiled, "BATCH_REPLICATES", 1)
    runs.append(simulate_aggregate(sc, replicates=37, seed=4, threads=2, detail=(0, 20, 36)))
    for other in runs[1:]:
        np.testing.assert_array_equal(other.levels, runs[0].levels)
        np.testing.assert_array_equal(other.in_transit, runs[0].in_transit)
        np.testing.assert_array_equal(other.u_c, runs[0].u_c)
        np.testing.assert_array_equal(other.u_a, runs[0].u_a)
    assert np.abs(runs[0].u_a).sum() > 10  # dispatches happen
    assert not np.array_equal(runs[0].levels[0], runs[0].levels[1])


def test_an_error_in_a_batch_stops_the_run():
    """An exception in a batch (here the progress callback's) ends the run with that
    exception; the batches not yet started are not run (Executor.map cancels them)."""
    calls: list[int] = []

    def fail(n: int) -> None:
        calls.append(n)
        raise RuntimeError("stop here")

    sc = scenario("procedure1", 3, steps=3000)
    with pytest.raises(RuntimeError, match="stop here"):
        simulate_aggregate(sc, replicates=2000, threads=2, progress=fail)
    # a call per batch begun (each fails at its first report): the first ones and those the
    # threads took before the pool was shut down, not all 32
    assert 1 <= len(calls) < 32


def test_same_seed_same_result_and_replicates_independent_of_r():
    sc = load_scenario(resolve_scenario("paper/case-2-3"))
    a = simulate_aggregate(sc, replicates=3, seed=5, steps=60)
    b = simulate_aggregate(sc, replicates=7, seed=5, steps=60)
    c = simulate_aggregate(sc, replicates=3, seed=6, steps=60)
    np.testing.assert_array_equal(a.levels, b.levels[:3])
    assert not np.array_equal(a.levels, c.levels)
    assert not np.array_equal(b.levels[0], b.levels[1])


def test_disturbance_is_applied_to_x_at_its_step():
    sc = load_scenario(resolve_scenario("paper/case-1"))
    res = simulate_aggregate(sc, replicates=2, steps=150)
    quiet = parse_scenario(
        {
            "name": "q",
            "steps": 150,
            "seed": sc.seed,
            "factory": PAPER_FACTORY,
            "control": {"law": "procedure1", "normalizer": "arctan", "gain": 0.3},
            "flows": [
                {"pp": 1, "buffer": "input", "rate": 0.05},
                {"pp": 6, "buffer": "output", "rate": -0.05},
            ],
        },
        source="<test>",
    )
    ref = simulate_aggregate(quiet, replicates=2, steps=150)
    np.testing.assert_array_equal(res.levels[:, :150], ref.levels[:, :150])
    diff = res.levels[:, 150] - ref.levels[:, 150]
    expected = np.zeros(12)
    expected[7] = -15.0  # O^4 is row 2*3 + 1
    np.testing.assert_allclose(diff, np.broadcast_to(expected, diff.shape), atol=1e-12)


def test_one_step_mean_is_the_expected_actuator_output():
    """E[x(1)] = A x(0) + B u_c(x(0)) (+ flows): one step of 20,000 replicates, per buffer
    a z-test of the sample mean against the exact value, Bonferroni over the 12 buffers."""
    sc = parse_scenario(
        {
            "name": "one",
            "steps": 1,
            "seed": 2,
            "factory": PAPER_FACTORY,
            "control": {"law": "consensus", "normalizer": "arctan", "gain": 0.05},
            "transport": {"delay": 0},
        },
        source="<test>",
    )
    from swarmsim.theory import design

    f = sc.factory
    d = design(f, sc.control)
    u_c = d.controllers.guidance(-(f.B.T @ f.x0))
    assert np.all(np.abs(u_c) > 0.05) and np.all(np.abs(u_c) < 0.95)  # genuinely random draws
    exact = f.A @ f.x0 + f.B @ u_c
    var = np.abs(f.B) @ (np.abs(u_c) - u_c**2)  # each buffer sees one route here
    res = simulate_aggregate(sc, replicates=20_000, seed=9)
    x1 = res.levels[:, 1]
    z = (x1.mean(axis=0) - exact) / np.sqrt(var / x1.shape[0])
    crit = stats.norm.ppf(1 - ALPHA / (2 * 12))
    assert np.all(np.abs(z) < crit), z
    # and the same test rejects a model whose actuator is biased by 5%
    z_bad = (x1.mean(axis=0) - (f.A @ f.x0 + f.B @ (1.05 * u_c))) / np.sqrt(var / x1.shape[0])
    assert np.any(np.abs(z_bad) >= crit)


def test_large_cycle_stays_sparse():
    from swarmsim.bench.aggregate import _cycle_scenario

    sc = _cycle_scenario(100_000)
    assert sc.factory.B.nnz == 2 * sc.factory.n_routes
    res = simulate_aggregate(sc, replicates=2, steps=3, detail=())
    assert res.levels.shape == (2, 4, 200_000)
    assert np.abs(res.mass_balance_error()).max() <= 1e-6 * sc.factory.x0.sum()


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    n=st.integers(3, 9),
    topo=st.sampled_from(["cycle", "line", "star", "grid", "random"]),
    law=st.sampled_from(LAWS),
    h=st.floats(0.02, 0.9),
    gain=st.floats(0.05, 3.0),
    delay=st.one_of(st.integers(0, 6), st.just({"min": 0, "max": 4, "per": "trip"})),
    seed=st.integers(0, 2**31 - 1),
)
def test_property_random_factories(n, topo, law, h, gain, delay, seed):
    """No crash, mass balance, same seed same result, over random topologies and parameters."""
    ctl = {"law": law, "normalizer": "arctan", "gain": gain}
    if law == "procedure2":
        ctl["nominal_delay"] = max(1, delay if isinstance(delay, int) else 2)
    table = {
        "name": "p",
        "steps": 25,
        "seed": seed,
        "factory": {
            "topology": topo,
            "size": n,
            "production_gain": h,
            "input_levels": [float((seed >> i) % 11) for i in range(n)],
            "output_levels": [float((seed >> (i + 3)) % 13) for i in range(n)],
        },
        "control": ctl,
        "transport": {"delay": delay},
        "flows": [{"pp": 1, "buffer": "input", "rate": 0.1}],
    }
    sc = parse_scenario(table, source="<hypothesis>")
    a = simulate_aggregate(sc, replicates=3)
    b = simulate_aggregate(sc, replicates=3)
    assert np.all(np.isfinite(a.levels))
    assert np.abs(a.mass_balance_error()).max() <= MASS_TOL * max(1.0, np.abs(a.levels).max())
    np.testing.assert_array_equal(a.levels, b.levels)


def compensated_guidance(sc, res, k: int, shift: int = 0) -> np.ndarray:
    """``u_c`` of detailed replicate ``k`` recomputed from outside the simulator: each PP's
    :meth:`DelayCompensator.output` of its levels and its own dispatch history ``u^i``
    (NOTES.md: ``[units sent toward I^i; -(units sent out of O^i)]``), read from ``res.u_a``.
    ``shift`` moves the history by that many steps (a deliberately wrong reading)."""
    from swarmsim.theory import design

    f = sc.factory
    dsg = design(f, sc.control, sc.transport.delays)
    ua = res.u_a[k]  # (T, M)
    steps, n = ua.shape[0], f.n_pp
    u = np.zeros((steps, n, 2))
    for e, (s, d) in enumerate(f.routes.tolist()):
        u[:, d, 0] += ua[:, e]
        u[:, s, 1] -= ua[:, e]
    out = np.empty((steps, f.n_routes))
    for t in range(steps):
        x = res.levels[k, t].reshape(n, 2)
        y = x.copy()
        for i, comp in enumerate(dsg.compensators):
            if comp is None:
                continue
            hist = np.zeros((comp.d, 2))  # hist[j] = u(t - d + j); nothing before step 0
            for j in range(comp.d):
                lag = comp.d - j + shift
                if 1 <= lag <= t:
                    hist[j] = u[t - lag, i]
            y[i] = comp.output(x[i], hist)
        y_c = y[f.route_source, 1] - y[f.route_dest, 0]
        out[t] = dsg.controllers.guidance(y_c)
    return out


@pytest.mark.parametrize("backend", ["compiled", "numpy"])
def test_procedure2_controllers_read_each_pps_own_compensator(backend):
    """Under procedure2 the route controllers read y_c = y_O^s - y_I^d with y the output of
    each PP's compensator (41) at its own nominal delay d_n (here unequal, and not the true
    delay 3), built from that PP's local dispatch history only."""
    sc = scenario("procedure2", 3, size=4, steps=40, nominal_delay=[3, 1, 5, 2])
    res = simulate_aggregate(sc, replicates=2, backend=backend, detail=(0, 1))
    assert np.abs(res.u_a).sum() > 10  # dispatches happen, so the history matters
    for k in range(2):
        np.testing.assert_allclose(res.u_c[k], compensated_guidance(sc, res, k), atol=1e-12)
    # the same check rejects a compensator fed with the history one step late
    assert np.abs(res.u_c[0] - compensated_guidance(sc, res, 0, shift=1)).max() > 1e-3


def test_replicate_streams_follow_the_spawn_tree():
    """docs/architecture.md: stream k of replicate r is
    SeedSequence(seed).spawn(R)[r].spawn(len(names))[k], whatever R and first are."""
    from swarmsim.rng import replicate_seeds, replicate_streams

    names = ("actuator", "delay", "fleet")
    for seed in (0, 7, 2**70 + 3):
        kids = np.random.SeedSequence(seed).spawn(9)
        got = replicate_streams(seed, 4, names, first=5)
        for r, streams in zip(range(5, 9), got, strict=True):
            leaves = kids[r].spawn(len(names))
            for k, name in enumerate(names):
                want = np.random.default_rng(leaves[k]).random(8)
                np.testing.assert_array_equal(streams[name].random(8), want)
        seeds = replicate_seeds(seed, 9)
        assert [s.spawn_key for s in seeds] == [c.spawn_key for c in kids]
        assert np.array_equal(seeds[3].generate_state(4), kids[3].generate_state(4))
    # and the check can fail: a different child gives different numbers
    assert not np.array_equal(
        replicate_streams(1, 1, names, first=1)[0]["actuator"].random(8),
        replicate_streams(1, 1, names, first=0)[0]["actuator"].random(8),
    )


@pytest.mark.parametrize("backend", ["compiled", "numpy"])
def test_progress_moves_during_a_run_and_adds_up(backend, monkeypatch):
    """The progress bar of `swarmsim run` is fed replicate-steps as they are done: several
    updates in a long run that fits one block of draws, adding up to R * T."""
    import swarmsim.aggregate.compiled as compiled

    monkeypatch.setattr(compiled, "WORK_PER_UPDATE", 1)  # this small run counts as long
    sc = scenario("procedure2", 3, steps=120)
    calls: list[int] = []
    res = simulate_aggregate(sc, replicates=5, backend=backend, progress=calls.append)
    assert sum(calls) == 5 * 120
    assert len(calls) >= 10
    quiet = simulate_aggregate(sc, replicates=5, backend=backend)
    np.testing.assert_array_equal(res.levels, quiet.levels)  # slicing changes no number


def test_trajectories_written_in_batches_read_back_as_one_frame(tmp_path):
    """`swarmsim run` writes the tidy trajectories block by block (memory for one block);
    the file reads back as the frame built whole, dtypes and row order included."""
    import pandas as pd

    from swarmsim.io import write_parquet

    sc = scenario("procedure2", 3, steps=20)
    res = simulate_aggregate(sc, replicates=7)
    per_replicate = 21 * sc.factory.n_buffers
    batches = list(res.trajectory_batches(rows=2 * per_replicate))
    assert [b["replicate"].unique().tolist() for b in batches] == [[0, 1], [2, 3], [4, 5], [6]]
    whole = res.trajectories()
    pd.testing.assert_frame_equal(pd.concat(batches, ignore_index=True), whole)
    write_parquet(iter(batches), tmp_path / "batched.parquet")
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "batched.parquet"), whole)
    # a batch smaller than one replicate's rows is a block of steps of one replicate (a long
    # single replicate is not one frame)
    small = list(res.trajectory_batches(rows=per_replicate // 3))
    assert len(small) > 7 and all(b["replicate"].nunique() == 1 for b in small)
    pd.testing.assert_frame_equal(pd.concat(small, ignore_index=True), whole)


def test_batched_parquet_write_that_fails_leaves_nothing(tmp_path):
    import pandas as pd

    from swarmsim.io import write_parquet

    target = tmp_path / "t.parquet"
    write_parquet(pd.DataFrame({"a": [1.0]}), target)

    def failing():
        yield pd.DataFrame({"a": [2.0]})
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        write_parquet(failing(), target)
    assert pd.read_parquet(target)["a"].tolist() == [1.0]  # the earlier file, untouched
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.parquet"]  # no temporary left
