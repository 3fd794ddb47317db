"""``swarmsim run``: simulate a scenario and write its results directory."""

from __future__ import annotations

import argparse
import os
import shutil
import sys
from pathlib import Path

from swarmsim import results_dir
from swarmsim.balance import MAX_RESOLVED, balance_problem, material_bound
from swarmsim.cli.common import (
    add_scenario_argument,
    check_output_directory,
    default_out,
    design_notes,
    load,
    progress_bar,
    staged_directory,
)
from swarmsim.errors import SwarmsimError
from swarmsim.io import write_json, write_parquet, write_text
from swarmsim.views import late_disturbances

# Imported where they are used, not here: swarmsim.memory (which loads the aggregate model's
# plan), swarmsim.cli.run_rerun and swarmsim.recording.inputs (pandas), half a second in all,
# which a vehicle-level run on several workers spends while its pool's forkserver starts
# (run).

__all__ = ["register", "run"]

MODELS = ("aggregate", "vehicle")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "run",
        description="Simulate SCENARIO and write trajectories.parquet, summary.json and more into --out.",
    )
    add_scenario_argument(p)
    p.add_argument(
        "--model",
        choices=MODELS,
        default="aggregate",
        help="aggregate model (default) or vehicle level",
    )
    p.add_argument(
        "--mode",
        choices=("aggregate", "physical"),
        help="vehicle level only: overrides [vehicles] mode",
    )
    p.add_argument(
        "--fleet",
        type=int,
        help="vehicle level only: number of vehicles (overrides [vehicles] fleet)",
    )
    p.add_argument(
        "--dispatch",
        choices=("fleet", "autonomous"),
        help="vehicle level, physical mode: overrides [vehicles] dispatch",
    )
    p.add_argument(
        "--replicates", "-R", type=int, default=1, help="independent replicates (default 1)"
    )
    p.add_argument("--seed", type=int, help="root seed (default: the scenario's seed)")
    p.add_argument("--steps", type=int, help="control steps T (default: the scenario's steps)")
    p.add_argument("--out", type=Path, help="results directory (default results/<scenario name>)")
    p.add_argument(
        "--detail",
        type=int,
        nargs="*",
        default=[0],
        help="replicates whose route signals (and vehicle positions) are kept (default 0)",
    )
    p.add_argument(
        "--workers",
        type=int,
        help="vehicle level: processes over replicates, 1 .. the CPUs available (default 1)",
    )
    p.add_argument(
        "--rerun",
        type=Path,
        metavar="FILE.rrd",
        help="also write a rerun recording of one replicate",
    )
    p.add_argument("--replicate", type=int, help="the replicate recorded with --rerun (default 0)")
    p.add_argument(
        "--samples-per-step",
        type=int,
        help="with --rerun: vehicle position samples per control step (default 4)",
    )
    p.add_argument("--spawn", action="store_true", help="with --rerun: open the rerun viewer")
    p.add_argument(
        "--reduce",
        action="store_true",
        help="write per-step statistics (stats.parquet) and per-replicate metrics instead of "
        "trajectories, in bounded memory (aggregate model)",
    )
    p.add_argument(
        "--quiet", "-q", action="store_true", help="no progress bar, no report on stdout"
    )
    p.set_defaults(func=run)


def _check(args: argparse.Namespace) -> None:
    if args.replicates < 1:
        raise SwarmsimError(f"--replicates = {args.replicates}: must be >= 1")
    if args.seed is not None and args.seed < 0:
        raise SwarmsimError(f"--seed = {args.seed}: must be an integer >= 0")
    if args.steps is not None and args.steps < 1:
        raise SwarmsimError(f"--steps = {args.steps}: must be >= 1")
    if args.model == "aggregate" and (args.mode or args.fleet is not None or args.dispatch):
        raise SwarmsimError("--mode, --fleet and --dispatch apply to --model vehicle only")
    _check_detail_and_workers(args)
    given = [
        name
        for name, value in (
            ("--replicate", args.replicate),
            ("--samples-per-step", args.samples_per_step),
            ("--spawn", args.spawn or None),
        )
        if value is not None
    ]
    if args.rerun is None and given:  # they would be ignored without a word
        raise SwarmsimError(f"{', '.join(given)}: apply with --rerun FILE.rrd only")
    args.replicate = 0 if args.replicate is None else args.replicate
    args.samples_per_step = 4 if args.samples_per_step is None else args.samples_per_step
    if args.rerun is not None and not 0 <= args.replicate < args.replicates:
        raise SwarmsimError(f"--replicate = {args.replicate}: must be in 0..{args.replicates - 1}")
    from swarmsim.recording.inputs import check_rrd_target, check_samples_per_step

    check_samples_per_step(args.samples_per_step, "swarmsim run")
    if args.rerun is not None:  # before the simulation, not after it
        check_rrd_target(args.rerun, "swarmsim run", "--rerun")


def _available_cpus() -> int:
    """CPUs this process may run on (its affinity mask where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def _check_detail_and_workers(args: argparse.Namespace) -> None:
    """--detail names replicates of this run; --workers is a process count the machine has
    (more processes than CPUs only slows the run down and multiplies its memory)."""
    for k in args.detail:
        if not 0 <= k < args.replicates:
            raise SwarmsimError(
                f"--detail {k}: not a replicate of this run; allowed are 0..{args.replicates - 1} "
                f"(--replicates {args.replicates})"
            )
    if args.workers is None:
        args.workers = 1
        return
    if args.model == "aggregate":
        raise SwarmsimError(
            f"--workers {args.workers}: applies to --model vehicle only (the aggregate model "
            "runs on every core by itself)"
        )
    cpus = _available_cpus()
    if not 1 <= args.workers <= cpus:
        raise SwarmsimError(
            f"--workers {args.workers}: allowed are 1..{cpus} (the CPUs this process may use)"
        )


def _check_against_scenario(args: argparse.Namespace, scenario) -> None:
    """The options that must agree with the scenario.

    --fleet is for the physical mode only (the aggregate mode sizes its own fleet and would
    ignore it). A --steps shorter than a disturbance step is allowed (every shipped scenario
    has a disturbance at step 100-200, and a short look at one is common) but said on
    stderr (unless --quiet) and in summary.json, since the run never applies that disturbance.
    """
    steps = scenario.steps if args.steps is None else args.steps
    late = late_disturbances(scenario, steps)
    if late and not args.quiet:  # with --quiet it is in summary.json only
        first = scenario.disturbances[late[0] - 1]
        more = f" (and {len(late) - 1} later one(s))" if len(late) > 1 else ""
        print(
            f"swarmsim: note: --steps {steps} ends before disturbances[{late[0]}].step = "
            f"{first.step} of {scenario.source}{more}: not applied in this run; "
            f"--steps >= {max(scenario.disturbances[k - 1].step for k in late)} applies it",
            file=sys.stderr,
        )
    if args.model == "vehicle" and args.fleet is not None:
        mode = args.mode or scenario.vehicles.get("mode", "aggregate")
        if mode == "aggregate":
            raise SwarmsimError(
                f"--fleet {args.fleet}: applies to the physical mode only; the aggregate mode "
                "sizes its own fleet (one vehicle per step of each route's trip); add "
                "--mode physical"
            )


def _check_memory(args: argparse.Namespace, scenario, steps: int) -> None:
    """SwarmsimError before the work when the run's peak memory (swarmsim.memory: levels and
    everything else that grows with the run) would not fit in MEMORY_SHARE of the machine.
    The vehicle level counts its levels, transit and mass-balance arrays only (its vehicles
    and events are bounded by MAX_FLEET, see swarmsim.vehicles.config)."""
    from swarmsim.memory import MEMORY_SHARE, machine_memory, run_memory

    have = machine_memory()
    if have is None:  # not POSIX: no check
        return
    detailed = len(set(args.detail) | ({args.replicate} if args.rerun else set()))
    parts = run_memory(scenario, args.replicates, steps, detailed)
    if args.model == "vehicle":
        keep = ("process", "levels", "in transit", "mass balance", "writing")
        parts = {k: v for k, v in parts.items() if k in keep}
        parts["total"] = sum(parts.values())
    if parts["total"] > MEMORY_SHARE * have:
        big = sorted((v, k) for k, v in parts.items() if k != "total")[::-1][:3]
        shown = ", ".join(f"{k} {v / 2**30:.1f}" for v, k in big)
        raise SwarmsimError(
            f"--replicates = {args.replicates} x --steps = {steps} of {scenario.source}: the run "
            f"would need about {parts['total'] / 2**30:.1f} GiB ({shown} GiB), more than "
            f"{MEMORY_SHARE:.0%} of this machine's {have / 2**30:.1f} GiB; run fewer replicates "
            "or steps (or several runs with other seeds)"
        )


def simulate(args: argparse.Namespace, scenario, update):
    """Run the chosen model through the flat API (:func:`swarmsim.api.simulate`, so that
    a notebook and this command give the same numbers); returns its result object."""
    from swarmsim.api import simulate

    detail = sorted(set(args.detail) | ({args.replicate} if args.rerun else set()))
    vehicle = args.model == "vehicle"
    return simulate(
        scenario,
        args.replicates,
        args.seed,
        args.steps,
        model=args.model,
        mode=args.mode,
        fleet=args.fleet,
        dispatch=args.dispatch,
        detail=detail,
        workers=args.workers if vehicle else None,
        progress=update,
    )


def run(args: argparse.Namespace) -> int:
    if args.model == "vehicle" and (args.workers or 1) > 1:
        from swarmsim.processes import VEHICLE_PRELOAD, forkserver_started

        # the pool's forkserver, started first thing: its imports (0.3-0.5 s) run beside
        # this command's own (pandas, the scenario's), not after them; a check that fails
        # stops it
        with forkserver_started(VEHICLE_PRELOAD):
            return _checked_run(args)
    return _checked_run(args)


def _checked_run(args: argparse.Namespace) -> int:
    _check(args)
    scenario = load(args.scenario)
    _check_against_scenario(args, scenario)
    out = default_out(args.out, "run", scenario.name)
    check_output_directory(out)  # before the simulation, not after it
    if args.rerun is not None:
        from swarmsim.cli.run_rerun import check_rrd_beside_results

        check_rrd_beside_results(args.rerun, out)
        results_dir.check_file_target(args.rerun, "--rerun")  # another directory's files
        results_dir.will_write(out, args.rerun)  # a recording inside --out is swarmsim's
    if getattr(args, "reduce", False):  # streams: no (R, T+1, 2N) levels in memory
        if args.rerun is not None:
            raise SwarmsimError("--reduce writes no trajectories to record: drop --rerun")
        from swarmsim.cli.run_reduce import run_reduced

        return run_reduced(args, scenario, out)
    steps = scenario.steps if args.steps is None else args.steps
    _check_memory(args, scenario, steps)
    bound = material_bound(scenario, steps)
    if bound > MAX_RESOLVED:  # knowable now: refused before the work, not after it
        raise SwarmsimError(
            f"{scenario.source}: over {steps} steps the levels, flows and disturbances may reach "
            f"{bound:.3g} units, beyond 2^53 = {MAX_RESOLVED:.3g} where float64 no longer "
            "resolves one dispatched unit; scale them down or run fewer steps"
        )
    return _run(args, scenario, out)


def _run(args: argparse.Namespace, scenario, out: Path) -> int:
    steps = scenario.steps if args.steps is None else args.steps
    with progress_bar(
        args.replicates * steps, f"{scenario.name} ({args.model})", args.quiet
    ) as update:
        result = simulate(args, scenario, update)
    _check_balance(result, scenario)
    summary = result.summary()  # summary.json is what result.summary() gives a notebook
    # The aggregate model's trajectories are written block by block: as one tidy frame
    # they would take about three times the memory of the levels.
    tables = getattr(result, "batched_tables", result.tables)()
    with staged_directory(out) as stage:
        for name, frame in tables.items():
            write_parquet(frame, stage / f"{name}.parquet")
        if scenario.path is not None:
            shutil.copyfile(scenario.path, stage / "scenario.toml")
        else:
            write_text(
                f"# scenario {scenario.name} from {scenario.source}\n", stage / "scenario.toml"
            )
        write_json(summary, stage / "summary.json")
    rrd = None  # recorded once the results are in place: if it fails, they are complete
    if args.rerun is not None:
        from swarmsim.cli.run_rerun import record_replicate

        rrd = record_replicate(args, out, result, scenario, summary, tables)
    if not args.quiet:
        files = [f"{name}.parquet" for name in tables] + ["summary.json", "scenario.toml"]
        print(_report(summary, out, design_notes(scenario, summary["design"]), files))
        if rrd is not None:
            print(
                f"  rerun recording of replicate {args.replicate}: {rrd} "
                f"({rrd.stat().st_size / 1e6:.2f} MB); open it with: rerun {rrd}"
            )
    return 0


def _check_balance(result, scenario) -> None:
    """SwarmsimError (nothing written) when the run is not numerically sound: levels that
    overflowed, or a mass balance broken beyond rounding (swarmsim.balance)."""
    error = (
        result.mass_balance_error()
        if hasattr(result, "mass_balance_error")
        else result.ledger_error()
    )
    problem = balance_problem(result.levels, result.in_transit, error)
    if problem is not None:
        raise SwarmsimError(f"{scenario.source}: {problem}; no results were written")


def _margin_text(d: dict) -> str:
    """The margin of (47) and the verdict; 'on the boundary of (47)' when the margin is 0 to
    rounding (delta = "min"), not 'margin +0.0000 (stable)'."""
    if d.get("on_boundary"):
        return "margin 0 to rounding: on the boundary of (47) (stable, nothing to spare)"
    return f"margin {d['margin']:+.4f} ({d['verdict']})"


def _report(summary: dict, out: Path, notes: list[str], files: list[str]) -> str:
    d = summary["design"]
    gm = d["gamma_m"]
    lines = [
        f"{summary['scenario']}: {summary['model']} model, {summary['replicates']} replicate(s) x {summary['steps']} steps, seed {summary['seed']}, {summary['wall_s']:.2f} s",
        f"  design {d['law']}: gamma_m {min(gm):.4f}..{max(gm):.4f}, delta {min(d['delta']):.4f}, delta_min {d['delta_min']:.4f}, {_margin_text(d)}",
        *(f"  note: {n}" for n in notes),
        f"  results in {out}/ ({', '.join(files)})",
    ]
    return "\n".join(lines)
