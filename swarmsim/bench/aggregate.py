"""Benchmarks of the aggregate model (``swarmsim bench --suite aggregate``).

Each case runs in a fresh subprocess so that its peak resident memory (``VmHWM``, see
:func:`swarmsim.memory.peak_resident_bytes`) is its own. Throughput is reported in
buffer-steps per second, ``R * 2N * T / wall``, twice: for the draw-and-step loop (the
compiled backend's batches of replicates on their threads, after the design and the hashing
of the replicates' seeds; each batch's generators and the draws of its uniforms are part of
the loop since they are made batch by batch beside the steps), and end to end (design,
seeding R replicate streams from their own ``SeedSequence`` children, allocation and first
touch of the output, drawing, stepping). The NumPy reference
backend runs beside the compiled one so the ratio is measured on the same machine at the
same time.

Each figure is the median of :data:`REPEATS` calls in one process, each call allocating its
own output, after one call of the same size. The first call of a fresh process is reported
beside it (``cold``), not judged: on a virtual machine, memory the guest has never touched is
backed by the host on first touch, and that cost (measured on the 2-core machines here:
0.04 s to 0.7 s for the 289 MB output of case 2-2 at R = 10^4, 0.04-0.05 s every time once
the guest's memory had been touched) depends on the machine's history, not on swarmsim.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time

from swarmsim.bench import bench_row

__all__ = ["CASES", "run_benchmarks"]

#: name -> (scenario, replicates, steps, size override for a cycle, targets)
CASES = {
    "case-2-2 R=10000": ("paper/case-2-2", 10_000, None, None),
    "case-2-3 R=10000": ("paper/case-2-3", 10_000, None, None),
    "cycle N=10000 R=10 T=300": ("cycle-10000", 10, 300, 10_000),
    "cycle N=1000 R=10 T=300": ("cycle-1000", 10, 300, 1000),  # --quick only
}
FULL = ("case-2-2 R=10000", "case-2-3 R=10000", "cycle N=10000 R=10 T=300")
TARGETS = {
    "case-2-2 R=10000": 1e8,
    "case-2-3 R=10000": 5e7,
}
#: Issue 10 item 8: end to end with full trajectories, case 2-2, R = 10^4.
END_TO_END_TARGETS = {"case-2-2 R=10000": 1e8}
CYCLE_TARGET_S = 5.0
MEMORY_TARGET_MB = 1024.0
#: Timed calls per case (the median is reported), after one untimed call of the same size.
REPEATS = 5


def _cycle_scenario(n: int):
    from swarmsim.scenario import parse_scenario

    table = {
        "name": f"cycle-{n}",
        "steps": 300,
        "seed": 1,
        "factory": {
            "topology": "cycle",
            "size": n,
            "production_gain": 0.1,
            "input_levels": [float((7 * i) % 40) for i in range(n)],
            "output_levels": [float((11 * i) % 40) for i in range(n)],
        },
        "control": {"law": "procedure1", "normalizer": "arctan", "gain": 0.3, "delta": "min"},
        "transport": {"delay": 0},
    }
    return parse_scenario(table, source=f"<bench cycle-{n}>")


def measure_call(scenario, reps: int, steps, backend: str, repeats: int = REPEATS) -> dict:
    """Time ``simulate_aggregate(scenario, reps, steps=steps, backend=backend, detail=())``
    in this process: the first call (cold: it also loads the compiled kernel from numba's
    cache and touches memory the process never had), then the median of ``repeats`` calls.
    ``loop_s`` is the draw-and-step loop's own time (:attr:`AggregateResult.wall_s`)."""
    import statistics

    from swarmsim.aggregate import simulate_aggregate

    def once() -> tuple[float, object]:
        t0 = time.perf_counter()
        res = simulate_aggregate(scenario, replicates=reps, steps=steps, backend=backend, detail=())
        return time.perf_counter() - t0, res

    cold, res = once()
    balance = float(abs(res.mass_balance_error()).max())
    steps_run = res.steps
    del res
    walls, loops = [], []
    for _ in range(repeats):
        wall, res = once()
        walls.append(wall)
        loops.append(res.wall_s)
        del res
    return {
        "wall_s": statistics.median(walls),
        "loop_s": statistics.median(loops),
        "cold_s": cold,
        "wall_range_s": (min(walls), max(walls)),
        "buffer_steps": reps * scenario.factory.n_buffers * steps_run,
        "mass_balance": balance,
    }


def _measure(name: str, backend: str) -> dict:
    """Run one case in this process and return its figures (called in a subprocess)."""
    from swarmsim.memory import peak_resident_bytes
    from swarmsim.scenario import load_scenario, resolve_scenario

    scen_name, reps, steps, size = CASES[name]
    sc = _cycle_scenario(size) if size else load_scenario(resolve_scenario(scen_name))
    out = measure_call(sc, reps, steps, backend)
    out["peak_rss_mb"] = peak_resident_bytes() / 2**20
    return out


def _in_subprocess(name: str, backend: str) -> dict:
    code = (
        "import json,sys; from swarmsim.bench.aggregate import _measure; "
        f"print(json.dumps(_measure({name!r}, {backend!r})))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    if out.returncode != 0:
        raise RuntimeError(f"benchmark {name} ({backend}) failed:\n{out.stderr}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def run_benchmarks(quick: bool = False) -> list[dict]:
    """Run the cases (``quick``: only the small cycle case at N = 1000) and return the rows."""
    rows: list[dict] = []
    names = ["cycle N=1000 R=10 T=300"] if quick else list(FULL)
    for name in names:
        comp = _in_subprocess(name, "compiled")
        ref = _in_subprocess(name, "numpy") if not name.startswith("cycle") else None
        loop_rate = comp["buffer_steps"] / comp["loop_s"]
        e2e_rate = comp["buffer_steps"] / comp["wall_s"]
        target = TARGETS.get(name)
        if target is not None:
            rows.append(
                bench_row(
                    f"{name} draw-and-step loop",
                    loop_rate,
                    "buffer-steps/s",
                    target,
                    loop_rate >= target,
                    f"loop {comp['loop_s']:.3f} s",
                )
            )
            e2e_target = END_TO_END_TARGETS.get(name)
            ref_e2e = (
                f"; NumPy reference {ref['buffer_steps'] / ref['wall_s']:.3g} end to end "
                f"({e2e_rate / (ref['buffer_steps'] / ref['wall_s']):.1f}x)"
                if ref is not None
                else ""
            )
            rows.append(
                bench_row(
                    f"{name} end to end",
                    e2e_rate,
                    "buffer-steps/s",
                    e2e_target,
                    None if e2e_target is None or quick else e2e_rate >= e2e_target,
                    f"wall {comp['wall_s']:.3f} s (median of {REPEATS}, "
                    f"{comp['wall_range_s'][0]:.3f}-{comp['wall_range_s'][1]:.3f}) "
                    f"of which outside the loop {comp['wall_s'] - comp['loop_s']:.3f} s; "
                    f"cold first call {comp['cold_s']:.3f} s{ref_e2e}",
                )
            )
        else:
            ok = comp["wall_s"] < CYCLE_TARGET_S if not quick else None
            rows.append(
                bench_row(
                    f"{name} wall",
                    comp["wall_s"],
                    "s",
                    f"< {CYCLE_TARGET_S}",
                    ok,
                    f"{e2e_rate:.3g} buffer-steps/s",
                )
            )
        ok_mem = (
            comp["peak_rss_mb"] < MEMORY_TARGET_MB
            if name.startswith("cycle") and not quick
            else None
        )
        rows.append(
            bench_row(
                f"{name} peak RSS",
                comp["peak_rss_mb"],
                "MiB",
                f"< {MEMORY_TARGET_MB:.0f}" if name.startswith("cycle") else None,
                ok_mem,
                f"mass balance {comp['mass_balance']:.1e}",
            )
        )
        if ref is not None:
            ref_rate = ref["buffer_steps"] / ref["loop_s"]
            rows.append(
                bench_row(
                    f"{name} NumPy reference",
                    ref_rate,
                    "buffer-steps/s",
                    None,
                    None,
                    f"compiled/reference = {loop_rate / ref_rate:.1f}x (loop)",
                )
            )
    return rows
