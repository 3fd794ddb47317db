"""Benchmarks of runs at scale (``swarmsim bench --suite sweep``): sweeps, reductions, workers.

Every figure is measured in a fresh subprocess (its own peak memory, no warm caches from
another case), the compared pairs one right after the other on the same machine, in
:data:`ROUNDS` alternating rounds where one figure is a ratio of two commands (the median
of the rounds' ratios).
End to end with full trajectories (one ``simulate_aggregate`` call, case 2-2, R = 10^4,
beside the NumPy reference) is the aggregate suite's row ``case-2-2 R=10000 end to end``
(:mod:`swarmsim.bench.aggregate`), which carries item 8's target; it is not measured twice.

* reduced: case 2-2, R = 10^4, through ``run --reduce``'s pipeline
  (:func:`swarmsim.cli.run_reduce.reduce_replicates`: batches streamed, reduced to per-step
  statistics and per-replicate metrics, dropped), beside the same replicates only streamed;
* a sweep's throughput against one run of the same total replicates (both reduced, both
  whole commands, each timed from before its import, :func:`_command`: ``swarmsim sweep`` of
  4 points x R/4 on the default pool, ``swarmsim run --reduce``), R = 10^5: at R = 10^4 the
  reduced run takes well under two seconds and the start of the pool's worker processes,
  not the sweep's throughput, made the figure. Since
  the run became faster (2.7-4.9 s at R = 10^5), the start weighs on that size too, so the
  same comparison at R = 10^6 is shown beside it, not judged;
* the vehicle level with ``workers = 2`` (this process and one pool worker) against 1,
  R = 800 replicates of 300 steps (about ten seconds on one worker; with R = 8, a fraction
  of a second of work, the pool's start was most of the 2-worker run and the figure
  measured that instead of the parallel run); beside it, not judged, two independent
  one-worker processes of R/2 each at the same time against 1: what this machine gives two
  processes at all (on these shared 2-core machines each of two runs 5-50% slower than one
  alone): the scale the judged row is read against, not a bound on it (the halves are fixed,
  the slower one counts; the pool balances its workers but pays for its start);
* peak memory of 100,000 reduced replicates of case 2-3.

Throughput is in buffer-steps per second, ``R x T x 2N / wall``.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from swarmsim.bench import bench_row

__all__ = ["TARGETS", "run_benchmarks"]

TARGETS = {
    "reduced": 2e8,  # buffer-steps/s, reduced
    "sweep_ratio": 0.8,  # sweep throughput / one run's
    "vehicle_ratio": 1.7,  # 2 workers / 1 worker
    "reduce_memory_mib": 1024.0,  # 100,000 replicates of case 2-3, reduced
}
#: Alternating rounds of the compared commands (the figure: the median of the rounds'
#: ratios, :func:`_paired`); 1 for --quick. Five, not two (until session 8): this 2-core
#: machine's speed moves 30-40% over minutes, and in four bench runs of the same code the
#: two-round figures spread over 0.79-0.89 (sweep) and 1.44-1.85 (vehicles), wider than the
#: targets' margins; a median of five rounds is moved by no two slow ones. Every round's
#: ratio is shown beside the median.
ROUNDS = 5
#: Timed calls of the reduced pipeline in one process (median), after one call of the size.
REPEATS = 7


def _python(code: str) -> dict:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    if out.returncode != 0:
        raise RuntimeError(f"benchmark failed:\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def _command(args: list[str]) -> dict:
    """Wall time and peak memory of a ``swarmsim`` command in its own process.

    The time runs from before the command's import (``swarmsim.cli.main``, which loads
    nothing heavy) to its return: each command pays for what it loads, the run for its model
    and kernels, the sweep for its pool's start (whose forkserver loads the same), which is
    what a user waits for; only the interpreter's own start, the same for every command, is
    left out. (Until session 7 the clock started after an import of :mod:`swarmsim.memory`,
    which loads the aggregate model: 0.8-1.6 s of a run's imports were off its clock while
    the sweep's pool paid them on its.) The memory is the larger of the process's own
    high-water mark (``VmHWM``) and its children's ``ru_maxrss`` (worker processes forked by
    the forkserver, which starts small, so theirs is their own)."""
    code = (
        "import json, resource, sys, time\n"
        "t = time.perf_counter()\n"
        "from swarmsim.cli.main import main\n"
        f"rc = main({args!r})\n"
        "wall = time.perf_counter() - t\n"
        "from swarmsim.memory import peak_resident_bytes\n"
        "rss = max(peak_resident_bytes() / 2**20,"
        " resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024)\n"
        "print(json.dumps({'rc': rc, 'wall_s': wall, 'peak_rss_mib': rss}))\n"
    )
    out = _python(code)
    if out["rc"] != 0:  # a failed command's time is not a figure
        raise RuntimeError(f"benchmark command swarmsim {' '.join(args)} exited {out['rc']}")
    return out


def _reduced(reps: int, repeats: int) -> dict:
    """The reduced pipeline against the same replicates streamed with nothing done to them
    (``stream_aggregate`` with a callback that returns at once): the difference is what the
    statistics and the metrics cost."""
    code = f"""
import json, statistics, time
from swarmsim.aggregate import stream_aggregate
from swarmsim.cli.run_reduce import reduce_replicates
from swarmsim.scenario import load_scenario
sc = load_scenario("paper/case-2-2")
reduce_replicates(sc, {reps}, 1, None)  # imports (scipy.stats), kernels, the merge, memory
walls, sims = [], []
for _ in range({repeats}):
    t = time.perf_counter()
    reduce_replicates(sc, {reps}, 1, None)
    walls.append(time.perf_counter() - t)
    t = time.perf_counter()
    stream_aggregate(sc, {reps}, 1, None, on_batch=lambda first, levels, transit: None)
    sims.append(time.perf_counter() - t)
print(json.dumps({{"wall_s": statistics.median(walls), "sim_s": statistics.median(sims),
                  "work": {reps} * sc.steps * sc.factory.n_buffers}}))
"""
    return _python(code)


def _vehicle_code(workers: int, reps: int, steps: int, first: int = 0) -> str:
    return f"""
import json, time
from swarmsim.scenario import load_scenario
from swarmsim.vehicles import simulate_vehicles
sc = load_scenario("vehicles/case-2-3-floor")
t = time.perf_counter()
simulate_vehicles(sc, replicates={reps}, seed=1, steps={steps}, workers={workers},
                  first_replicate={first})
print(json.dumps({{"wall_s": time.perf_counter() - t}}))
"""


def _vehicles(workers: int, reps: int, steps: int) -> dict:
    return _python(_vehicle_code(workers, reps, steps))


def _vehicle_halves(reps: int, steps: int) -> float:
    """Wall time (s) of two independent one-worker processes, each of half the replicates,
    run at the same time (the slower one's): the most two processes get from this
    machine's two cores, with no pool to start and nothing to hand over."""
    half = reps // 2
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", _vehicle_code(1, n, steps, first)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for first, n in ((0, half), (half, reps - half))
    ]
    walls = []
    for proc in procs:
        out, err = proc.communicate()
        if proc.returncode != 0:
            raise RuntimeError(f"benchmark failed:\n{err[-2000:]}")
        walls.append(json.loads(out.strip().splitlines()[-1])["wall_s"])
    return max(walls)


def _paired(ones: list[float], manys: list[float]) -> tuple[float, str]:
    """The median over rounds of each round's ratio ``one / many``, and every round's ratio
    for the note. The two commands of a round ran one right after the other, so their ratio
    compares them at one moment of the machine's speed; a ratio of the two medians would
    compare the times of different rounds (in one bench run, 0.80 against a median of the
    rounds' ratios of 0.93 when the machine sped up between rounds)."""
    ratios = [a / b for a, b in zip(ones, manys, strict=True)]
    return statistics.median(ratios), ", ".join(f"{r:.2f}" for r in ratios)


def _sweep_against_run(total: int, rounds: int) -> tuple[list[float], list[float]]:
    """Wall times (s) of ``swarmsim run paper/case-2-2 -R total --reduce`` and of
    ``swarmsim sweep`` of 4 points x total/4 replicates (reduced, the default chunk),
    one of each per round, in ``rounds`` alternating rounds."""
    with tempfile.TemporaryDirectory(prefix="swarmsim-bench-") as tmp:
        sweep_file = Path(tmp) / "bench-sweep.toml"
        per = total // 4
        sweep_file.write_text(
            'scenario = "paper/case-2-2"\n'
            f"replicates = {per}\nseed = 1\nreduce = true\n"
            '[grid]\n"control.gain" = [0.7, 0.73, 0.75, 0.77]\n'
        )
        ones, manys = [], []
        for k in range(rounds):
            ones.append(
                _command(
                    ["run", "paper/case-2-2", "-R", str(total), "--reduce", "-q", "--out",
                     f"{tmp}/run-{k}"]
                )["wall_s"]
            )  # fmt: skip
            manys.append(
                _command(["sweep", str(sweep_file), "-q", "--out", f"{tmp}/sweep-{k}"])["wall_s"]
            )
    return ones, manys


def run_benchmarks(quick: bool = False) -> list[dict]:
    """Measure the figures of the module docstring (``quick``: small sizes, not judged)."""
    rows: list[dict] = []
    judge = not quick
    reps = 500 if quick else 10_000

    def row(name, value, unit, key, ok, note):
        target = TARGETS[key]
        shown = f">= {target:g}" if key != "reduce_memory_mib" else f"< {target:g}"
        rows.append(bench_row(name, value, unit, shown, ok if judge else None, note))

    rounds = 1 if quick else ROUNDS
    red = _reduced(reps, 1 if quick else REPEATS)
    r_rate = red["work"] / red["wall_s"]
    row(
        f"case-2-2 R={reps} end to end, reduced",
        r_rate,
        "buffer-steps/s",
        "reduced",
        r_rate >= TARGETS["reduced"],
        f"run --reduce's pipeline {red['wall_s']:.2f} s (statistics and metrics beside the "
        f"simulation; median of {1 if quick else REPEATS}); the same replicates streamed "
        f"alone {red['sim_s']:.2f} s",
    )
    sweep_reps = 4_000 if quick else 100_000
    ones, manys = _sweep_against_run(sweep_reps, rounds)
    one, many = statistics.median(ones), statistics.median(manys)
    ratio, each = _paired(ones, manys)
    row(
        f"sweep 4 points x {sweep_reps // 4} vs one run of {sweep_reps} (reduced)",
        ratio,
        "x",
        "sweep_ratio",
        ratio >= TARGETS["sweep_ratio"],
        f"median of {rounds} alternating rounds' ratios (each round {each}); run --reduce "
        f"{one:.2f} s, sweep on {os.cpu_count()} workers {many:.2f} s (whole commands, medians)",
    )
    if not quick:
        # Not judged: the same comparison ten times larger, where the pool's start (a second
        # or two of imports and forking, which one run does not pay) weighs a tenth as much,
        # so that the figure shows the sweep's throughput once running.
        (one,), (many,) = _sweep_against_run(10 * sweep_reps, 1)
        rows.append(
            bench_row(
                f"sweep 4 points x {10 * sweep_reps // 4} vs one run of {10 * sweep_reps} "
                "(reduced)",
                one / many,
                "x",
                note=f"run --reduce {one:.2f} s, sweep {many:.2f} s (one round; not judged: "
                "the judged row's size with the start of the pool a tenth as heavy)",
            )
        )
    vr, vs = (4, 30) if quick else (800, 300)
    v1s, v2s, halves = [], [], []
    for _ in range(rounds):
        v1s.append(_vehicles(1, vr, vs)["wall_s"])
        v2s.append(_vehicles(2, vr, vs)["wall_s"])
        halves.append(_vehicle_halves(vr, vs))
    v1, v2, vh = statistics.median(v1s), statistics.median(v2s), statistics.median(halves)
    vratio, each = _paired(v1s, v2s)
    href, heach = _paired(v1s, halves)
    row(
        f"vehicle level R={vr}: 2 workers vs 1",
        vratio,
        "x",
        "vehicle_ratio",
        vratio >= TARGETS["vehicle_ratio"],
        f"median of {rounds} alternating rounds' ratios (each round {each}); 1 worker "
        f"{v1:.2f} s, 2 workers {v2:.2f} s (vehicles/case-2-3-floor, medians)",
    )
    # Not judged: what this machine gives two processes at once. On these shared 2-core
    # machines two independent processes each run 5-50% slower than one alone, so the
    # judged ratio stays below 2 by that much whatever the pool does. Not a bound on the
    # judged row either: the halves are fixed and the slower one counts, while the pool
    # balances its two workers (and pays for its start).
    rows.append(
        bench_row(
            f"vehicle level R={vr}: two independent halves at once vs 1 (reference)",
            href,
            "x",
            note=f"median of the same rounds' ratios (each round {heach}); two one-worker "
            f"processes of {vr // 2} replicates at the same time {vh:.2f} s (the slower one; "
            "median)",
        )
    )
    big = 5_000 if quick else 100_000
    with tempfile.TemporaryDirectory(prefix="swarmsim-bench-") as tmp:
        mem = _command(
            ["run", "paper/case-2-3", "-R", str(big), "--reduce", "-q", "--out", f"{tmp}/big"]
        )
    row(
        f"case-2-3 R={big} reduced, peak memory",
        mem["peak_rss_mib"],
        "MiB",
        "reduce_memory_mib",
        mem["peak_rss_mib"] < TARGETS["reduce_memory_mib"],
        f"wall {mem['wall_s']:.1f} s",
    )
    return rows
