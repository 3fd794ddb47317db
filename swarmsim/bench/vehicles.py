"""Benchmarks of the vehicle level (``swarmsim bench``; not timed tests).

In one run:

(a) the bare SimPy floor: one process doing ``yield env.timeout(1)`` 10^6 times, events/s;
(b) a plain SimPy shuttle ring written here: V vehicles carry units station to station around
    6 stations (``simpy.Container`` stations that never run dry), always busy, trips/s;
(c) swarmsim's vehicle level (physical mode) on a factory where the fleet is busy at least
    80 % of the time, trips/s and SimPy events/s, and the ratio (c)/(b) (target >= 0.5), on
    two floors: ``busy_scenario`` (half of the trips are empty returns; a trip is any
    vehicle movement) and ``loaded_ring_scenario`` (every trip loaded, as in (b));
(d) a 200-PP random factory with 5,000 vehicles over 300 steps: wall time (target < 60 s)
    and peak memory (target < 1 GiB), measured in a fresh subprocess (its own ``VmHWM``,
    :func:`swarmsim.memory.peak_resident_bytes`: ``ru_maxrss`` would start from the
    parent's peak);
(e) the same kind of factory at 2,000 PPs (about 3,000 routes) with 50,000 vehicles over
    300 steps, once per ``[vehicles] dispatch`` mode the configuration offers: wall time
    (target < 10 s) and peak memory (target < 1 GiB), each in a fresh subprocess; and the
    cost per trip (wall time over vehicle movements) at 2,000 PPs over that at 200 PPs
    (target <= 2: the floor's cost grows with what moves, not with the routes that idle).

``python -m swarmsim.bench.vehicles`` prints the table; ``python -m swarmsim.bench.vehicles
big [PPS FLEET DISPATCH]`` runs one factory of (d)/(e) alone and prints its JSON (what the
subprocesses do).
"""

from __future__ import annotations

import json
import subprocess
import sys
import time

import networkx as nx
import numpy as np
import simpy

from swarmsim.bench import bench_row
from swarmsim.control.spec import ControlSpec
from swarmsim.factory import Factory, cycle, random_factory
from swarmsim.memory import peak_resident_bytes
from swarmsim.scenario.model import Scenario, TransportSpec
from swarmsim.vehicles import config as vehicle_config
from swarmsim.vehicles.simulate import simulate_vehicles

__all__ = ["busy_scenario", "large_scenario", "run_benchmarks"]

#: Targets of issue 3.
RATIO_TARGET = 0.5
BUSY_TARGET = 0.8
LARGE_WALL_TARGET_S = 60.0
LARGE_MEMORY_TARGET_B = 2**30
#: Targets of issue 12, section 3: the factory floor at 2,000 PPs and 50,000 vehicles.
FACTORY_PPS = 2000
FACTORY_FLEET = 50_000
FACTORY_WALL_TARGET_S = 10.0
FACTORY_MEMORY_TARGET_B = 2**30
#: Cost per trip at FACTORY_PPS over the cost per trip of (d), at most.
TRIP_COST_RATIO_TARGET = 2.0
#: Runs of (b) and (c) in a full benchmark; the best of each is reported.
REPEATS = 3


def bare_simpy(n: int) -> float:
    """(a): events/s of one process doing ``yield env.timeout(1)`` ``n`` times."""
    env = simpy.Environment()

    def ticker():
        for _ in range(n):
            yield env.timeout(1)

    env.process(ticker())
    t0 = time.perf_counter()
    env.run()
    return n / (time.perf_counter() - t0)


def shuttle_ring(vehicles: int, trips: int, stations: int = 6) -> float:
    """(b): trips/s of ``vehicles`` shuttles carrying one unit at a time around a ring."""
    env = simpy.Environment()
    stock = [simpy.Container(env, init=10**9) for _ in range(stations)]
    done = [0]
    per_vehicle = trips // vehicles

    def shuttle(k: int):
        for _ in range(per_vehicle):
            yield stock[k].get(1)
            yield env.timeout(1 + (k % 3))  # 1-3 steps between neighbouring stations
            k = (k + 1) % stations
            yield stock[k].put(1)
            done[0] += 1

    for v in range(vehicles):
        env.process(shuttle(v % stations))
    t0 = time.perf_counter()
    env.run()
    return done[0] / (time.perf_counter() - t0)


def busy_scenario(steps: int = 300, fleet: int = 80) -> Scenario:
    """(c): 6 PPs, routes both ways between the odd and the even PPs (18 routes, transits of
    3-7 steps); the odd PPs hold 10^5 units, the even ones none. Every route's guidance stays
    near +-1 (``+1`` odd -> even, ``-1``, a reverse trip, even -> odd), every pick-up is at an
    odd PP and every drop at an even one, so vehicles alternate loaded and empty trips and a
    fleet of 80 (fewer than the routes could use) is busy nearly all the time."""
    g = nx.DiGraph(name="busy-6")
    for i in range(1, 7):
        ang = 2 * np.pi * (i - 1) / 6
        g.add_node(i, pos=(20 * np.cos(ang), 20 * np.sin(ang)))
    k = 0
    for a in (1, 3, 5):
        for b in (2, 4, 6):
            for s, d in ((a, b), (b, a)):
                g.add_edge(s, d, delay=3 + k % 5)
                k += 1
    full = [1e5 if i % 2 == 0 else 0.0 for i in range(6)]  # PPs 1, 3, 5 (0-based even)
    f = Factory.from_graph(g, h=0.05, input_levels=full, output_levels=full)
    return Scenario(
        name="bench-busy",
        steps=steps,
        seed=1,
        factory=f,
        control=ControlSpec(law="procedure1", normalizer="arctan", gain=0.75, delta="min"),
        transport=TransportSpec("fixed", f.route_delays.copy()),
        vehicles={"mode": "physical", "fleet": fleet},
    )


def loaded_ring_scenario(steps: int = 300, fleet: int = 60) -> Scenario:
    """(c), every trip loaded: a cycle of 6 PPs with 10-step routes, every input buffer full
    (10^5 units) and every output empty, production slow (h = 10^-4). Every route's guidance
    stays at -1, so every dispatch is a reverse trip that picks at ``I^d`` and drops at
    ``O^s``, where the route into ``s`` picks next: a vehicle chains loaded trips around
    the ring, like the shuttles of (b), and a fleet of 60 (6 routes x 10 steps) is always
    loaded."""
    f = Factory.from_graph(cycle(6), h=1e-4, input_levels=1e5, output_levels=0.0)
    return Scenario(
        name="bench-loaded-ring",
        steps=steps,
        seed=1,
        factory=f,
        control=ControlSpec(law="procedure1", normalizer="arctan", gain=0.75, delta="min"),
        transport=TransportSpec("fixed", np.full(6, 10, dtype=np.int64)),
        vehicles={"mode": "physical", "fleet": fleet},
    )


def dispatch_modes() -> tuple[str, ...]:
    """Every ``[vehicles] dispatch`` mode the configuration offers (``fleet`` first)."""
    return tuple(getattr(vehicle_config, "DISPATCH", ("fleet",)))


def large_scenario(
    n: int = 200, fleet: int = 5000, steps: int = 300, dispatch: str = "fleet"
) -> Scenario:
    """(d), (e): a seeded random factory of ``n`` PPs (a spanning cycle plus chords), initial
    levels 0-40, the consensus law, trip times from the layout at 10 m/step with 10 %
    jitter; ``dispatch`` the physical floor's dispatch mode."""
    g = random_factory(n, seed=7)
    rng = np.random.default_rng(7)
    f = Factory.from_graph(
        g,
        h=0.1,
        input_levels=rng.uniform(0, 40, n).round(),
        output_levels=rng.uniform(0, 40, n).round(),
    )
    return Scenario(
        name="bench-large",
        steps=steps,
        seed=1,
        factory=f,
        # The consensus law has no dead zone, so the routes keep dispatching (about 14,000
        # trips in 300 steps) instead of settling inside the dead zone of Procedure 1.
        control=ControlSpec(law="consensus", normalizer="arctan", gain=0.3),
        transport=TransportSpec("fixed", np.zeros(f.n_routes, dtype=np.int64)),
        vehicles={
            "mode": "physical",
            "fleet": fleet,
            "transit": {"model": "distance", "jitter": 0.1},
            "speed": 10.0,
            **({} if dispatch == "fleet" else {"dispatch": dispatch}),
        },
    )


def _vehicle_level(sc: Scenario, replicates: int) -> dict:
    t0 = time.perf_counter()
    res = simulate_vehicles(sc, replicates=replicates, seed=3, detail=())
    wall = time.perf_counter() - t0
    s = res.summary()
    trips = s["trips_loaded"] + s["trips_virtual"] + s["trips_empty"]
    return {
        "wall": wall,
        "trips": trips,
        "loaded": s["trips_loaded"] + s["trips_virtual"],
        "events": s["des_events"],
        "utilisation": s["utilisation"],
    }


def large_run(n: int = 200, fleet: int = 5000, dispatch: str = "fleet", steps: int = 300) -> dict:
    """(d), (e) in this process: wall time and peak resident memory."""
    sc = large_scenario(n, fleet, steps, dispatch)
    t0 = time.perf_counter()
    res = simulate_vehicles(sc, replicates=1, seed=3, detail=())
    wall = time.perf_counter() - t0
    s = res.summary()
    # VmHWM, not ru_maxrss: the latter starts from the parent's peak (vfork + exec)
    peak = peak_resident_bytes()
    return {
        "wall_s": wall,
        "peak_bytes": peak,
        "pps": sc.factory.n_pp,
        "routes": sc.factory.n_routes,
        "fleet": s["fleet"],
        "dispatch": dispatch,
        "trips": s["trips_loaded"] + s["trips_virtual"] + s["trips_empty"],
        "des_events": s["des_events"],
        "utilisation": s["utilisation"],
    }


def _large_subprocess(n: int, fleet: int, dispatch: str, steps: int = 300) -> dict:
    """:func:`large_run` in a fresh interpreter (its own peak memory)."""
    args = ["big", str(n), str(fleet), dispatch, str(steps)]
    out = subprocess.run(
        [sys.executable, "-m", "swarmsim.bench.vehicles", *args],
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def run_benchmarks(quick: bool = False) -> list[dict]:
    """Run (a)-(d); ``quick`` shrinks every size (for a smoke test), targets are then not judged."""
    rows = []
    n_a = 10**5 if quick else 10**6
    ev = bare_simpy(n_a)
    rows.append(
        bench_row("simpy_bare_timeouts", ev, "events/s", note=f"one process, {n_a:,} timeouts")
    )
    # (b) and (c) alternate, best of REPEATS each: the machine is shared, and the ratio
    # should compare the two codes, not two moments of the machine's load.
    repeats = 1 if quick else REPEATS
    sc = busy_scenario(steps=60 if quick else 300)
    loaded_sc = loaded_ring_scenario(steps=60 if quick else 300)
    ring, trips_s, vl, loaded_s, lr = 0.0, 0.0, {}, 0.0, {}
    for _ in range(repeats):
        ring = max(ring, shuttle_ring(60, 2 * 10**4 if quick else 3 * 10**5))
        run = _vehicle_level(sc, 1 if quick else 4)
        if run["trips"] / run["wall"] > trips_s:
            trips_s, vl = run["trips"] / run["wall"], run
        run = _vehicle_level(loaded_sc, 1 if quick else 4)
        if run["loaded"] / run["wall"] > loaded_s:
            loaded_s, lr = run["loaded"] / run["wall"], run
    note = f"60 vehicles, 6 stations, always busy; best of {repeats}"
    rows.append(bench_row("simpy_shuttle_ring", ring, "trips/s", note=note))
    ratio = trips_s / ring
    judge = None if quick else True
    rows.append(
        bench_row(
            "vehicle_level_trips",
            trips_s,
            "trips/s",
            note=f"busy-6: 18 routes, fleet 80, 4 x 300 steps, utilisation "
            f"{vl['utilisation']:.2f}; best of {repeats}; a trip is any vehicle movement, "
            f"{vl['loaded'] / vl['trips']:.0%} of them loaded "
            f"({vl['loaded'] / vl['wall']:.3g} loaded trips/s)",
        )
    )
    rows.append(
        bench_row(
            "vehicle_level_events",
            vl["events"] / vl["wall"],
            "events/s",
            note="SimPy events processed",
        )
    )
    rows.append(
        bench_row(
            "vehicle_level_utilisation",
            vl["utilisation"],
            "fraction",
            BUSY_TARGET,
            (vl["utilisation"] >= BUSY_TARGET) if judge else None,
            "fleet busy (loaded, empty or blocked)",
        )
    )
    rows.append(
        bench_row(
            "vehicle_vs_shuttle_ratio",
            ratio,
            "ratio",
            RATIO_TARGET,
            (ratio >= RATIO_TARGET) if judge else None,
            "(c) trips/s over (b) trips/s",
        )
    )
    loaded_ratio = loaded_s / ring
    rows.append(
        bench_row(
            "vehicle_level_loaded_ring_trips",
            loaded_s,
            "trips/s",
            note=f"loaded ring: 6 routes of 10 steps, fleet 60, 4 x 300 steps, every trip "
            f"loaded ({lr['loaded']:,} of {lr['trips']:,}), utilisation "
            f"{lr['utilisation']:.2f}; best of {repeats}",
        )
    )
    rows.append(
        bench_row(
            "loaded_ring_vs_shuttle_ratio",
            loaded_ratio,
            "ratio",
            RATIO_TARGET,
            (loaded_ratio >= RATIO_TARGET and lr["utilisation"] >= BUSY_TARGET) if judge else None,
            "(c) on the loaded ring, loaded trips/s over (b) trips/s",
        )
    )
    rows.extend(_factory_rows(quick))
    return rows


def _wall_and_memory(
    name: str, run: dict, wall_target: float, memory_target: float, judge: bool, note: str
) -> list[dict]:
    """The wall-time (s) and peak-memory (bytes) rows of one :func:`large_run` subprocess."""
    return [
        bench_row(
            f"{name}_wall",
            run["wall_s"],
            "s",
            wall_target,
            run["wall_s"] < wall_target if judge else None,
            note,
        ),
        bench_row(
            f"{name}_peak_memory",
            run["peak_bytes"],
            "bytes",
            memory_target,
            run["peak_bytes"] < memory_target if judge else None,
            "peak resident set of the subprocess (its VmHWM)",
        ),
    ]


def _factory_rows(quick: bool) -> list[dict]:
    """(d) and (e); ``quick``: 30 and 300 PPs over 50 steps, targets not judged."""
    rows = []
    small_n, small_fleet, big_n, big_fleet, steps = 200, 5000, FACTORY_PPS, FACTORY_FLEET, 300
    if quick:
        small_n, small_fleet, big_n, big_fleet, steps = 30, 300, 300, 7500, 50
    judge = not quick
    big = _large_subprocess(small_n, small_fleet, "fleet", steps)
    note = (
        f"{big['pps']} PPs, {big['routes']} routes, {big['fleet']} vehicles, {steps} steps, "
        f"{big['trips']:,} trips, utilisation {big['utilisation']:.2f}"
    )
    rows.extend(
        _wall_and_memory(
            "large_factory", big, LARGE_WALL_TARGET_S, LARGE_MEMORY_TARGET_B, judge, note
        )
    )
    small_cost = big["wall_s"] / max(big["trips"], 1)
    for dispatch in dispatch_modes():
        run = _large_subprocess(big_n, big_fleet, dispatch, steps)
        note = (
            f"{run['pps']} PPs, {run['routes']} routes, {run['fleet']:,} vehicles, {steps} "
            f"steps, dispatch {dispatch}: {run['trips']:,} trips, {run['des_events']:,} SimPy "
            f"events, utilisation {run['utilisation']:.2f}"
        )
        rows.extend(
            _wall_and_memory(
                f"factory_{dispatch}",
                run,
                FACTORY_WALL_TARGET_S,
                FACTORY_MEMORY_TARGET_B,
                judge,
                note,
            )
        )
        cost = run["wall_s"] / max(run["trips"], 1)
        ratio = cost / small_cost
        rows.append(
            bench_row(
                f"factory_{dispatch}_trip_cost_ratio",
                ratio,
                "ratio",
                TRIP_COST_RATIO_TARGET,
                ratio <= TRIP_COST_RATIO_TARGET if judge else None,
                f"wall per trip at {run['pps']} PPs ({cost * 1e6:.3g} us, dispatch {dispatch}) "
                f"over wall per trip at {big['pps']} PPs ({small_cost * 1e6:.3g} us, fleet)",
            )
        )
    return rows


def _main(argv: list[str]) -> int:
    if argv[:1] == ["big"]:
        args = argv[1:]
        n = int(args[0]) if args else 200
        fleet = int(args[1]) if len(args) > 1 else 5000
        dispatch = args[2] if len(args) > 2 else "fleet"
        steps = int(args[3]) if len(args) > 3 else 300
        print(json.dumps(large_run(n, fleet, dispatch, steps)))
        return 0
    for r in run_benchmarks(quick="--quick" in argv):
        ok = "" if r["ok"] is None else ("ok" if r["ok"] else "MISSED")
        target = "" if r["target"] is None else f"(target {r['target']:g})"
        print(
            f"{r['name']:28s} {r['value']:14,.3f} {r['unit']:9s} {target:16s} {ok:6s} {r['note']}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
