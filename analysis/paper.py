"""The paper's Section V reproduced with ensembles: Figs. 9-11, Table 1 with metrics, a report.

:func:`run_paper` simulates the seven cases of Table 1 (``scenarios/paper``, or scenarios given
in their place) with the aggregate model, computes the metrics of :mod:`analysis.metrics` per
replicate and their ensemble estimates (means with 95% confidence intervals; for the times to
settle and to recover, which some replicates never reach, the fraction that did and the
Kaplan-Meier median), renders the figures in the paper's layout (one realization and the
ensemble mean with its 5-95% band, input and output buffers in separate panels) and judges the
paper's claims (:mod:`analysis.claims`). :func:`write_paper` writes everything atomically; the
text of report.md is built from the results by :mod:`analysis.paper_report`.
"""

from __future__ import annotations

import textwrap
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from swarmsim import io as sio
from swarmsim.aggregate import simulate_aggregate
from swarmsim.analysis import metrics as mt
from swarmsim.analysis.claims import SETTLE_TOLERANCES, evaluate_claims
from swarmsim.analysis.stats import Estimate, TimeToEvent, mean_ci, time_to_event
from swarmsim.plotting import BAND, design_words, plot_ensemble, plot_realization, png_bytes
from swarmsim.scenario import load_scenario
from swarmsim.scenario.model import Scenario
from swarmsim.theory import design

__all__ = [
    "CASES",
    "FIGURES",
    "CaseRun",
    "PaperResult",
    "paper_figure",
    "run_paper",
    "write_paper",
]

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
#: Figure file stem -> its number in the paper.
FIGURES = {"fig9": "Fig. 9", "fig10": "Fig. 10", "fig11": "Fig. 11"}
#: Characters per line of a panel title (a panel is 5 inches wide at 9 pt).
TITLE_WIDTH = 58
#: Random states per drift check in the report's check summary.
CHECK_RANDOM_STATES = 2000
#: Metrics of table1.csv reported as means with a t interval, in column order.
TABLE_METRICS = (
    "fluctuation",
    "spread_window",
    "spread_final",
    "distance_final",
    "negative_steps",
    "mass_balance_error",
)
#: Times to an event (right-censored), reported as fraction settled and Kaplan-Meier median:
#: ``settling_step`` before the first disturbance, ``recovery`` after it.
TIME_METRICS = ("settling_step", "recovery")


@dataclass
class CaseRun:
    """One case: its scenario, design summary, per-replicate metrics and estimates.

    ``estimates`` maps each metric of :data:`TABLE_METRICS` to an :class:`Estimate` and each
    of :data:`TIME_METRICS` to a :class:`TimeToEvent`; ``by_tolerance[tol]`` holds
    ``settling_step`` and ``recovery_end`` (the step at which the spread is back within ``tol``)
    at the claims' tolerances. ``window`` is the fluctuation window used (inclusive steps),
    ``disturbance`` the first disturbance step (None without one).
    """

    case: str
    scenario: Scenario
    per_replicate: pd.DataFrame
    estimates: dict[str, Estimate | TimeToEvent]
    by_tolerance: dict[float, dict[str, TimeToEvent]]
    design: dict
    wall_s: float
    window: tuple[int, int] = (0, 0)
    disturbance: int | None = None

    @property
    def words(self) -> str:
        """The design in words (law, delta, delays as drawn, d_n)."""
        t = self.scenario.transport
        return design_words(self.design, delay_kind=t.kind, delay_range=(t.low, t.high))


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
        """One row per case: the setting of Table 1, each metric's mean with its 95% CI, and for
        the settling and recovery times the fraction settled and the Kaplan-Meier median."""
        rows = []
        for case, run in self.cases.items():
            sc, d = run.scenario, run.design
            t = sc.transport
            delay = f"{t.low}-{t.high}" if t.kind != "fixed" else _one_or_list(t.delays.tolist())
            row = {
                "case": case,
                "figure": f"{CASES[case][0]}{CASES[case][1]}",
                "law": d["law"],
                "delay_kind": t.kind,
                "delay_steps": delay,
                "route_delays": " ".join(str(x) for x in t.delays.tolist()),
                "nominal_delay": int(max(d["nominal_delay"])),
                "gain_L": float(d["gain"][0]),
                "normalizer": d["normalizer"],
                "delta": round(float(d["delta"][0]), 6),
                "replicates": self.replicates,
                "disturbance_step": run.disturbance,
            }
            for m in TABLE_METRICS:
                e = run.estimates[m]
                row[f"{m}_mean"] = e.mean
                row[f"{m}_ci_low"] = e.low
                row[f"{m}_ci_high"] = e.high
                if e.missing:
                    row[f"{m}_missing"] = e.missing
            for m in TIME_METRICS:
                e = run.estimates[m]
                row[f"{m}_settled_fraction"] = e.fraction
                row[f"{m}_median"] = e.median
                row[f"{m}_median_ci_low"] = e.low
                row[f"{m}_median_ci_high"] = e.high
            rows.append(row)
        return pd.DataFrame(rows)


def _one_or_list(values: list) -> str:
    return str(values[0]) if len(set(values)) == 1 else " ".join(str(v) for v in values)


def _case_metrics(
    sc: Scenario, levels: np.ndarray, in_transit: np.ndarray | None = None
) -> tuple[pd.DataFrame, dict, dict, tuple[int, int], int | None]:
    t_end = levels.shape[1] - 1
    cons = mt.scenario_consensus(sc, t_end)
    per = mt.run_metrics(levels, sc, consensus=cons)
    ds = sorted({d.step for d in sc.disturbances if 0 < d.step <= t_end})
    first = ds[0] if ds else None
    # Mass balance: buffers + in transit against initial + flows + disturbances (2N c(t)).
    per["mass_balance_error"] = mt.mass_balance_error(levels, cons * levels.shape[2], in_transit)
    # How far apart the levels sit just before the disturbance (or at the end): what decides
    # whether a replicate counts as settled.
    before = (first if first is not None else levels.shape[1]) - 1
    per["spread_before"] = mt.spread(levels)[:, before]
    horizons = per.attrs["horizons"]
    est: dict[str, Estimate | TimeToEvent] = {
        m: mean_ci(per[m].to_numpy(float)) for m in TABLE_METRICS
    }
    est["spread_before"] = mean_ci(per["spread_before"].to_numpy(float))
    est["settling_step"] = time_to_event(
        per["settling_step"].to_numpy(float), horizons["settling_step"]
    )
    if first is not None:
        key = f"recovery_{first}"
        est["recovery"] = time_to_event(per[key].to_numpy(float), horizons[key], word="recovered")
    else:
        est["recovery"] = time_to_event(np.full(levels.shape[0], np.nan), 0.0, word="recovered")
    by_tol: dict[float, dict[str, TimeToEvent]] = {}
    end = first if first is not None else levels.shape[1]
    for tol in SETTLE_TOLERANCES:
        settle = mt.settling_step(levels, tol, until=end)
        if ds:
            nxt = ds[1] if len(ds) > 1 else levels.shape[1]
            rec = mt.recovery_steps(levels, ds[:1], tol)[:, 0] + first
            rec_end = time_to_event(rec, nxt, word="recovered")
        else:
            rec_end = time_to_event(
                np.full(levels.shape[0], np.nan), float(levels.shape[1]), word="recovered"
            )
        by_tol[tol] = {"settling_step": time_to_event(settle, end), "recovery_end": rec_end}
    win = (min(mt.FLUCTUATION_WINDOW[0], max(t_end - 1, 0)), min(mt.FLUCTUATION_WINDOW[1], t_end))
    return per, est, by_tol, win, first


def paper_figure(name: str, runs: dict[str, CaseRun], levels: dict[str, np.ndarray]) -> Figure:
    """The figure ``name`` (a key of :data:`FIGURES`) of the cases in ``runs`` that belong to
    it: one realization (replicate 0) and the ensemble mean with its 5-95% band, each for the
    input and the output buffers. Several cases: one column per case, those four panels as
    rows, each column headed by its case's design in words; one case: the four panels in two
    rows (input, output) and two columns, the design in the title. Dotted lines mark the
    disturbances."""
    cases = [c for c in runs if CASES[c][0] == name]
    k = len(cases)
    single = k == 1
    fig, axes = plt.subplots(
        2 if single else 4,
        2 if single else k,
        figsize=(12.6, 8.2) if single else (5.0 * k + 1.6, 12.5),
        sharex=True,
        sharey=True,
        squeeze=False,
        layout="constrained",
    )

    def panel_axes(part: int, b: int, j: int):
        """part 0: the realization, 1: the ensemble; b 0: inputs, 1: outputs; j: the case."""
        return axes[b, part] if single else axes[2 * part + b, j]

    band = f"{int(BAND[0] * 100)}-{int(BAND[1] * 100)}%"
    heads = []
    for j, case in enumerate(cases):
        lv, run = levels[case], runs[case]
        panel = CASES[case][1]
        tag = f"({panel}) " if panel else ""
        # Drawn delays make the design long: wrapped so that neighbouring titles never overlap.
        # " = " kept together (no-break spaces): a line never ends in "d =".
        words = run.words.replace(" = ", "\u00a0=\u00a0")
        head = textwrap.fill(f"{tag}case {case}: {words}", width=TITLE_WIDTH)
        heads.append(head)
        dist = run.scenario.disturbances
        for b, kind in enumerate(("input", "output")):
            # The design heads its column; the rows say what they show.
            real = f"one realization (replicate 0), {kind} buffers"
            plot_realization(
                panel_axes(0, b, j),
                lv[0],
                legend=False,
                title=f"{head}\n{real}" if b == 0 and not single else real,
                disturbances=dist,
                buffers=kind,
                annotate=b == 0,
            )
            plot_ensemble(
                panel_axes(1, b, j),
                lv,
                legend=False,
                title=f"ensemble mean and {band} band (R = {lv.shape[0]}), {kind} buffers",
                disturbances=dist,
                buffers=kind,
                annotate=single and b == 0,
            )
    for ax in axes.ravel():
        ax.set_xlim(0, levels[cases[0]].shape[1] - 1)
        ax.label_outer()
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(
        handles, labels, loc="outside right center", fontsize=8, title="PP", title_fontsize=8
    )
    r = levels[cases[0]].shape[0]
    if single:
        fig.suptitle(f"{FIGURES[name]}: {' '.join(heads[0].split())} (R = {r} replicates)")
    else:
        fig.suptitle(
            f"{FIGURES[name]}: cases {', '.join(cases)}, stock levels (R = {r} replicates per case)"
        )
    return fig


def run_paper(
    replicates: int = 1000,
    seed: int | None = None,
    *,
    steps: int | None = None,
    progress: Callable[[str], None] | None = None,
    figures: bool = True,
    checks: bool = True,
    check_options: dict | None = None,
    scenarios: dict[str, Scenario] | None = None,
) -> PaperResult:
    """Simulate the seven cases with ``replicates`` replicates each (seed: each file's own).

    ``scenarios`` replaces the built-in scenario of some cases (keys of :data:`CASES`), e.g. to
    see how the report changes with another delay or gain. With ``checks``, each case's design
    also goes through the proposition checks (:func:`analysis.checks.run_checks`,
    ``CHECK_RANDOM_STATES`` random states, no Monte Carlo), so that the report can say which
    cases the propositions certify; ``check_options`` overrides keyword arguments of
    ``run_checks`` (e.g. fewer random states in quick tests)."""
    unknown = set(scenarios or {}) - set(CASES)
    if unknown:
        raise ValueError(
            f"scenarios: case {sorted(unknown)[0]!r} is not a case of Table 1 "
            f"(allowed: {', '.join(CASES)})"
        )
    runs: dict[str, CaseRun] = {}
    pngs: dict[str, bytes] = {}
    for fig_name in FIGURES:
        cases = [c for c, (f, _) in CASES.items() if f == fig_name]
        levels: dict[str, np.ndarray] = {}
        for case in cases:
            if progress:
                progress(case)
            sc = (scenarios or {}).get(case) or load_scenario(f"paper/case-{case}")
            t0 = time.perf_counter()
            res = simulate_aggregate(sc, replicates, seed=seed, steps=steps, detail=())
            lv = np.ascontiguousarray(res.levels)
            transit = np.asarray(res.in_transit)
            if transit.shape != lv.shape[:2]:  # stored (T+1, R): one column per replicate
                transit = transit.T
            per, est, by_tol, win, first = _case_metrics(sc, lv, transit)
            d = design(sc.factory, sc.control, sc.transport.delays).to_dict()
            runs[case] = CaseRun(
                case, sc, per, est, by_tol, d, time.perf_counter() - t0, win, first
            )
            levels[case] = lv
        if figures:
            pngs[fig_name] = png_bytes(paper_figure(fig_name, {c: runs[c] for c in cases}, levels))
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
                "violated": [(f"{r.name} ({r.proposition})", r.reason) for r in rep.violated],
                "not_applicable": [
                    (r.proposition, r.reason) for r in rep.propositions if not r.applicable
                ],
                "holds": [r.name for r in rep.propositions if r.holds],
                "extra_violated": [(r.name, r.reason) for r in rep.extras if r.violated],
            }
    claims = evaluate_claims(
        {c: r.estimates for c, r in runs.items()},
        {tol: {c: r.by_tolerance[tol] for c, r in runs.items()} for tol in SETTLE_TOLERANCES},
    )
    return PaperResult(replicates, seed, runs, pngs, claims, verdicts)


def write_paper(res: PaperResult, out: str | Path) -> list[Path]:
    """Write fig9.png, fig10.png, fig11.png, table1.csv, claims.csv and report.md into ``out``."""
    # paper_report reads PaperResult: imported here, not at the top, to keep the import one-way.
    from swarmsim.analysis.paper_report import report_markdown

    out = Path(out)
    written = [sio.write_bytes(png, out / f"{name}.png") for name, png in res.figures.items()]
    written.append(sio.write_text(res.table1().to_csv(index=False), out / "table1.csv"))
    assert res.claims is not None
    written.append(sio.write_text(res.claims.to_csv(index=False), out / "claims.csv"))
    written.append(sio.write_text(report_markdown(res), out / "report.md"))
    return written
