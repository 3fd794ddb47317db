"""The paper's claims about its simulations (NOTES.md), tested on ensembles.

The paper shows one realization per case and states its findings in words. Each claim here
is one of three kinds of statement about ensemble means with 95% confidence intervals:

* ``less`` / ``greater``: case A's metric is below / above case B's (scaled by ``factor``; e.g.
  "much better" = below half of B). Supported when the intervals are separated in that
  direction, contradicted when A's is separated from B's own the other way, weaker than
  claimed when A's is separated from B x factor the other way but not from B, else unresolved.
* ``comparable``: the ratio A / B lies in [2/3, 3/2]; the interval of the ratio (from the two
  intervals' ends) decides: inside = supported, disjoint = contradicted, else unresolved.
* ``about``: the metric of one case lies within ``[low, high]`` (e.g. settles after "about 50"
  steps); the interval decides in the same way.

Multiple testing: the judgments are made with intervals at the Bonferroni level
``1 - FAMILY_ALPHA / K`` for the ``K`` judgments, not at 95%. At the boundary of a claim (e.g.
mean A = factor x mean B) a judgment comes out ``supported`` by sampling error alone with
probability at most ``FAMILY_ALPHA / (2K)`` (the intervals must be separated, which needs the
difference beyond ``z (se_a + se_b) >= z sqrt(se_a^2 + se_b^2)``), and likewise
``contradicted``; so the chance that any of the K verdicts is wrong by sampling error alone is at
most ``FAMILY_ALPHA``. The report states the level used.

Comparison claims are judged with two metrics over steps 250-300: ``fluctuation`` (how much
each buffer moves) and ``spread_window`` (how far apart the buffers sit). Where the two give
different verdicts, the claim depends on the metric chosen, and the report says so.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from swarmsim.analysis.stats import Estimate, ci_separated

__all__ = [
    "CLAIMS",
    "COMPARABLE",
    "COMPARISON_METRICS",
    "FAMILY_ALPHA",
    "SETTLE_TOLERANCES",
    "Claim",
    "evaluate_claims",
    "judgment_level",
]

SUPPORTED = "supported"
CONTRADICTED = "contradicted"
UNRESOLVED = "unresolved"
#: A claim with a factor ("much better" = below half) whose direction may hold but whose
#: factor the intervals rule out.
WEAKER = "weaker than claimed"
#: Metrics the comparison claims are judged with.
COMPARISON_METRICS = ("fluctuation", "spread_window")
#: Spread tolerances (units of material) at which the time claims of case 1 are judged.
SETTLE_TOLERANCES = (1.0, 1.5, 2.0, 3.0)
#: "Comparable": a ratio within these bounds.
COMPARABLE = (2.0 / 3.0, 1.5)
#: Family-wise rate of any wrong "supported" or "contradicted" verdict, by sampling error alone,
#: over all judgments (Bonferroni).
FAMILY_ALPHA = 0.05


@dataclass(frozen=True)
class Claim:
    """One claim: ``kind`` in less | greater | comparable | about."""

    key: str
    text: str
    kind: str
    a: str
    b: str = ""
    factor: float = 1.0
    metric: str = ""  # fixed metric (time claims); empty: judged with COMPARISON_METRICS
    low: float = 0.0
    high: float = 0.0


CLAIMS: tuple[Claim, ...] = (
    Claim(
        "1-converges",
        "Case 1 converges after about 50 steps",
        "about",
        "1",
        metric="settling_step",
        low=35,
        high=75,
    ),
    Claim(
        "1-recovers",
        "Case 1 recovers from the disturbance by about step 200",
        "about",
        "1",
        metric="recovery_end",
        low=150,
        high=220,
    ),
    Claim(
        "2-1-large",
        "2-1 fluctuates with large amplitude (vs 2-2)",
        "greater",
        "2-1",
        "2-2",
        factor=2.0,
    ),
    Claim(
        "2-1-large-vs-2-3",
        "2-1 fluctuates with large amplitude (vs 2-3)",
        "greater",
        "2-1",
        "2-3",
        factor=2.0,
    ),
    Claim("2-2-consensus", "2-2 keeps consensus (comparable to case 1)", "comparable", "2-2", "1"),
    Claim("2-3-much-better-2-1", "2-3 is much better than 2-1", "less", "2-3", "2-1", factor=0.5),
    Claim("2-3-better-2-2", "2-3 is slightly better than 2-2", "less", "2-3", "2-2"),
    Claim("3-1-serious", "3-1 is very serious (worse than 2-1)", "greater", "3-1", "2-1"),
    Claim("3-2-better-3-1", "3-2 is better than 3-1", "less", "3-2", "3-1"),
    Claim("3-2-better-2-1", "3-2 is still better than 2-1", "less", "3-2", "2-1"),
    Claim("3-2-noticeable", "3-2's fluctuation is noticeable (above 2-2)", "greater", "3-2", "2-2"),
    Claim("3-3-comparable-2-3", "3-3 is almost comparable to 2-3", "comparable", "3-3", "2-3"),
    Claim("3-3-comparable-1", "3-3 is almost comparable to case 1", "comparable", "3-3", "1"),
)


def _scaled(e: Estimate, k: float) -> Estimate:
    return Estimate(e.mean * k, e.low * k, e.high * k, e.n, e.missing, e.confidence)


def _judge(claim: Claim, ea: Estimate, eb: Estimate | None) -> tuple[str, str]:
    """Verdict and the numbers behind it."""
    if claim.kind == "about":
        txt = f"{ea} (claim: in [{claim.low:g}, {claim.high:g}])"
        if not np.isfinite(ea.low):
            return UNRESOLVED, txt
        if claim.low <= ea.low and ea.high <= claim.high:
            return SUPPORTED, txt
        if ea.high < claim.low or ea.low > claim.high:
            return CONTRADICTED, txt
        return UNRESOLVED, txt
    assert eb is not None
    if claim.kind == "comparable":
        if not (eb.low > 0 and ea.low > 0):
            return UNRESOLVED, f"{ea} vs {eb}"
        lo, hi = ea.low / eb.high, ea.high / eb.low
        txt = f"{ea} vs {eb}; ratio {ea.mean / eb.mean:.3g} in [{lo:.3g}, {hi:.3g}]"
        if COMPARABLE[0] <= lo and hi <= COMPARABLE[1]:
            return SUPPORTED, txt
        if hi < COMPARABLE[0] or lo > COMPARABLE[1]:
            return CONTRADICTED, txt
        return UNRESOLVED, txt
    ref = _scaled(eb, claim.factor)
    scale = "" if claim.factor == 1 else f" x {claim.factor:g}"
    txt = f"{ea} vs {eb}{scale}"
    sep = ci_separated(ea, ref)
    want = -1 if claim.kind == "less" else 1
    if sep == want:
        return SUPPORTED, txt
    # Contradicted when A is separated from B itself on the wrong side (not only from B x factor).
    if ci_separated(ea, eb) == -want:
        return CONTRADICTED, txt
    # Resolved short of the factor (e.g. above B but surely not twice B): not "unresolved".
    if claim.factor != 1 and sep == -want:
        return WEAKER, txt
    return UNRESOLVED, txt


def judgment_level(judgments: int, family_alpha: float = FAMILY_ALPHA) -> float:
    """Confidence level of each interval when ``judgments`` verdicts share ``family_alpha``."""
    return 1.0 - family_alpha / max(int(judgments), 1)


def evaluate_claims(
    estimates: dict[str, dict[str, Estimate]],
    tolerances: dict[float, dict[str, dict[str, Estimate]]] | None = None,
    family_alpha: float = FAMILY_ALPHA,
) -> pd.DataFrame:
    """Judge every claim.

    ``estimates[case][metric]``: ensemble estimates per case (``"1"``, ``"2-1"``, ...);
    ``tolerances[tol][case][metric]``: the settling/recovery estimates at other spread
    tolerances, for the time claims. One row per (claim, metric or tolerance), with
    ``verdict`` and ``numbers``, plus ``overall`` per claim: the common verdict, or
    ``depends on the metric`` when the rows disagree. Every judgment uses intervals at
    :func:`judgment_level` (Bonferroni over all judgments at ``family_alpha``), given in the
    ``confidence`` column.
    """
    n_about = sum(c.kind == "about" for c in CLAIMS)
    k = n_about * len(tolerances or {}) + (len(CLAIMS) - n_about) * len(COMPARISON_METRICS)
    level = judgment_level(k, family_alpha)

    def lv(e: Estimate) -> Estimate:
        return e.at_level(level)

    rows = []
    for c in CLAIMS:
        if c.kind == "about":
            for tol, est in sorted((tolerances or {}).items()):
                v, txt = _judge(c, lv(est[c.a][c.metric]), None)
                rows.append(
                    {
                        "claim": c.key,
                        "text": c.text,
                        "judged_by": f"{c.metric} (tol {tol:g})",
                        "verdict": v,
                        "numbers": txt,
                    }
                )
            continue
        for metric in COMPARISON_METRICS:
            v, txt = _judge(c, lv(estimates[c.a][metric]), lv(estimates[c.b][metric]))
            rows.append(
                {"claim": c.key, "text": c.text, "judged_by": metric, "verdict": v, "numbers": txt}
            )
    frame = pd.DataFrame(rows)
    overall = {}
    for key, grp in frame.groupby("claim", sort=False):
        vs = set(grp["verdict"])
        overall[key] = vs.pop() if len(vs) == 1 else "depends on the metric"
    frame["overall"] = frame["claim"].map(overall)
    frame["confidence"] = level
    frame["judgments"] = len(frame)
    return frame
