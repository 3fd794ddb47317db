"""The paper's Section V reproduced with ensembles: Figs. 9-11, Table 1 with metrics, a report.

:func:`run_paper` simulates the seven cases of Table 1 (``scenarios/paper``) with the aggregate
model, computes the metrics of :mod:`analysis.metrics` per replicate and their ensemble means
with 95% confidence intervals, renders the figures in the paper's layout (the 12 stock levels
over 300 steps: one realization, and the ensemble mean with its 5-95% band) and judges the
paper's claims (:mod:`analysis.claims`). :func:`write_paper` writes everything atomically.
"""

from __future__ import annotations

import io
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from swarmsim import io as sio
from swarmsim.aggregate import simulate_aggregate
from swarmsim.analysis import metrics as mt
from swarmsim.analysis.claims import (
    CLAIMS,
    COMPARABLE,
    FAMILY_ALPHA,
    SETTLE_TOLERANCES,
    evaluate_claims,
)
from swarmsim.analysis.stats import Estimate, mean_ci
from swarmsim.plotting import plot_ensemble, plot_realization
from swarmsim.scenario import load_scenario
from swarmsim.scenario.model import Scenario
from swarmsim.theory import design

__all__ = ["CASES", "FIGURES", "PaperResult", "run_paper", "write_paper"]

#: Case id -> (figure, panel). Fig. 9 has one panel.
CASES = {
    "1": ("fig9", ""),
    "2-1": ("fig10", "a"),
    "2-2": ("fig10", "b"),
    "2-3": ("fig10", "c"),
    "3-1": ("fig11", "a"),
    "3-2": ("fig11", "b"),
    "3-3": ("fig11", "c"),
}
FIGURES = {
    "fig9": "Fig. 9: Test 1, case 1 (without transportation delay)",
    "fig10": "Fig. 10: small transportation delay, no delay uncertainty (d = 5, d_n = 5)",
    "fig11": "Fig. 11: large delay and delay uncertainty (d in [8, 12], d_n = 12)",
}
#: Random states per drift check in the report's check summary.
CHECK_RANDOM_STATES = 2000
#: Metrics of table1.csv, in column order.
TABLE_METRICS = (
    "fluctuation",
    "spread_window",
    "spread_final",
    "distance_final",
    "settling_step",
    "recovery_150",
    "negative_steps",
    "mass_balance_error",
)


@dataclass
class CaseRun:
    """One case: its scenario, design summary, per-replicate metrics and estimates."""

    case: str
    scenario: Scenario
    per_replicate: pd.DataFrame
    estimates: dict[str, Estimate]
    by_tolerance: dict[float, dict[str, Estimate]]
    design: dict
    wall_s: float


@dataclass
class PaperResult:
    """Everything ``swarmsim paper`` writes."""

    replicates: int
    seed: int | None
    cases: dict[str, CaseRun]
    figures: dict[str, bytes] = field(default_factory=dict)
    claims: pd.DataFrame | None = None
    checks: dict[str, dict] = field(default_factory=dict)

    def table1(self) -> pd.DataFrame:
        """One row per case: the setting of Table 1 and each metric's mean with its 95% CI."""
        rows = []
        for case, run in self.cases.items():
            sc, d = run.scenario, run.design
            t = sc.transport
            delay = f"{t.low}-{t.high}" if t.kind != "fixed" else str(int(t.delays.max()))
            row = {
                "case": case,
                "figure": f"{CASES[case][0]}{CASES[case][1]}",
                "law": d["law"],
                "delay_steps": delay,
                "route_delays": " ".join(str(x) for x in t.delays.tolist()),
                "nominal_delay": int(max(d["nominal_delay"])),
                "gain_L": float(d["gain"][0]),
                "normalizer": d["normalizer"],
                "delta": round(float(d["delta"][0]), 6),
                "replicates": self.replicates,
            }
            for m in TABLE_METRICS:
                e = run.estimates[m]
                row[f"{m}_mean"] = e.mean
                row[f"{m}_ci_low"] = e.low
                row[f"{m}_ci_high"] = e.high
                if e.missing:
                    row[f"{m}_missing"] = e.missing
            rows.append(row)
        return pd.DataFrame(rows)


def _case_metrics(
    sc: Scenario, levels: np.ndarray, in_transit: np.ndarray | None = None
) -> tuple[pd.DataFrame, dict, dict]:
    cons = mt.consensus_value(
        sc.factory.x0, levels.shape[1] - 1, sc.flow_vector(), sc.disturbance_table()
    )
    ds = sorted({d.step for d in sc.disturbances})
    per = mt.run_metrics(levels, disturbance_steps=ds, consensus=cons)
    # Mass balance: buffers + in transit against initial + flows + disturbances (2N c(t)).
    per["mass_balance_error"] = mt.mass_balance_error(levels, cons * levels.shape[2], in_transit)
    est = {c: mean_ci(per[c].to_numpy(dtype=float)) for c in per.columns if c != "replicate"}
    by_tol: dict[float, dict[str, Estimate]] = {}
    for tol in SETTLE_TOLERANCES:
        settle = mt.settling_step(levels, tol, until=ds[0] if ds else None)
        rec = (
            mt.recovery_steps(levels, ds[:1], tol)[:, 0] if ds else np.full(levels.shape[0], np.nan)
        )
        by_tol[tol] = {
            "settling_step": mean_ci(settle),
            "recovery_end": mean_ci(rec + (ds[0] if ds else 0)),
        }
    return per, est, by_tol


def _figure(
    name: str, cases: list[str], levels: dict[str, np.ndarray], runs: dict[str, CaseRun]
) -> bytes:
    k = len(cases)
    fig, axes = plt.subplots(
        2, k, figsize=(5.2 * k + 1.8, 8.2), sharey=True, squeeze=False, layout="constrained"
    )
    for j, case in enumerate(cases):
        lv = levels[case]
        panel = CASES[case][1]
        tag = f"({panel}) " if panel else ""
        d = runs[case].design
        head = f"{tag}Case {case}: {d['law']}, delta {d['delta'][0]:.4g}"
        plot_realization(
            axes[0, j], lv[0], legend=False, title=f"{head}\none realization (replicate 0)"
        )
        plot_ensemble(
            axes[1, j],
            lv,
            legend=False,
            title=f"{head}\nensemble mean and 5-95% band, R = {lv.shape[0]}",
        )
        for ax in axes[:, j]:
            ax.set_xlim(0, lv.shape[1] - 1)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(
        handles, labels, loc="outside right center", fontsize=8, title="buffer", title_fontsize=8
    )
    fig.suptitle(FIGURES[name])
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()


def run_paper(
    replicates: int = 1000,
    seed: int | None = None,
    *,
    steps: int | None = None,
    progress: Callable[[str], None] | None = None,
    figures: bool = True,
    checks: bool = True,
    check_options: dict | None = None,
) -> PaperResult:
    """Simulate the seven cases with ``replicates`` replicates each (seed: each file's own).

    With ``checks``, each case's design also goes through the proposition checks
    (:func:`analysis.checks.run_checks`, ``CHECK_RANDOM_STATES`` random states, no Monte Carlo),
    so that the report can say which cases the propositions certify; ``check_options`` overrides
    keyword arguments of ``run_checks`` (e.g. fewer random states in quick tests)."""
    runs: dict[str, CaseRun] = {}
    pngs: dict[str, bytes] = {}
    for fig_name in FIGURES:
        cases = [c for c, (f, _) in CASES.items() if f == fig_name]
        levels: dict[str, np.ndarray] = {}
        for case in cases:
            if progress:
                progress(case)
            sc = load_scenario(f"paper/case-{case}")
            t0 = time.perf_counter()
            res = simulate_aggregate(sc, replicates, seed=seed, steps=steps, detail=())
            lv = np.ascontiguousarray(res.levels)
            transit = np.asarray(res.in_transit)
            if transit.shape != lv.shape[:2]:  # stored (T+1, R): one column per replicate
                transit = transit.T
            per, est, by_tol = _case_metrics(sc, lv, transit)
            d = design(sc.factory, sc.control, sc.transport.delays).to_dict()
            runs[case] = CaseRun(case, sc, per, est, by_tol, d, time.perf_counter() - t0)
            levels[case] = lv
        if figures:
            pngs[fig_name] = _figure(fig_name, cases, levels, runs)
        del levels  # the full ensembles are not kept: 7 cases x R x 301 x 12 floats
    verdicts: dict[str, dict] = {}
    if checks:
        from swarmsim.analysis.checks import run_checks

        for case, run in runs.items():
            if progress:
                progress(f"{case} (checks)")
            opts = {"random_states": CHECK_RANDOM_STATES, **(check_options or {})}
            rep = run_checks(run.scenario, **opts, montecarlo=False)
            verdicts[case] = {
                "verdict": rep.verdict,
                "exit_status": rep.exit_status,
                "certified_by": rep.certified_by,
                "violated": [f"{r.name} ({r.proposition})" for r in rep.violated],
                "not_applicable": [r.proposition for r in rep.propositions if not r.applicable],
                "holds": [r.name for r in rep.propositions if r.holds],
                "extra_violated": [r.name for r in rep.extras if r.violated],
            }
    claims = evaluate_claims(
        {c: r.estimates for c, r in runs.items()},
        {tol: {c: r.by_tolerance[tol] for c, r in runs.items()} for tol in SETTLE_TOLERANCES},
    )
    return PaperResult(replicates, seed, runs, pngs, claims, verdicts)


def _report(res: PaperResult) -> str:
    table = res.table1()
    claims = res.claims
    assert claims is not None
    lines = [
        "# The paper's simulations, reproduced with ensembles",
        "",
        f"Seven cases of Table 1 (scenarios/paper/), aggregate model, {res.replicates} replicates each, "
        f"seed {'of each scenario file' if res.seed is None else res.seed}. Every number is an ensemble mean with its "
        "95% confidence interval (t interval over replicates); the claims below are judged with wider "
        "intervals (multiple testing, see there).",
        "",
        "Metrics (analysis.metrics): *fluctuation* = temporal standard deviation of each buffer over steps 250-300, "
        "averaged over the 12 buffers; *spread_window* = population standard deviation of the 12 levels, averaged over "
        "steps 250-300 (how far from consensus the levels sit); *settling step* = first step from which the spread stays "
        f"<= {mt.SETTLE_TOL} units until the disturbance at step 150; *recovery* = steps after 150 until it stays <= "
        f"{mt.SETTLE_TOL} units again; *negative steps* = steps with some buffer below 0; *mass balance error* = "
        "largest |buffers + in transit - (initial + flows + disturbances)|. Units: units of material, steps.",
        "",
        "## Table 1 with ensemble metrics",
        "",
        "| case | law | delay | d_n | delta | fluctuation | spread_window | settling step | recovery after 150 "
        "| negative steps | mass balance error |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for _, r in table.iterrows():
        run = res.cases[r.case]
        e = run.estimates
        lines.append(
            f"| {r.case} | {r.law} | {r.delay_steps} | {r.nominal_delay} | {r.delta:.4g} | {e['fluctuation']} | "
            f"{e['spread_window']} | {e['settling_step']} | {e['recovery_150']} | {e['negative_steps']} | "
            f"{e['mass_balance_error'].mean:.2g} |"
        )
    lines += [
        "",
        "*missing*: replicates whose spread never stayed within the tolerance (no settling step); the mean is over "
        "the others. Procedure 2's levels freeze about 1.4-1.5 units apart, right at the tolerance, so many of its "
        "replicates never count as settled.",
    ]
    if res.checks:
        lines += ["", "## What the propositions certify (`swarmsim check`, no Monte Carlo)", ""]
        lines += [
            "Proposition checks set the exit status of `swarmsim check` (0: no applicable proposition "
            "violated, 1: one is); a proposition whose hypotheses the design does not meet is *not "
            "applicable*, never passed. *Extra* robustness checks are not propositions of the paper "
            "(they change the exit status only with `--strict`).",
            "",
        ]
        for case, v in res.checks.items():
            viol = ", ".join(v["violated"]) or "none"
            na = ", ".join(dict.fromkeys(v["not_applicable"])) or "none"
            cert = (
                f"stability certified by {', '.join(v['certified_by'])}"
                if v["certified_by"]
                else "not certified"
            )
            extra = ", ".join(v["extra_violated"]) or "none"
            lines.append(
                f"- case {case}: propositions **{v['verdict']}** (exit {v['exit_status']}), {cert}; "
                f"violated: {viol}; not applicable: {na}; extra checks violated: {extra}"
            )
        lines += [
            "",
            "Cases 2-1 and 3-1 (consensus law, delta = 0) do not meet (47). Cases 2-2 and 3-2 have a delay but no "
            "compensator, so Props. 6/7 do not apply: nothing certifies them, although their design checks hold. In "
            "case 3-3 (d_n = 12, true delays 8-11) Prop. 9 does not apply, so nothing certifies it either; the extra "
            "check finds that Prop. 9's storage function, evaluated on the true plant, increases at visited states: "
            "the paper's choice d_n = max d is not certified by that function (which does not make the loop "
            "unstable: the ensembles below show how it behaves).",
        ]
    level = float(claims.confidence.iloc[0])
    lines += [
        "",
        "## The paper's claims",
        "",
        f"Each claim is judged per metric ({int(claims.judgments.iloc[0])} judgments in all) with "
        f"t intervals at {100 * level:.2f}% confidence, not 95%: Bonferroni over the judgments, so "
        f"the chance that any verdict below is *supported* or *contradicted* by sampling error alone "
        f"is at most {100 * FAMILY_ALPHA:g}%. The intervals shown here are these wider ones. "
        "*Supported*: the intervals are separated in the claimed direction (for *much better* / "
        "*large amplitude*, beyond a factor 2; for *comparable*, the ratio's interval lies in "
        f"[{COMPARABLE[0]:.3g}, {COMPARABLE[1]:.3g}]; for *about*, the interval lies in the stated "
        "range); *contradicted*: separated the other way; *weaker than claimed*: the factor is ruled "
        "out, the direction is not; *unresolved*: the ensembles cannot tell. "
        "Claims without a factor (*better*, *slightly better*, *worse*) are supported by any "
        "difference the ensembles resolve, however small.",
        "",
    ]
    for c in CLAIMS:
        grp = claims[claims.claim == c.key]
        overall = grp.overall.iloc[0]
        lines.append(f"- **{c.text}** — {overall}.")
        for _, g in grp.iterrows():
            lines.append(f"  - by {g.judged_by}: {g.verdict}: {g.numbers}")
    dep = claims.drop_duplicates("claim")
    dep = dep[dep.overall == "depends on the metric"]
    lines += ["", "## Where a claim depends on the metric", ""]
    if dep.empty:
        lines.append("No claim changes verdict with the metric.")
    else:
        lines.append(
            "The claims below hold with one metric and not with the other. Procedure 2's dead zone (delta = 2.10 for "
            "d_n = 5, 2.18 for d_n = 12) is about twice Procedure 1's (1.11), so its levels freeze further apart: they "
            "*move* least (fluctuation) while they *sit* furthest from consensus (spread). The paper's wording "
            '("fluctuation", "consensus performance") does not say which is meant; the time claims of case 1 depend '
            "on the spread tolerance chosen."
        )
        lines.append("")
        for _, g in dep.iterrows():
            lines.append(f"- {g.text}")
    lines += [
        "",
        "## Figures",
        "",
        "fig9.png (case 1), fig10.png (a-c: cases 2-1, 2-2, 2-3), fig11.png (a-c: cases 3-1, 3-2, 3-3): top row one "
        "realization (replicate 0), bottom row the ensemble mean with the 5-95% band; input buffers solid, output "
        "buffers dashed, one colour per PP. table1.csv holds every metric with its interval.",
        "",
    ]
    return "\n".join(lines)


def write_paper(res: PaperResult, out: str | Path) -> list[Path]:
    """Write fig9.png, fig10.png, fig11.png, table1.csv, claims.csv and report.md into ``out``."""
    out = Path(out)
    written = [sio.write_bytes(png, out / f"{name}.png") for name, png in res.figures.items()]
    written.append(sio.write_text(res.table1().to_csv(index=False), out / "table1.csv"))
    assert res.claims is not None
    written.append(sio.write_text(res.claims.to_csv(index=False), out / "claims.csv"))
    written.append(sio.write_text(_report(res), out / "report.md"))
    return written
