"""Benchmarks of the recording: what recording a vehicle-level run adds to its wall time.

``run_benchmarks()`` runs a vehicle-level run of 1,000 vehicles over 300 steps on a random
200-PP factory (physical mode, positions sampled at the recording's 4 per step), records it
with :func:`~swarmsim.recording.record.record_run`, and reports the run's wall time, the
recording's wall time and file size, and their ratio (target: recording <= 50% of the run).
It also records 1,000 synthetic vehicles on the paper's cycle, which needs no simulator.
Each figure is a dict ``name, value, unit, target, ok, note``.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from swarmsim.benchmarks import bench_row
from swarmsim.factory.topologies import build_topology
from swarmsim.recording.directory import levels_from_trajectories
from swarmsim.recording.record import record_run
from swarmsim.recording.synthetic import synthetic_positions, synthetic_trips

__all__ = ["OVERHEAD_TARGET", "run_benchmarks"]

#: Largest admissible recording time as a fraction of the vehicle-level run's wall time.
OVERHEAD_TARGET = 0.5

#: Samples per step of the benchmark recordings (the recording's default).
SAMPLES_PER_STEP = 4


def _bench_scenario(size: int, fleet: int, steps: int, seed: int = 1):
    from swarmsim.scenario.loader import parse_scenario

    # Unequal initial stocks, so that the guidance keeps the fleet moving.
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    table = {
        "name": f"bench-random-{size}",
        "steps": steps,
        "seed": seed,
        "factory": {
            "topology": "random",
            "size": size,
            "production_gain": 0.1,
            "input_levels": rng.uniform(0, 40, size).round(1).tolist(),
            "output_levels": rng.uniform(0, 40, size).round(1).tolist(),
        },
        "control": {"law": "procedure1", "gain": 0.5},
        "transport": {"delay": 3},
        "vehicles": {
            "mode": "physical",
            "fleet": fleet,
            "position_interval": 1.0 / SAMPLES_PER_STEP,
        },
    }
    return parse_scenario(table, "<recording bench>")


def _record(path: Path, **kwargs) -> tuple[float, float]:
    t0 = time.perf_counter()
    record_run(path, samples_per_step=SAMPLES_PER_STEP, **kwargs)
    return time.perf_counter() - t0, path.stat().st_size / 1e6


def _vehicle_level(tmp: Path, size: int, fleet: int, steps: int) -> list[dict]:
    try:
        from swarmsim.vehicles import simulate_vehicles
    except ImportError as exc:  # the vehicle level is optional for this benchmark
        return [
            bench_row(
                "recording/vehicle_run_s",
                float("nan"),
                "s",
                note=f"vehicle level unavailable: {exc}",
            )
        ]
    scenario = _bench_scenario(size, fleet, steps)
    t0 = time.perf_counter()
    res = simulate_vehicles(scenario, 1, steps=steps)
    tabs = res.tables()  # positions are sampled here; `swarmsim run` does the same
    run_s = time.perf_counter() - t0
    rec_s, size_mb = _record(
        tmp / "vehicle.rrd",
        factory=scenario.factory,
        levels=levels_from_trajectories(tabs["trajectories"], 0, "trajectories"),
        steps=steps,
        routes_frame=tabs["routes"],
        positions_frame=tabs["positions"],
        trips_frame=tabs["trips"],
        events_frame=tabs["events"],
    )
    what = f"{fleet} vehicles, {steps} steps, random {size}-PP factory, physical mode"
    ratio = rec_s / run_s
    return [
        bench_row(
            "recording/vehicle_run_s", run_s, "s", note=f"{what}: simulate_vehicles + tables()"
        ),
        bench_row(
            "recording/vehicle_record_s",
            rec_s,
            "s",
            note=f"record_run of that run, {len(tabs['trips'])} trips",
        ),
        bench_row(
            "recording/vehicle_rrd_MB",
            size_mb,
            "MB",
            note=f"{SAMPLES_PER_STEP} position samples per step",
        ),
        bench_row(
            "recording/vehicle_overhead_ratio",
            ratio,
            "x run",
            target=f"<= {OVERHEAD_TARGET}",
            ok=bool(ratio <= OVERHEAD_TARGET),
            note="recording wall time / vehicle-level run wall time (real vehicle-level output)",
        ),
    ]


def _synthetic(tmp: Path, fleet: int, steps: int) -> list[dict]:
    factory = build_topology(
        "cycle",
        6,
        h=0.1,
        input_levels=[15, 40, 30, 10, 5, 2],
        output_levels=[27, 25, 2, 15, 30, 17],
    )
    rng = np.random.default_rng(np.random.SeedSequence(2))
    trips = synthetic_trips(factory, fleet, steps, rng)
    positions = synthetic_positions(factory, trips, steps, SAMPLES_PER_STEP)
    levels = 20.0 + np.cumsum(rng.normal(0.0, 1.0, (steps + 1, factory.n_buffers)), axis=0)
    rec_s, size_mb = _record(
        tmp / "synthetic.rrd",
        factory=factory,
        levels=levels,
        steps=steps,
        positions_frame=positions,
        trips_frame=trips,
    )
    what = f"{fleet} synthetic vehicles, {steps} steps, paper cycle"
    return [
        bench_row(
            "recording/synthetic_record_s",
            rec_s,
            "s",
            note=f"{what}; no simulator run to compare with",
        ),
        bench_row("recording/synthetic_rrd_MB", size_mb, "MB", note=what),
    ]


def run_benchmarks(quick: bool = False) -> list[dict[str, Any]]:
    """Recording benchmarks; ``quick`` shrinks them (100 vehicles, 50 steps, 20 PPs)."""
    fleet, steps, size = (100, 50, 20) if quick else (1000, 300, 200)
    with tempfile.TemporaryDirectory(prefix="swarmsim-rec-bench-") as tmp:
        rows = _vehicle_level(Path(tmp), size, fleet, steps) + _synthetic(Path(tmp), fleet, steps)
    if quick:  # the target is stated for the full size; a smoke run does not judge it
        for row in rows:
            row["ok"] = None
    return rows


if __name__ == "__main__":
    for fig in run_benchmarks():
        print(
            f"{fig['name']:36s} {fig['value']:10.3f} {fig['unit']:6s} {fig['target'] or '':8s} {fig['note']}"
        )
