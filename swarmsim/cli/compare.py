"""``swarmsim compare``: vehicle level against the aggregate model (analysis.compare).

Writes into ``--out``: ``compare.json`` (verdict, largest standardized mean difference, KS
summary, both ensembles' metrics), ``ks.csv``, ``bands.parquet`` (per-buffer mean and 5-95% band
over time of both models), ``compare.png``; in physical mode also ``sweep.csv`` and ``sweep.png``
(how far the floor departs as fleet size, capacity, transit variability and breakdowns vary).
"""

from __future__ import annotations

import argparse
import sys

from swarmsim import io as sio
from swarmsim.cli.common import (
    add_scenario_argument,
    check_output_directory,
    load,
    staged_directory,
)
from swarmsim.errors import SwarmsimError

__all__ = ["register", "run"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "compare",
        help="compare the vehicle level with the aggregate model (and sweep a physical floor)",
        description=(
            "Run ensembles of the vehicle level and of the aggregate model, compare them per buffer "
            "over time (largest standardized mean difference, two-sample KS at chosen steps) and give a "
            "verdict. In physical mode, also tabulate how far the floor departs as fleet size, buffer "
            "capacity, transit variability and breakdowns vary."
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
        help="sweep: the aggregate model predicts the floor when the mean |difference| of the "
        "ensemble-mean levels stays at or below this (units of material; default 0.5)",
    )
    p.add_argument(
        "--out",
        default="compare-results",
        metavar="DIR",
        help="output directory (default compare-results)",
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
    from swarmsim.analysis.compare import compare_models
    from swarmsim.analysis.sweep import PREDICT_TOL, answer, physical_sweep, sweep_figure
    from swarmsim.vehicles import VehicleConfig

    check_output_directory(args.out)  # before the long computation, not after it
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
    if max(ks_steps) > scenario.steps:
        raise SwarmsimError(
            f"--ks-steps = {args.ks_steps!r}: step {max(ks_steps)} is beyond the run "
            f"({scenario.name} has steps 0..{scenario.steps})"
        )
    cfg = VehicleConfig.from_table(
        scenario.vehicles, source=scenario.source, factory=scenario.factory
    )
    mode = args.mode or cfg.mode
    cmp = compare_models(scenario, args.replicates, args.seed, mode=mode, ks_steps=ks_steps)
    sweep = None
    if mode == "physical" and not args.no_sweep:
        sweep = physical_sweep(
            scenario,
            args.sweep_replicates,
            args.seed,
            progress=lambda s: print(f"swarmsim compare: sweep {s}", file=sys.stderr),
            tol=tol,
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
    print(f"{scenario.name}: vehicle level ({mode}) vs aggregate model: {cmp.verdict}")
    print(f"  {cmp.reason}")
    if sweep is not None:
        print(
            f"\nWhere does the aggregate model stop predicting the floor? (predicts: mean "
            f"|difference| of the ensemble-mean levels <= {tol:g} units of material, averaged "
            f"over steps and buffers; {args.sweep_replicates} replicates per row)"
        )
        cols = [
            "factor",
            "value",
            "predicts",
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
