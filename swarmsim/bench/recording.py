"""Benchmarks of the recording: its own cost per vehicle-step and per buffer-step.

A recording's cost has a fixed part (opening the file, the static factory, the blueprint)
and parts that grow with the vehicles and with the factory. Both rates are measured as a
slope between two sizes, so that the fixed part drops out, and only the recording is timed
(the simulations run before, untimed), in this process with rerun already imported:

* per vehicle-step: a vehicle-level run of the same random factory with a small and a large
  fleet, recorded as ``swarmsim run --rerun`` records it (the state segments sampled 4
  times a step, then ``record_run``); slope = added seconds / (added vehicles x steps).
* per buffer-step: aggregate-model runs of a small and a large random factory, recorded
  with their route signals and units in transit; slope = added seconds / (added buffers x
  steps). A random factory's routes grow with its PPs, so this rate includes the route
  signals and the units in transit that come with each buffer (the note gives the counts).

Each recording is timed ``REPEATS`` times, taking turns, and the fastest kept (the machine
is shared; the minimum is the least disturbed). Reported beside them: the time of one whole
recording of the large vehicle run and its .rrd size, the import of rerun in a fresh
process, and what ``--rerun`` adds to ``swarmsim run`` end to end (fresh processes). No
target is judged: the recording's cost is reported, not held to a ratio.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from swarmsim.bench import bench_row

__all__ = ["bench_scenario_toml", "run_benchmarks"]

#: Samples per step of the benchmark recordings (the recording's default).
SAMPLES_PER_STEP = 4

#: Timings of each recording (the fastest is kept).
REPEATS = 3


def bench_scenario_toml(size: int, fleet: int, steps: int, seed: int = 1) -> str:
    """The benchmark scenario as TOML: a random ``size``-PP factory, ``fleet`` vehicles.

    The initial stocks are drawn unequal (seeded), so that the guidance keeps the fleet
    moving.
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


def _scenario(size: int, fleet: int, steps: int):
    from swarmsim.scenario.loader import parse_scenario

    return parse_scenario(tomllib.loads(bench_scenario_toml(size, fleet, steps)), "<bench>")


def _vehicle_job(size: int, fleet: int, steps: int):
    """A recording of a simulated vehicle-level run, as ``run --rerun`` makes it."""
    from swarmsim.recording import record_run
    from swarmsim.recording.motion import sample_ticks, tracks_from_samples
    from swarmsim.vehicles import VehicleConfig, simulate_vehicles

    sc = _scenario(size, fleet, steps)
    config = VehicleConfig.from_table(sc.vehicles, source=sc.source, factory=sc.factory)
    res = simulate_vehicles(sc, 1, steps=steps, config=config)
    routes, events = res.routes(), res.events()

    def record(path: Path) -> Path:
        ticks = sample_ticks(steps, SAMPLES_PER_STEP)
        tracks = tracks_from_samples(res.position_samples(0, ticks))
        return record_run(
            path,
            factory=sc.factory,
            levels=res.levels[0],
            steps=steps,
            routes_frame=routes,
            events_frame=events,
            vehicle_tracks=tracks,
            samples_per_step=SAMPLES_PER_STEP,
        )

    return record


def _aggregate_job(size: int, steps: int):
    """A recording of a simulated aggregate-model run (units in transit drawn)."""
    from swarmsim.aggregate import simulate_aggregate
    from swarmsim.recording import record_run

    sc = _scenario(size, 0, steps)
    res = simulate_aggregate(sc, 1, steps=steps, detail=(0,))
    routes = res.routes_frame()

    def record(path: Path) -> Path:
        return record_run(
            path,
            factory=sc.factory,
            levels=res.levels[0],
            steps=steps,
            routes_frame=routes,
            samples_per_step=SAMPLES_PER_STEP,
        )

    return record, sc.factory.n_routes


def _fastest(jobs: dict[str, Any], tmp: Path, repeats: int) -> dict[str, float]:
    """Fastest time (s) of each recording job over ``repeats`` rounds, the jobs taking
    turns within a round (a change of load then hits them alike)."""
    best = dict.fromkeys(jobs, np.inf)
    for _ in range(repeats):
        for name, job in jobs.items():
            t0 = time.perf_counter()
            job(tmp / f"{name}.rrd")
            best[name] = min(best[name], time.perf_counter() - t0)
    return best


def _fresh_process_seconds(code: str) -> float:
    out = subprocess.run(
        [sys.executable, "-c", code], check=True, capture_output=True, text=True
    ).stdout
    return float(out.split()[-1])


def _cli_seconds(args: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "swarmsim.cli.main", *args],
        check=True,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
    )
    return time.perf_counter() - t0


def _end_to_end(tmp: Path, size: int, fleet: int, steps: int, repeats: int) -> list[dict]:
    """``swarmsim run --model vehicle`` with and without ``--rerun``, fresh processes."""
    scenario = tmp / "bench.toml"
    scenario.write_text(bench_scenario_toml(size, fleet, steps))
    base = ["run", str(scenario), "--model", "vehicle", "-q"]
    plain, rerun = [], []
    for _ in range(repeats):
        plain.append(_cli_seconds([*base, "--out", str(tmp / "plain")]))
        rerun.append(
            _cli_seconds([*base, "--out", str(tmp / "rec"), "--rerun", str(tmp / "r.rrd")])
        )
    what = f"{fleet} vehicles, {steps} steps, random {size}-PP factory, physical mode"
    return [
        bench_row("recording/cli_run_s", min(plain), "s", note=f"swarmsim run ({what})"),
        bench_row(
            "recording/cli_rerun_added_s",
            min(rerun) - min(plain),
            "s",
            note=f"what --rerun adds to it ({min(rerun):.2f} s), rerun's import included; "
            f"fresh processes, best of {repeats} each",
        ),
    ]


def run_benchmarks(quick: bool = False) -> list[dict[str, Any]]:
    """Recording benchmarks; ``quick`` shrinks them (smaller fleets, factories and runs,
    one timing each) for a smoke test."""
    steps = 50 if quick else 300
    size = 20 if quick else 200
    fleets = (25, 100) if quick else (250, 1000)
    sizes = (10, 40) if quick else (50, 200)
    repeats = 1 if quick else REPEATS
    import swarmsim.recording.record  # noqa: F401  (rerun, imported before anything is timed)

    with tempfile.TemporaryDirectory(prefix="swarmsim-rec-bench-") as d:
        tmp = Path(d)
        small_v, large_v = (_vehicle_job(size, f, steps) for f in fleets)
        (small_a, m_small), (large_a, m_large) = (_aggregate_job(n, steps) for n in sizes)
        jobs = {"v_small": small_v, "v_large": large_v, "a_small": small_a, "a_large": large_a}
        small_v(tmp / "warm-up.rrd")  # the first recording in a process pays one-off costs
        t = _fastest(jobs, tmp, repeats)
        rrd_mb = (tmp / "v_large.rrd").stat().st_size / 1e6
        import_s = _fresh_process_seconds(
            "import time, swarmsim.vehicles; t = time.perf_counter(); "
            "import swarmsim.recording.record; print(time.perf_counter() - t)"
        )
        cli = _end_to_end(tmp, size, fleets[1], steps, 1 if quick else 2)
    per_vehicle = (t["v_large"] - t["v_small"]) / ((fleets[1] - fleets[0]) * steps)
    per_buffer = (t["a_large"] - t["a_small"]) / (2 * (sizes[1] - sizes[0]) * steps)
    best = f"best of {repeats}"
    return [
        bench_row(
            "recording/per_vehicle_step_us",
            per_vehicle * 1e6,
            "us",
            note=f"slope between {fleets[0]} and {fleets[1]} vehicles ({t['v_small']:.3f} s -> "
            f"{t['v_large']:.3f} s), {steps} steps, random {size}-PP factory, sampled "
            f"{SAMPLES_PER_STEP} per step; {best}",
        ),
        bench_row(
            "recording/per_buffer_step_us",
            per_buffer * 1e6,
            "us",
            note=f"slope between {sizes[0]} and {sizes[1]} PPs ({2 * sizes[0]} -> "
            f"{2 * sizes[1]} buffers, {m_small} -> {m_large} routes with their signals and "
            f"units in transit; {t['a_small']:.3f} s -> {t['a_large']:.3f} s), aggregate "
            f"model, {steps} steps; {best}",
        ),
        bench_row(
            "recording/vehicle_record_s",
            t["v_large"],
            "s",
            note=f"one whole recording of {fleets[1]} vehicles, {steps} steps, random "
            f"{size}-PP factory (rerun imported); {best}",
        ),
        bench_row("recording/vehicle_rrd_MB", rrd_mb, "MB", note="that recording's size"),
        bench_row(
            "recording/import_s",
            import_s,
            "s",
            note="import swarmsim.recording.record (rerun) after the simulator, fresh process",
        ),
        *cli,
    ]


if __name__ == "__main__":
    for fig in run_benchmarks(quick="--quick" in sys.argv[1:]):
        print(f"{fig['name']:34s} {fig['value']:10.3f} {fig['unit']:3s} {fig['note']}")
