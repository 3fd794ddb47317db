"""``swarmsim study autonomous-dispatch``: autonomous vehicles against the fleet policy.

The physical floor under its two dispatch rules (docs/vehicles.md): ``fleet`` (the routes
draw, a central policy repositions idle vehicles) and ``autonomous`` (each idle vehicle
decides from the broadcast guidance of the routes at its PP). Each case runs R replicates
under both, with the same seeds (the same replicate streams; the runs part as soon as the
rules differ), and every figure is a per-replicate quantity reported as its mean with a 95 %
t interval, and the difference autonomous - fleet with its Welch interval:

* ``lost``: calls lost per replicate (no vehicle at the pick-up PP, or the buffer empty);
  ``lost_share``: lost / calls (the calls are the actuator's draws, served or not);
* ``empty_trips``: empty trips per replicate (repositioning under the fleet policy, vehicles
  moving on under autonomous dispatch);
* ``utilisation``: share of the fleet's time spent loaded, empty or blocked;
* ``fluctuation``: each buffer's temporal standard deviation over the last 50 steps, averaged
  over the buffers (``swarmsim.analysis.metrics.fluctuation``);
* ``spread``: the population standard deviation of the 2N levels, averaged over the same
  window (``metrics.spread``).

Cases: the paper's cases 1, 2-3 and 3-3 on a physical floor with the automatic fleet (one
vehicle per route and step of transit) and a short fleet of 12, case 2-3 with the swarm
actuator (K = 4, its derived dead zone), the floor scenario ``vehicles/case-2-3-floor``
(capacities, breakdowns) and the 200-PP random factory of ``swarmsim bench`` (5,000
vehicles, consensus law, layout transits).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from swarmsim.analysis import metrics as mt
from swarmsim.analysis.stats import mean_ci
from swarmsim.analysis.studies.output import write_outputs
from swarmsim.bench.vehicles import large_scenario
from swarmsim.scenario import load_scenario
from swarmsim.scenario.model import Scenario
from swarmsim.vehicles import simulate_vehicles
from swarmsim.vehicles.floor import KINDS, STATES

__all__ = [
    "DEFAULT_REPLICATES",
    "DISPATCH",
    "METRICS",
    "AutonomousStudy",
    "cases",
    "compare_rows",
    "replicate_rows",
    "report",
    "run",
    "write",
]

#: Replicates per case and dispatch rule by default (about two minutes on 2 cores).
DEFAULT_REPLICATES = 20
#: Replicates of the large factory (a few seconds each).
LARGE_REPLICATES = 5
DISPATCH = ("fleet", "autonomous")
#: Per-replicate figures, in the order of the tables and the figure's panels.
METRICS = ("lost", "lost_share", "empty_trips", "utilisation", "fluctuation", "spread")
LABELS = {
    "lost": "calls lost per replicate",
    "lost_share": "share of calls lost",
    "empty_trips": "empty trips per replicate",
    "utilisation": "fleet utilisation",
    "fluctuation": "stock fluctuation (last 50 steps)",
    "spread": "stock spread (last 50 steps)",
}
#: Steps at the end of a run over which fluctuation and spread are taken.
WINDOW_STEPS = 50
_BUSY = ("loaded", "virtual", "empty", "blocked")
_EMPTY = KINDS.index("empty")


@dataclass
class AutonomousStudy:
    """``replicates``: one row per case, dispatch rule and replicate; ``compare``: one row per
    case and metric (means, intervals, difference)."""

    replicates: pd.DataFrame
    compare: pd.DataFrame
    n_replicates: int
    seed: int


def _physical(sc: Scenario, dispatch: str) -> Scenario:
    """``sc`` on the physical floor under ``dispatch``; through ``with_overrides`` so that
    its raw table says the same (what a run's summary and any later override start from)."""
    if not sc.raw:
        # built field by field (the bench's large factory): there is no raw table to keep in step
        return dataclasses.replace(
            sc, vehicles={**sc.vehicles, "mode": "physical", "dispatch": dispatch}
        )
    return sc.with_overrides({"vehicles.mode": "physical", "vehicles.dispatch": dispatch})


def cases(large: bool = True) -> list[tuple[str, Scenario, int | None]]:
    """``(label, scenario, replicates or None for the study's R)`` of every case."""
    out: list[tuple[str, Scenario, int | None]] = []
    for name in ("paper/case-1", "paper/case-2-3", "paper/case-3-3"):
        sc = load_scenario(name)
        out.append((f"{name}, automatic fleet", sc, None))
        out.append((f"{name}, fleet 12", sc.with_overrides({"vehicles.fleet": 12}), None))
    swarm = load_scenario("paper/case-2-3").with_overrides(
        {"transport.actuator": {"model": "swarm", "vehicles": 4}}
    )
    out.append(("paper/case-2-3, K = 4, automatic fleet", swarm, None))
    out.append(("vehicles/case-2-3-floor", load_scenario("vehicles/case-2-3-floor"), None))
    if large:
        out.append(("200-PP factory, 5,000 vehicles", large_scenario(), LARGE_REPLICATES))
    return out


def replicate_rows(
    label: str, sc: Scenario, dispatch: str, replicates: int, seed: int
) -> pd.DataFrame:
    """The per-replicate figures (:data:`METRICS`) of one case under one dispatch rule."""
    res = simulate_vehicles(_physical(sc, dispatch), replicates=replicates, seed=seed, detail=())
    steps = res.steps
    window = (max(0, steps - WINDOW_STEPS), steps)
    fluct = mt.fluctuation(res.levels, window)
    spread = mt.spread(res.levels)[:, window[0] : window[1] + 1].mean(axis=1)
    rows = []
    for k, run in enumerate(res.runs):
        lost = run.counts["lost_empty"] + run.counts["lost_no_vehicle"]
        fired = run.counts["fired"]
        busy = sum(run.state_time[s] for s in _BUSY)
        assert set(run.state_time) == set(STATES)
        rows.append(
            {
                "case": label,
                "dispatch": dispatch,
                "replicate": run.replicate,
                "fleet": run.fleet,
                "calls": fired,
                "dispatched": run.counts["dispatched"],
                "lost": lost,
                "lost_no_vehicle": run.counts["lost_no_vehicle"],
                "lost_empty": run.counts["lost_empty"],
                "lost_share": lost / fired if fired else np.nan,
                "empty_trips": int(np.count_nonzero(run.trips["kind"] == _EMPTY)),
                "utilisation": busy / (run.fleet * steps),
                "fluctuation": float(fluct[k]),
                "spread": float(spread[k]),
                "ledger_error": float(np.abs(res.ledger_error()[k]).max()),
                "negative_stock": float(min(0.0, res.levels[k].min())),
            }
        )
    return pd.DataFrame(rows)


def compare_rows(reps: pd.DataFrame) -> pd.DataFrame:
    """Per case and metric: each rule's mean with its 95 % t interval, and the difference
    autonomous - fleet with its Welch 95 % interval."""
    rows = []
    for case, group in reps.groupby("case", sort=False):
        for metric in METRICS:
            a = group.loc[group["dispatch"] == "autonomous", metric].to_numpy(float)
            f = group.loc[group["dispatch"] == "fleet", metric].to_numpy(float)
            ea, ef = mean_ci(a), mean_ci(f)
            a, f = a[np.isfinite(a)], f[np.isfinite(f)]
            if a.size >= 2 and f.size >= 2 and (a.std() > 0 or f.std() > 0):
                ci = stats.ttest_ind(a, f, equal_var=False).confidence_interval(0.95)
                low, high = float(ci.low), float(ci.high)
            else:  # no spread in either sample: the difference is known exactly
                low = high = float(a.mean() - f.mean()) if a.size and f.size else np.nan
            rows.append(
                {
                    "case": case,
                    "metric": metric,
                    "fleet": ef.mean,
                    "fleet_low": ef.low,
                    "fleet_high": ef.high,
                    "autonomous": ea.mean,
                    "autonomous_low": ea.low,
                    "autonomous_high": ea.high,
                    "difference": ea.mean - ef.mean,
                    "difference_low": low,
                    "difference_high": high,
                    "replicates": int(min(ea.n, ef.n)),
                }
            )
    return pd.DataFrame(rows)


def run(
    replicates: int = DEFAULT_REPLICATES,
    seed: int = 0,
    *,
    large: bool = True,
    case_list: list[tuple[str, Scenario, int | None]] | None = None,
) -> AutonomousStudy:
    """Every case of :func:`cases` (or ``case_list``) under both dispatch rules."""
    parts = []
    for label, sc, own in case_list if case_list is not None else cases(large):
        r = replicates if own is None else min(own, replicates)
        for dispatch in DISPATCH:
            parts.append(replicate_rows(label, sc, dispatch, r, seed))
    reps = pd.concat(parts, ignore_index=True)
    return AutonomousStudy(reps, compare_rows(reps), replicates, seed)


# ------------------------------------------------------------------------------ output
def _fmt(v: float) -> str:
    if not np.isfinite(v):
        return "n/a"
    a = abs(v)
    if a >= 100:
        return f"{v:.0f}"
    if a >= 1:
        return f"{v:.3g}"
    return f"{v:.3g}"


def _ci(mean: float, low: float, high: float) -> str:
    return f"{_fmt(mean)} [{_fmt(low)}, {_fmt(high)}]"


def _verdict(row: pd.Series) -> str:
    """``higher``, ``lower`` or ``same`` (the difference's interval holds 0) for autonomous."""
    if not (np.isfinite(row["difference_low"]) and np.isfinite(row["difference_high"])):
        return "same"
    if row["difference_low"] > 0:
        return "higher"
    if row["difference_high"] < 0:
        return "lower"
    return "same"


def report(study: AutonomousStudy) -> str:
    """report.md: method, one table per metric, the findings in words (all from the run)."""
    cmp = study.compare.copy()
    cmp["verdict"] = cmp.apply(_verdict, axis=1)
    reps = study.replicates
    n_cases = cmp["case"].nunique()
    per_case = reps.groupby("case", sort=False)["replicate"].nunique()
    fewer = [f"{case}: {n}" for case, n in per_case.items() if n != study.n_replicates]
    lines = [
        "# Autonomous vehicles against the fleet policy",
        "",
        f"Physical floor, {n_cases} case{'s' if n_cases != 1 else ''}, both dispatch rules with "
        f"the same seeds (root seed {study.seed}), {study.n_replicates} replicates per case and "
        "rule" + (f" ({'; '.join(fewer)})" if fewer else "") + ". Each cell: mean [95 % t "
        "interval]; the difference autonomous - fleet with Welch's 95 % interval. Rules and "
        "cases: docs/vehicles.md and the module docstring of "
        "swarmsim.analysis.studies.autonomous_dispatch.",
        "",
        f"Every replicate kept its ledger to {reps['ledger_error'].max():.1e} units and its "
        f"stock at or above {reps['negative_stock'].min():g}.",
        "",
        "## Findings",
        "",
    ]
    for metric in METRICS:
        sub = cmp[cmp["metric"] == metric]
        counts = sub["verdict"].value_counts()
        hi, lo = int(counts.get("higher", 0)), int(counts.get("lower", 0))
        same = len(sub) - hi - lo
        lines.append(
            f"- {LABELS[metric]}: autonomous higher on {hi}, lower on {lo}, "
            f"indistinguishable on {same} of {len(sub)} cases."
        )
    lines += [""]
    for metric in METRICS:
        sub = cmp[cmp["metric"] == metric]
        lines += [
            f"## {LABELS[metric].capitalize()}",
            "",
            "| case | fleet | autonomous | autonomous - fleet |",
            "|---|---|---|---|",
        ]
        for _, row in sub.iterrows():
            lines.append(
                f"| {row['case']} | {_ci(row['fleet'], row['fleet_low'], row['fleet_high'])} "
                f"| {_ci(row['autonomous'], row['autonomous_low'], row['autonomous_high'])} "
                f"| {_ci(row['difference'], row['difference_low'], row['difference_high'])} |"
            )
        lines.append("")
    lines += [
        "## Limits",
        "",
        "- Both rules see the same guidance law and the same seeds; the runs diverge at the "
        "first decision that differs, so the replicates of the two rules are independent "
        "samples, compared by Welch's interval.",
        "- Lost calls are comparable because a call is the actuator's draw in both rules: "
        "a route's draw under the fleet policy, a seat's draw under autonomous dispatch "
        "(the same law with a vehicle per seat).",
        "- 300 steps: how the rules compare over longer runs (when the fleet policy's "
        "repositioning has settled) is not measured here.",
        "- A case without transport delay (the paper's case 1) has trips that take no time: "
        "its utilisation is 0 under both rules.",
        "",
    ]
    return "\n".join(lines)


def figure(study: AutonomousStudy):
    """One panel per metric: both rules' means with their 95 % intervals, per case."""
    import matplotlib.pyplot as plt

    cmp = study.compare
    case_names = list(dict.fromkeys(cmp["case"]))
    fig, axes = plt.subplots(2, 3, figsize=(15, 9), sharey=True)
    y = np.arange(len(case_names))
    for ax, metric in zip(axes.ravel(), METRICS, strict=True):
        sub = cmp[cmp["metric"] == metric].set_index("case").loc[case_names]
        for off, rule, colour in ((-0.15, "fleet", "tab:blue"), (0.15, "autonomous", "tab:red")):
            mean = sub[rule].to_numpy(float)
            err = np.vstack([mean - sub[f"{rule}_low"], sub[f"{rule}_high"] - mean])
            ax.errorbar(mean, y + off, xerr=np.nan_to_num(err), fmt="o", color=colour,
                        capsize=3, label=rule)  # fmt: skip
        ax.set_title(LABELS[metric])
        if metric in ("lost", "empty_trips"):  # counts from 0 to thousands: log beyond 10
            ax.set_xscale("symlog", linthresh=10.0)
        ax.grid(axis="x", alpha=0.3)
    axes[0, 0].set_yticks(y, case_names)
    axes[1, 0].set_yticks(y, case_names)
    axes[0, 0].invert_yaxis()
    axes[0, 0].legend(loc="lower right")
    fig.suptitle(
        f"Autonomous vehicles vs the fleet policy: means and 95 % intervals "
        f"({study.n_replicates} replicates per case and rule)"
    )
    fig.tight_layout()
    return fig


def write(study: AutonomousStudy, out: Path) -> list[Path]:
    """Write replicates.csv, compare.csv, dispatch.png and report.md into ``out``."""
    tables = {"replicates.csv": study.replicates, "compare.csv": study.compare}
    return write_outputs(out, tables, "dispatch.png", figure(study), report(study))
