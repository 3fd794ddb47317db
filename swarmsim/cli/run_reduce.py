"""``swarmsim run --reduce``: per-step statistics over replicates instead of trajectories.

The replicates are streamed in chunks of :data:`REDUCE_CHUNK`
(:func:`swarmsim.reduction.stream_reduce`): each batch of 64 replicates of the step loop is
reduced on the thread that stepped it (mean and M2 into the batch's slot, values into the
thread's quantile sketch, per-replicate metrics into the batch's rows) and dropped, so no
chunk of trajectories is ever held: memory holds the sketches, the chunk's per-block slots
and the merge tree, whatever the number of replicates. The results directory holds
``stats.parquet`` (step, pp, buffer, mean, std, q05, q50, q95), ``metrics.parquet`` (one row
per replicate), ``summary.json`` and ``scenario.toml``.
"""

from __future__ import annotations

import argparse
import shutil
import time
from pathlib import Path

import pandas as pd

from swarmsim.cli.common import design_notes, progress_bar, staged_directory
from swarmsim.errors import SwarmsimError
from swarmsim.io import write_json, write_parquet, write_text

__all__ = ["REDUCE_CHUNK", "reduce_replicates", "run_reduced"]

#: Replicates streamed per call of the step loop (their per-block means and M2, 58 kB per
#: block of 64 for the paper's cycle, are held until the chunk ends: 15 MB per chunk). A
#: multiple of the reduction's block (64 replicates), so the merged statistics are those of
#: any other such chunking, bit for bit; fixed (not chosen from the machine) so that they
#: depend only on seed and replicates. Large enough that 10^4 replicates are one call: each
#: call costs a few milliseconds that no thread shares (the plan, the sketches' fold and
#: merge, the metrics table) and ends with one thread idle while the other ends its batch.
REDUCE_CHUNK = 16384


def reduce_replicates(scenario, replicates: int, seed: int, steps: int, progress=None):
    """``(stats, per-replicate metrics, design)`` of replicates ``0 .. replicates-1``,
    simulated and reduced chunk by chunk (``swarmsim run --reduce`` without the files)."""
    from swarmsim.reduction import StatsAccumulator, stream_reduce

    acc = StatsAccumulator()
    metrics = []
    design = None
    for k, first in enumerate(range(0, replicates, REDUCE_CHUNK)):
        count = min(REDUCE_CHUNK, replicates - first)
        # the design of the first chunk for the others (its check is the same each time)
        stats, per, design = stream_reduce(
            scenario, first, count, seed, steps, progress, design=design
        )
        acc.add(k, stats)
        metrics.append(per)
    return acc.result(), pd.concat(metrics, ignore_index=True), design


def run_reduced(args: argparse.Namespace, scenario, out: Path) -> int:
    """Simulate ``args.replicates`` replicates chunk by chunk and write the reduced results."""
    from swarmsim.reduction import RELATIVE_ERROR, stats_frame

    if args.model != "aggregate":
        raise SwarmsimError("--reduce applies to --model aggregate only")
    steps = scenario.steps if args.steps is None else args.steps
    seed = scenario.seed if args.seed is None else args.seed
    t0 = time.perf_counter()
    with progress_bar(args.replicates * steps, f"{scenario.name} (reduced)", args.quiet) as update:
        stats, per, design = reduce_replicates(scenario, args.replicates, seed, steps, update)
    wall = time.perf_counter() - t0
    summary = {
        "scenario": scenario.name,
        "source": scenario.source,
        "model": "aggregate",
        "replicates": args.replicates,
        "seed": seed,
        "steps": steps,
        "wall_s": wall,
        "reduced": True,
        "design": design.to_dict(),
        "mass_balance_max_error": float(per["mass_balance_error"].max()),
        "quantile_error": stats.error_statement(),
    }
    with staged_directory(out) as stage:
        write_parquet(stats_frame(stats), stage / "stats.parquet")
        write_parquet(per, stage / "metrics.parquet")
        if scenario.path is not None:
            shutil.copyfile(scenario.path, stage / "scenario.toml")
        else:
            write_text(
                f"# scenario {scenario.name} from {scenario.source}\n", stage / "scenario.toml"
            )
        write_json(summary, stage / "summary.json")
    if not args.quiet:
        d = summary["design"]
        print(
            f"{scenario.name}: aggregate model, {args.replicates} replicate(s) x {steps} steps "
            f"reduced, seed {seed}, {wall:.2f} s\n"
            f"  design {d['law']}: margin {d['margin']:+.4f} ({d['verdict']})\n"
            + "".join(f"  note: {n}\n" for n in design_notes(scenario, d))
            + f"  quantiles q05/q50/q95 within {RELATIVE_ERROR:.2%} of the values they lie "
            "between; mean and std exact\n"
            f"  results in {out}/ (stats.parquet, metrics.parquet, summary.json, scenario.toml)"
        )
    return 0
