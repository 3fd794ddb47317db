"""``swarmsim compare``: vehicle level against the aggregate model (analysis.compare).

One criterion gives the verdict: the aggregate model *predicts* the vehicle level when the
ensemble-mean levels differ by at most ``--tolerance`` units on average over steps and buffers,
else it *departs*; whether a difference is statistically detectable is said beside it.

Writes into ``--out`` in every mode: ``compare.json`` (verdict, tolerance, mean and largest
difference, detectability: largest standardized mean difference and KS summary, both ensembles'
metrics), ``ks.csv``, ``bands.parquet`` (per-buffer mean and 5-95% band over time of both models),
``compare.png``. In physical mode, unless ``--no-sweep``, also ``sweep.csv`` and ``sweep.png``:
how far the floor departs as fleet size, capacity, transit variability and breakdowns vary; the
sweep's baseline row is the headline comparison itself.
"""

from __future__ import annotations

import argparse
import sys

from swarmsim import io as sio
from swarmsim.cli.common import (
    add_scenario_argument,
    check_output_directory,
    default_out,
    load,
    staged_directory,
)
from swarmsim.errors import SwarmsimError

__all__ = ["register", "run"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "compare",
        description=(
            "Run ensembles of the vehicle level and of the aggregate model and say whether the "
            "aggregate model predicts the vehicle level (its ensemble-mean levels within --tolerance "
            "units on average) and whether any difference is detectable (largest standardized mean "
            "difference, two-sample KS at chosen steps). Writes compare.json, ks.csv, bands.parquet "
            "and compare.png; in physical mode also sweep.csv and sweep.png (how far the floor "
            "departs as fleet size, buffer capacity, transit variability and breakdowns vary; its "
            "baseline row is the headline comparison)."
        ),
    )
    add_scenario_argument(p)
    p.add_argument(
        "--replicates",
        "-R",
        type=int,
        default=400,
        metavar="R",
        help="replicates per model (default 400)",
    )
    p.add_argument("--seed", type=int, default=None, help="root seed (default: the scenario's)")
    p.add_argument(
        "--mode",
        choices=("aggregate", "physical"),
        default=None,
        help="vehicle mode (default: the scenario's)",
    )
    p.add_argument(
        "--ks-steps",
        default="50,150,300",
        metavar="T1,T2,...",
        help="steps of the KS tests (default 50,150,300)",
    )
    p.add_argument(
        "--sweep-replicates",
        type=int,
        default=100,
        metavar="R",
        help="replicates per sweep variant (default 100)",
    )
    p.add_argument("--no-sweep", action="store_true", help="skip the physical-mode sweep")
    p.add_argument(
        "--tolerance",
        type=float,
        default=None,
        metavar="UNITS",
        help="the aggregate model predicts the vehicle level when the mean |difference| of the "
        "ensemble-mean levels stays at or below this (units of material; default 0.5); the "
        "verdict and every sweep row use it",
    )
    p.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="output directory (default results/compare-<scenario name>)",
    )
    p.set_defaults(func=run)


def _steps(text: str) -> list[int]:
    try:
        steps = [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        steps = []
    if not steps or min(steps) < 0:
        raise SwarmsimError(
            f"--ks-steps = {text!r}: give comma-separated steps >= 0, e.g. 50,150,300"
        )
    return steps


def run(args: argparse.Namespace) -> int:
    # Only the CLI imports the analysis layer.
    from swarmsim.analysis.compare import PREDICT_TOL, compare_models
    from swarmsim.analysis.sweep import answer, physical_sweep, sweep_figure
    from swarmsim.vehicles import VehicleConfig

    tol = PREDICT_TOL if args.tolerance is None else args.tolerance
    if not tol > 0:
        raise SwarmsimError(f"--tolerance = {args.tolerance}: must be > 0 units of material")
    if args.replicates < 2 or args.sweep_replicates < 2:
        raise SwarmsimError(
            f"--replicates = {args.replicates}, --sweep-replicates = {args.sweep_replicates}: "
            "both must be >= 2 (two-sample tests need two)"
        )
    ks_steps = _steps(args.ks_steps)
    scenario = load(args.scenario)
    args.out = default_out(args.out, "compare", scenario.name)
    check_output_directory(args.out)  # before the long computation, not after it
    if max(ks_steps) > scenario.steps:
        raise SwarmsimError(
            f"--ks-steps = {args.ks_steps!r}: step {max(ks_steps)} is beyond the run "
            f"({scenario.name} has steps 0..{scenario.steps})"
        )
    cfg = VehicleConfig.from_table(
        scenario.vehicles, source=scenario.source, factory=scenario.factory
    )
    mode = args.mode or cfg.mode
    cmp = compare_models(
        scenario, args.replicates, args.seed, mode=mode, ks_steps=ks_steps, tol=tol
    )
    sweep = None
    if mode == "physical" and not args.no_sweep:
        sweep = physical_sweep(
            scenario,
            args.sweep_replicates,
            args.seed,
            progress=None
            if args.quiet
            else lambda s: print(f"swarmsim compare: sweep {s}", file=sys.stderr),
            tol=tol,
            baseline=cmp,  # the headline comparison is the baseline row: one verdict
        )
    with staged_directory(args.out) as stage:
        sio.write_json(cmp.to_dict(), stage / "compare.json")
        sio.write_text(cmp.ks.to_csv(index=False), stage / "ks.csv")
        sio.write_parquet(cmp.bands, stage / "bands.parquet")
        sio.write_bytes(cmp.figure(), stage / "compare.png")
        if sweep is not None:
            sio.write_text(sweep.to_csv(index=False), stage / "sweep.csv")
            sio.write_bytes(
                sweep_figure(sweep, f"{scenario.name}: physical floor vs aggregate model", tol),
                stage / "sweep.png",
            )
    print(f"{scenario.name}: vehicle level ({mode}) vs aggregate model: {cmp.sentence()}")
    print(f"  {cmp.reason}")
    if sweep is not None:
        print(
            f"\nWhere does the aggregate model stop predicting the floor? (predicts: mean "
            f"|difference| of the ensemble-mean levels <= {tol:g} units of material, averaged "
            f"over steps and buffers; {args.sweep_replicates} replicates per row, the baseline "
            f"is the comparison above with {args.replicates})"
        )
        cols = [
            "factor",
            "value",
            "predicts",
            "replicates",
            "mean_abs_mean_difference",
            "max_abs_mean_difference",
            "fleet",
            "lost_dispatches_per_replicate",
            "service_ratio",
            "utilisation",
        ]
        head = {
            "mean_abs_mean_difference": "mean|diff|",
            "max_abs_mean_difference": "max|diff|",
            "lost_dispatches_per_replicate": "lost/rep",
            "service_ratio": "served",
        }
        print(
            sweep[cols]
            .rename(columns=head)
            .to_string(index=False, na_rep="-", float_format=lambda v: f"{v:.3g}")
        )
        for line in answer(sweep, tol):
            print(f"  {line}")
    print(f"wrote {args.out}/")
    return 0
