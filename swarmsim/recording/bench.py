"""Benchmarks of the recording: what ``--rerun`` adds to a vehicle-level run's wall time.

The judged figure is measured the way a user meets it: ``swarmsim run SCENARIO --model
vehicle`` with and without ``--rerun FILE.rrd``, each a fresh process, on a random 200-PP
factory with 1,000 vehicles over 300 steps (physical mode). With ``--rerun`` the run forks a
recorder process before it simulates (it imports rerun meanwhile), then samples the
vehicles 4 times a step from their state segments, sends that and the tables to the
recorder and waits for the .rrd; all of that is the recording's cost. The two variants take
turns, twice each, and each one's faster time is kept (the machine is shared; the minimum is
the least disturbed, and taking turns spreads a change of load over both). Target: the
recording adds at most 50% to the run's wall time.

Reported beside it, not judged: the time of ``record_directory`` of the run's directory in
a warm process (what ``swarmsim rerun DIR`` does later),
the time to import :mod:`swarmsim.recording` (rerun) into a process that has the simulator,
the .rrd size, and a recording of 1,000 synthetic vehicles that needs no simulator.
Each figure is a dict ``name, value, unit, target, ok, note``.
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from swarmsim.benchmarks import bench_row
from swarmsim.factory.topologies import build_topology
from swarmsim.recording.synthetic import synthetic_positions, synthetic_trips

__all__ = ["OVERHEAD_TARGET", "bench_scenario_toml", "run_benchmarks"]

#: Largest admissible extra wall time of ``--rerun``, as a fraction of the run without it.
OVERHEAD_TARGET = 0.5

#: Samples per step of the benchmark recordings (the recording's default).
SAMPLES_PER_STEP = 4

#: Timed runs of each CLI variant (the fastest is kept).
REPEATS = 2


def bench_scenario_toml(size: int, fleet: int, steps: int, seed: int = 1) -> str:
    """The benchmark scenario as TOML: a random ``size``-PP factory, ``fleet`` vehicles.

    The initial stocks are drawn unequal (seeded), so that the guidance keeps the fleet
    moving; positions keep the default interval (one step), as in a run without --rerun.
    """
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    inputs = ", ".join(f"{v:.1f}" for v in rng.uniform(0, 40, size))
    outputs = ", ".join(f"{v:.1f}" for v in rng.uniform(0, 40, size))
    return (
        f'name = "bench-random-{size}"\nsteps = {steps}\nseed = {seed}\n\n'
        f'[factory]\ntopology = "random"\nsize = {size}\nproduction_gain = 0.1\n'
        f"input_levels = [{inputs}]\noutput_levels = [{outputs}]\n\n"
        '[control]\nlaw = "procedure1"\ngain = 0.5\n\n[transport]\ndelay = 3\n\n'
        f'[vehicles]\nmode = "physical"\nfleet = {fleet}\n'
    )


def _pin_to_one_cpu() -> None:
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})


def _cli_run(args: list[str], one_cpu: bool = False) -> tuple[float, float]:
    """Wall time and CPU time (user + system, s, the process and its reaped children) of
    one ``python -m swarmsim.cli.main ARGS``; ``one_cpu`` pins it to one CPU (no recorder
    is forked then). CPU time is less disturbed by other processes on a shared machine, but
    counts rerun's encoder threads and the recorder process in full."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "swarmsim.cli.main", *args],
        check=True,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        preexec_fn=_pin_to_one_cpu if one_cpu else None,
    )
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def _cli_seconds(
    variants: dict[str, list[str]], repeats: int, one_cpu: bool = False
) -> dict[str, tuple[float, float, list[float]]]:
    """Per variant: fastest wall time, fastest CPU time and every wall time (s) over
    ``repeats`` rounds. The variants take turns within each round, so that a change of load
    on a shared machine hits them alike instead of one variant's whole block."""
    walls: dict[str, list[float]] = {name: [] for name in variants}
    cpus: dict[str, list[float]] = {name: [] for name in variants}
    for _ in range(repeats):
        for name, args in variants.items():
            wall, cpu = _cli_run(args, one_cpu)
            walls[name].append(wall)
            cpus[name].append(cpu)
    return {name: (min(walls[name]), min(cpus[name]), walls[name]) for name in variants}


def _import_seconds() -> float:
    """Time (s) to import the recording layer (rerun) into a process that has the simulator
    (``swarmsim.recording`` itself loads its names lazily: its ``record`` module is the one
    that imports rerun)."""
    code = (
        "import time, swarmsim.cli.main, swarmsim.vehicles\n"
        "t = time.perf_counter(); import swarmsim.recording.record\n"
        "print(time.perf_counter() - t)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], check=True, capture_output=True, text=True
    ).stdout
    return float(out.split()[-1])


def _vehicle_level(tmp: Path, size: int, fleet: int, steps: int, repeats: int) -> list[dict]:
    scenario = tmp / "bench.toml"
    scenario.write_text(bench_scenario_toml(size, fleet, steps))
    base = ["run", str(scenario), "--model", "vehicle", "-q"]
    rrd = tmp / "run.rrd"
    variants = {
        "plain": [*base, "--out", str(tmp / "plain")],
        "rerun": [*base, "--out", str(tmp / "rec"), "--rerun", str(rrd)],
    }
    timed = _cli_seconds(variants, repeats)
    (plain_s, plain_cpu, plain_all), (rerun_s, rerun_cpu, rerun_all) = timed.values()
    one_cpu = []
    if hasattr(os, "sched_setaffinity"):
        alone = _cli_seconds(variants, repeats, one_cpu=True)
        alone_s, alone_rec_s = alone["plain"][0], alone["rerun"][0]
        one_cpu.append(
            bench_row(
                "recording/vehicle_overhead_ratio_one_cpu",
                (alone_rec_s - alone_s) / alone_s,
                "x run",
                note=f"both runs pinned to one CPU ({alone_s:.2f} s -> {alone_rec_s:.2f} s): "
                "no recorder fork, rerun imported in process; not judged",
            )
        )
    from swarmsim.recording import record_directory

    t0 = time.perf_counter()
    record_directory(tmp / "rec", tmp / "again.rrd", samples_per_step=SAMPLES_PER_STEP)
    record_s = time.perf_counter() - t0
    ratio = (rerun_s - plain_s) / plain_s
    sim_s = float(json.loads((tmp / "plain" / "summary.json").read_text())["wall_s"])
    what = f"{fleet} vehicles, {steps} steps, random {size}-PP factory, physical mode"
    return [
        bench_row(
            "recording/vehicle_run_s",
            plain_s,
            "s",
            note=f"swarmsim run --model vehicle ({what}), fresh process, best of {repeats} "
            f"({_listed(plain_all)})",
        ),
        bench_row(
            "recording/vehicle_run_with_rerun_s",
            rerun_s,
            "s",
            note=f"the same with --rerun (vehicles at {SAMPLES_PER_STEP} per step, recorded; "
            f"{_listed(rerun_all)}), taking turns with the run without",
        ),
        bench_row(
            "recording/vehicle_overhead_ratio",
            ratio,
            "x run",
            target=f"<= {OVERHEAD_TARGET}",
            ok=bool(ratio <= OVERHEAD_TARGET),
            note="(with --rerun - without) / without: fork, sampling, recording, all included",
        ),
        bench_row(
            "recording/vehicle_overhead_vs_simulation",
            (rerun_s - plain_s) / sim_s,
            "x sim",
            note=f"the same added time over the simulation alone ({sim_s:.2f} s, summary.json "
            "wall_s: no interpreter start, imports or result files); not judged",
        ),
        bench_row(
            "recording/vehicle_overhead_ratio_cpu",
            (rerun_cpu - plain_cpu) / plain_cpu,
            "x run",
            note=f"the same in CPU time ({plain_cpu:.2f} s -> {rerun_cpu:.2f} s; the recorder's "
            "import included), not judged",
        ),
        *one_cpu,
        bench_row(
            "recording/vehicle_record_s",
            record_s,
            "s",
            note="swarmsim rerun DIR of that run (vehicles sampled from segments.parquet), "
            "rerun imported",
        ),
        bench_row(
            "recording/import_s",
            _import_seconds(),
            "s",
            note="import swarmsim.recording.record (rerun) after the simulator's modules; "
            "the recorder process does it while the run simulates",
        ),
        bench_row("recording/vehicle_rrd_MB", rrd.stat().st_size / 1e6, "MB", note=what),
    ]


def _listed(seconds: list[float]) -> str:
    return ", ".join(f"{t:.2f}" for t in seconds) + " s"


def _synthetic(tmp: Path, fleet: int, steps: int) -> list[dict]:
    from swarmsim.recording import record_run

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
    path = tmp / "synthetic.rrd"
    t0 = time.perf_counter()
    record_run(
        path,
        factory=factory,
        levels=levels,
        steps=steps,
        positions_frame=positions,
        trips_frame=trips,
        samples_per_step=SAMPLES_PER_STEP,
    )
    rec_s = time.perf_counter() - t0
    what = f"{fleet} synthetic vehicles, {steps} steps, paper cycle"
    return [
        bench_row("recording/synthetic_record_s", rec_s, "s", note=f"{what}; no simulator run"),
        bench_row("recording/synthetic_rrd_MB", path.stat().st_size / 1e6, "MB", note=what),
    ]


def run_benchmarks(quick: bool = False) -> list[dict[str, Any]]:
    """Recording benchmarks; ``quick`` shrinks them (100 vehicles, 50 steps, 20 PPs, one run
    of each variant) and judges no target."""
    fleet, steps, size = (100, 50, 20) if quick else (1000, 300, 200)
    with tempfile.TemporaryDirectory(prefix="swarmsim-rec-bench-") as tmp:
        rows = _vehicle_level(Path(tmp), size, fleet, steps, 1 if quick else REPEATS)
        rows += _synthetic(Path(tmp), fleet, steps)
    if quick:  # the target is stated for the full size; a smoke run does not judge it
        for row in rows:
            row["ok"] = None
    return rows


if __name__ == "__main__":
    for fig in run_benchmarks(quick="--quick" in sys.argv[1:]):
        target = fig["target"] or ""
        print(f"{fig['name']:36s} {fig['value']:10.3f} {fig['unit']:6s} {target:8s} {fig['note']}")
