"""report.md of ``swarmsim paper``: every number and every statement built from the results.

:func:`report_markdown` reads a :class:`~swarmsim.analysis.paper.PaperResult` and writes the
report's sections: the setting (cases, replicates, seed, where each scenario came from), what
each metric measures (with the window, tolerance and disturbance step actually used), Table 1
with ensemble estimates, the replicates that never settle and how far apart their levels sit,
what the proposition checks certify and why not, the paper's claims with their verdicts, and
where a claim depends on the metric. A sentence that interprets the numbers (e.g. "the case
with the wider dead zone moves less but sits further apart") is written only when the numbers
of this run bear it out; nothing in the text is a figure remembered from an earlier run.
"""

from __future__ import annotations

from swarmsim.analysis import metrics as mt
from swarmsim.analysis.claims import (
    CLAIMS,
    COMPARABLE,
    COMPARISON_METRICS,
    FAMILY_ALPHA,
    SETTLE_TOLERANCES,
)
from swarmsim.analysis.paper import CASES, FIGURES, CaseRun, PaperResult
from swarmsim.analysis.stats import CONFIDENCE
from swarmsim.plotting import BAND
from swarmsim.scenario.builtin import resolve_scenario

__all__ = ["report_markdown"]

BUILTIN_DIR = "scenarios/paper/"
#: The interval and band levels in words, from the constants that set them.
CI = f"{100 * CONFIDENCE:g}%"
BAND_WORDS = f"{100 * BAND[0]:g}-{100 * BAND[1]:g}%"


def _fmt(x: float) -> str:
    return f"{x:.3g}"


def _join(items: list[str]) -> str:
    if len(items) <= 2:
        return " and ".join(items)
    return ", ".join(items[:-1]) + " and " + items[-1]


def _delta(run: CaseRun) -> float:
    return float(max(run.design["delta"]))


def _disturbance_words(run: CaseRun) -> str:
    """``step 150 (-15 units at PP4 output)``, or ``no disturbance``."""
    if run.disturbance is None:
        return "no disturbance"
    what = [
        f"{d.amount:+g} units at PP{d.pp + 1} {d.buffer}"
        for d in run.scenario.disturbances
        if d.step == run.disturbance
    ]
    return f"step {run.disturbance} ({', '.join(what)})"


def _common(res: PaperResult, key) -> str | None:
    """The value ``key(run)`` shared by every case, else None."""
    values = {key(r) for r in res.cases.values()}
    return values.pop() if len(values) == 1 else None


def _per_case(res: PaperResult, key) -> str:
    """``shared`` when every case has it, else ``case 1: ..., case 2-1: ...``."""
    shared = _common(res, key)
    if shared is not None:
        return shared
    return "; ".join(f"case {c}: {key(r)}" for c, r in res.cases.items())


def _setting(res: PaperResult) -> list[str]:
    own = [
        c
        for c, r in res.cases.items()
        if r.scenario.path is None
        or r.scenario.path.resolve() != resolve_scenario(f"paper/case-{c}").resolve()
    ]
    where = f"the scenario files of {BUILTIN_DIR}" + (
        ""
        if not own
        else "; replaced: "
        + ", ".join(f"case {c} from {res.cases[c].scenario.source}" for c in own)
    )
    seed = "of each scenario file" if res.seed is None else str(res.seed)
    return [
        f"{len(res.cases)} cases of Table 1 ({where}), aggregate model, {res.replicates} "
        f"replicates each, seed {seed}. Every mean comes with its {CI} confidence interval (t "
        "interval over replicates); the times to settle and to recover, which some replicates "
        "never reach, are given as the fraction of replicates that reached them and the "
        f"Kaplan-Meier median with its {CI} interval (replicates that never settle are censored "
        "at the end of the window, not dropped). The claims below are judged with wider "
        "intervals (multiple testing, see there).",
    ]


def _metric_words(res: PaperResult) -> list[str]:
    window = _per_case(res, lambda r: f"steps {r.window[0]}-{r.window[1]}")
    buffers = _per_case(res, lambda r: str(r.scenario.factory.n_buffers))
    dist = _per_case(res, _disturbance_words)
    tol = _fmt(mt.SETTLE_TOL)
    return [
        f"Disturbance: {dist}. Metrics (swarmsim.analysis.metrics), over {window}: "
        f"*fluctuation* = temporal standard deviation of each buffer, averaged over the {buffers} "
        "buffers; *spread_window* = population standard deviation of the levels, averaged over "
        "the same steps (how far from consensus the levels sit); *settling step* = first step "
        f"from which the spread stays <= {tol} units until the disturbance; *recovery* = steps "
        f"after the disturbance until the spread stays <= {tol} units again; *negative steps* = "
        "steps with some buffer below 0; *mass balance error* = largest |buffers + in transit - "
        "(initial + flows + disturbances)|. Units: units of material, steps.",
    ]


def _table(res: PaperResult) -> list[str]:
    step = _common(res, lambda r: r.disturbance)
    after = f"after step {step}" if step is not None else "after the disturbance"
    lines = [
        f"| case | design | L | fluctuation | spread_window | settling step | recovery {after} "
        "| negative steps | mass balance error |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for case, run in res.cases.items():
        e = run.estimates
        gain = _fmt(float(max(run.design["gain"])))
        rec = e["recovery"] if run.disturbance is not None else "no disturbance"
        lines.append(
            f"| {case} | {run.words} | {gain} | {e['fluctuation']} | {e['spread_window']} | "
            f"{e['settling_step']} | {rec} | {e['negative_steps']} | "
            f"{e['mass_balance_error'].mean:.2g} |"
        )
    return lines


def _unsettled(res: PaperResult) -> list[str]:
    tol = _fmt(mt.SETTLE_TOL)
    out = []
    for case, run in res.cases.items():
        per = run.per_replicate
        never = per["settling_step"].isna().to_numpy()
        if not never.any():
            continue
        until = f"step {run.disturbance}" if run.disturbance is not None else "the end"
        gap = per.loc[never, "spread_before"].to_numpy(float)
        text = (
            f"- case {case}: {int(never.sum())} of {len(per)} replicates "
            f"({100 * never.mean():.0f}%) never settled before {until}; just before it their "
            f"spread is {_fmt(gap.mean())} units on average (range {_fmt(gap.min())}-"
            f"{_fmt(gap.max())}) against the tolerance of {tol}"
        )
        if (~never).any():
            done = per.loc[~never, "spread_before"].to_numpy(float)
            text += f"; the settled ones' spread is {_fmt(done.mean())}"
        out.append(text + ".")
    if not out:
        return [f"Every replicate of every case settled (spread <= {tol}) before the disturbance."]
    return [
        "Replicates that never settle (their spread is above the tolerance at the end of the "
        "window) are counted as censored in the median above, not left out:",
        "",
        *out,
    ]


def _checks(res: PaperResult) -> list[str]:
    lines = [
        "Proposition checks set the exit status of `swarmsim check` (0: no applicable proposition "
        "violated, 1: one is); a proposition whose hypotheses the design does not meet is *not "
        "applicable*, never passed. *Extra* robustness checks are not propositions of the paper "
        "(they change the exit status only with `--strict`).",
        "",
    ]
    extra_seen = False
    for case, v in res.checks.items():
        viol = ", ".join(name for name, _ in v["violated"]) or "none"
        cert = (
            f"stability certified by {', '.join(v['certified_by'])}"
            if v["certified_by"]
            else "not certified"
        )
        extra = ", ".join(name for name, _ in v["extra_violated"]) or "none"
        lines.append(
            f"- case {case} ({res.cases[case].words}): propositions **{v['verdict']}** "
            f"(exit {v['exit_status']}), {cert}; violated: {viol}; extra checks violated: {extra}"
        )
        for name, reason in v["violated"]:
            lines.append(f"  - violated {name}: {reason}")
        if not v["certified_by"]:
            reasons = dict.fromkeys(f"{p}: {r}" for p, r in v["not_applicable"])
            for text in reasons:
                lines.append(f"  - not applicable, {text}")
        for name, reason in v["extra_violated"]:
            extra_seen = True
            lines.append(f"  - extra {name}: {reason}")
    if extra_seen:
        lines += [
            "",
            "A violated extra check says that the storage function it evaluates is not a "
            "certificate for that plant; it does not say that the loop is unstable (the "
            "ensembles above show how it behaves).",
        ]
    return lines


def _claims(res: PaperResult) -> list[str]:
    claims = res.claims
    assert claims is not None
    level = float(claims.confidence.iloc[0])
    factors = sorted({c.factor for c in CLAIMS if c.kind in ("less", "greater") and c.factor != 1})
    factor_words = "; ".join(
        f"for {_join([repr(c.text) for c in CLAIMS if c.factor == f])}, "
        f"{'below' if f < 1 else 'above'} {f:g} x the other case"
        for f in factors
    )
    tols = ", ".join(f"{t:g}" for t in SETTLE_TOLERANCES)
    lines = [
        f"Each claim is judged per metric ({int(claims.judgments.iloc[0])} judgments in all) with "
        f"intervals at {100 * level:.2f}% confidence, not {CI}: Bonferroni over the judgments, so "
        "the chance that any verdict below is *supported* or *contradicted* by sampling error "
        f"alone is at most {100 * FAMILY_ALPHA:g}%. The intervals shown here are these wider "
        "ones. *Supported*: the intervals are separated in the claimed direction"
        + (f" ({factor_words})" if factor_words else "")
        + f"; for *comparable*, the ratio's interval lies in [{COMPARABLE[0]:.3g}, "
        f"{COMPARABLE[1]:.3g}]; for *about*, the interval of the Kaplan-Meier median lies in the "
        f"stated range (judged at the spread tolerances {tols}); *contradicted*: separated the "
        "other way; *weaker than claimed*: the factor is ruled out, the direction is not; "
        "*unresolved*: the ensembles cannot tell. Claims without a factor are supported by any "
        "difference the ensembles resolve, however small. Comparisons are judged with "
        f"{_join(list(COMPARISON_METRICS))}.",
        "",
    ]
    for c in CLAIMS:
        grp = claims[claims.claim == c.key]
        lines.append(f"- **{c.text}** — {grp.overall.iloc[0]}.")
        for _, g in grp.iterrows():
            lines.append(f"  - by {g.judged_by}: {g.verdict}: {g.numbers}")
    return lines


def _dependence(res: PaperResult) -> list[str]:
    claims = res.claims
    assert claims is not None
    dep = claims.drop_duplicates("claim")
    dep = dep[dep.overall == "depends on the metric"]
    if dep.empty:
        return ["No claim changes verdict with the metric."]
    by_key = {c.key: c for c in CLAIMS}
    comparisons = [by_key[k] for k in dep.claim if by_key[k].kind != "about"]
    times = [by_key[k] for k in dep.claim if by_key[k].kind == "about"]
    lines = ["The claims below hold with one metric or tolerance and not with another."]
    if comparisons:
        involved = list(dict.fromkeys(x for c in comparisons for x in (c.a, c.b)))
        deltas = ", ".join(
            f"case {x} {_fmt(_delta(res.cases[x]))} ({res.cases[x].words.split(',')[0]})"
            for x in involved
        )
        lines.append(f"Dead zones of the cases involved (delta): {deltas}.")

        def verdict(c, metric: str) -> str:
            row = claims[(claims.claim == c.key) & (claims.judged_by == metric)]
            return str(row.verdict.iloc[0]) if len(row) else ""

        def pattern(c) -> bool:
            """The sentence below holds for claim ``c``: supported by fluctuation, not by spread,
            and the wider dead zone moves less and sits further apart."""
            a, b = res.cases[c.a], res.cases[c.b]
            if _delta(a) == _delta(b):
                return False
            if verdict(c, "fluctuation") != "supported" or verdict(c, "spread_window") == (
                "supported"
            ):
                return False
            wide, narrow = (a, b) if _delta(a) > _delta(b) else (b, a)
            ew, en = wide.estimates, narrow.estimates
            return (
                ew["fluctuation"].mean < en["fluctuation"].mean
                and ew["spread_window"].mean > en["spread_window"].mean
            )

        fits = [c for c in comparisons if pattern(c)]
        if fits:
            which = (
                "each of these comparisons"
                if len(fits) == len(comparisons)
                else _join([repr(c.text) for c in fits])
            )
            lines.append(
                f"In {which} the case with the wider dead zone has the smaller fluctuation (its "
                "levels move less) and the larger spread (they sit further from consensus): the "
                "claim holds for how much the levels move and not for how far apart they sit. "
                "The paper's words do not say which is meant."
            )
    if times:
        lines.append(
            f"{_join([repr(c.text) for c in times])}: the verdict changes with the spread "
            "tolerance at which settling and recovery are counted."
        )
    lines.append("")
    lines += [f"- {g.text}" for _, g in dep.iterrows()]
    return lines


def _figures(res: PaperResult) -> list[str]:
    parts = []
    for name, label in FIGURES.items():
        cases = [c for c in res.cases if CASES[c][0] == name]
        if not cases:
            continue
        panels = ", ".join(
            f"({CASES[c][1]}) case {c}" if CASES[c][1] else f"case {c}" for c in cases
        )
        parts.append(f"{name}.png ({label}: {panels})")
    return [
        f"{'; '.join(parts)}. For each case: one realization (replicate 0) and the ensemble "
        f"mean with its {BAND_WORDS} band, each for the input buffers and for the output buffers (one "
        "column per case where a figure has several); one colour per PP; a dotted line at each "
        "disturbance. table1.csv holds every metric with its interval.",
    ]


def report_markdown(res: PaperResult) -> str:
    """The text of report.md for ``res``."""
    lines = [
        "# The paper's simulations, reproduced with ensembles",
        "",
        *_setting(res),
        "",
        *_metric_words(res),
        "",
        "## Table 1 with ensemble metrics",
        "",
        *_table(res),
        "",
        "## Replicates that never settle",
        "",
        *_unsettled(res),
    ]
    if res.checks:
        lines += ["", "## What the propositions certify (`swarmsim check`, no Monte Carlo)", ""]
        lines += _checks(res)
    lines += ["", "## The paper's claims", "", *_claims(res)]
    lines += ["", "## Where a claim depends on the metric", "", *_dependence(res)]
    lines += ["", "## Figures", "", *_figures(res), ""]
    return "\n".join(lines)
