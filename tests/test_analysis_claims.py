"""Judging the paper's claims: each verdict on both sides of its threshold, and the multiple-
testing level (Bonferroni) that bounds the family-wise rate of wrong verdicts."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from swarmsim.analysis.claims import (
    CLAIMS,
    COMPARISON_METRICS,
    FAMILY_ALPHA,
    SETTLE_TOLERANCES,
    Claim,
    _judge,
    evaluate_claims,
    judgment_level,
)
from swarmsim.analysis.stats import Estimate, mean_ci


def est(mean: float, half: float, n: int = 100) -> Estimate:
    return Estimate(mean, mean - half, mean + half, n)


GREATER2 = Claim("g", "A is much larger than B", "greater", "A", "B", factor=2.0)
LESS = Claim("l", "A is better than B", "less", "A", "B")
COMP = Claim("c", "A is comparable to B", "comparable", "A", "B")
ABOUT = Claim("a", "A settles at about 50", "about", "A", low=35, high=75)


@pytest.mark.parametrize(
    ("claim", "a", "b", "want"),
    [
        (GREATER2, est(5.0, 0.1), est(2.0, 0.1), "supported"),  # 5 > 2 x [1.9, 2.1]
        (GREATER2, est(3.0, 0.1), est(2.0, 0.1), "weaker than claimed"),  # above B, below 2B
        (GREATER2, est(1.0, 0.1), est(2.0, 0.1), "contradicted"),  # below B itself
        (GREATER2, est(4.0, 0.5), est(2.0, 0.1), "unresolved"),  # 2B = [3.8, 4.2] overlaps
        (LESS, est(1.0, 0.1), est(1.3, 0.1), "supported"),
        (LESS, est(1.0, 0.2), est(1.3, 0.2), "unresolved"),
        (LESS, est(1.6, 0.1), est(1.3, 0.1), "contradicted"),
        (COMP, est(1.2, 0.05), est(1.0, 0.05), "supported"),  # ratio in [1.05, 1.32]
        (COMP, est(1.6, 0.05), est(1.0, 0.05), "unresolved"),  # ratio in [1.48, 1.74]
        (COMP, est(2.0, 0.05), est(1.0, 0.05), "contradicted"),  # ratio in [1.86, 2.16]
        (ABOUT, est(50.0, 2.0), None, "supported"),
        (ABOUT, est(74.0, 2.0), None, "unresolved"),
        (ABOUT, est(27.0, 1.0), None, "contradicted"),
    ],
)
def test_judge_on_both_sides_of_each_threshold(claim, a, b, want):
    assert _judge(claim, a, b)[0] == want


def test_at_level_equals_the_interval_computed_from_the_data():
    rng = np.random.default_rng(3)
    x = rng.normal(4.0, 2.0, 50)
    for level in (0.8, 0.99, 0.9983):
        got = mean_ci(x).at_level(level)
        want = mean_ci(x, level)
        assert got.low == pytest.approx(want.low, rel=1e-12)
        assert got.high == pytest.approx(want.high, rel=1e-12)
    with pytest.raises(ValueError, match="confidence"):
        mean_ci(x).at_level(1.0)


CASES = sorted({c for cl in CLAIMS for c in (cl.a, cl.b) if c})
METRICS = (*COMPARISON_METRICS, "settling_step", "recovery_end")
N = 40
T95 = float(stats.t.ppf(0.975, N - 1))


def null_estimates(rng, se: dict[str, float]) -> dict[str, dict[str, Estimate]]:
    """Every case and metric with true mean 1.0 (each less/greater claim at or beyond its null
    boundary) and the given standard error per case: sample means drawn from N(1, se)."""
    out = {}
    for case in CASES:
        m = rng.normal(1.0, se[case], len(METRICS))
        h = T95 * se[case]
        out[case] = {
            k: Estimate(float(v), v - h, v + h, N) for k, v in zip(METRICS, m, strict=True)
        }
    return out


def wrong_support_rate(family_alpha: float, trials: int, seed: int) -> float:
    rng = np.random.default_rng(seed)
    kinds = {c.key: c.kind for c in CLAIMS}
    wrong = 0
    for _ in range(trials):
        # Unequal standard errors: where separated intervals come closest to a plain z test.
        se = np.exp(rng.uniform(np.log(0.001), np.log(1.0), len(CASES)))
        se = dict(zip(CASES, se, strict=True))
        e = null_estimates(rng, se)
        frame = evaluate_claims(e, {t: e for t in SETTLE_TOLERANCES}, family_alpha)
        comp = frame[frame.judged_by.isin(COMPARISON_METRICS)]
        sup = (comp.verdict == "supported") & comp.claim.map(kinds).isin(["less", "greater"])
        wrong += bool(sup.any())
    return wrong / trials


def test_family_wise_rate_of_wrong_verdicts_is_bounded():
    # Bonferroni bounds the rate of any wrong "supported" at FAMILY_ALPHA / 2 = 2.5%; with 200
    # trials, a true rate of 2.5% gives more than 5% with probability about 1% (binomial tail).
    assert wrong_support_rate(FAMILY_ALPHA, 200, seed=11) <= 0.05
    # Without the correction (each interval at 95%) the same ensembles are wrong far more often:
    # the test above can fail.
    k = 2 * len(SETTLE_TOLERANCES) + (len(CLAIMS) - 2) * len(COMPARISON_METRICS)
    assert wrong_support_rate(0.05 * k, 200, seed=11) > 0.06


def test_judgment_level_and_frame_columns():
    assert judgment_level(30) == pytest.approx(1 - FAMILY_ALPHA / 30)
    e = null_estimates(np.random.default_rng(0), dict.fromkeys(CASES, 0.1))
    frame = evaluate_claims(e, {t: e for t in SETTLE_TOLERANCES})
    k = len(frame)
    assert k == 2 * len(SETTLE_TOLERANCES) + (len(CLAIMS) - 2) * len(COMPARISON_METRICS)
    assert (frame.confidence == judgment_level(k)).all() and (frame.judgments == k).all()
