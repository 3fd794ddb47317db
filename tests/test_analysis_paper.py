"""The paper's claims against ensembles of the seven cases (fast: 60 replicates; slow: 1000).

Each claim the ensembles support is asserted by separated confidence intervals (at the
Bonferroni level of analysis.claims, family-wise 5%); the claims whose verdict changes between
the fluctuation and the spread metric are asserted to do so.
"""

from __future__ import annotations

import re

import pandas as pd
import pytest

from swarmsim.analysis.paper import CASES, run_paper, write_paper
from swarmsim.analysis.stats import ci_separated
from swarmsim.cli.main import main

#: Supported by the fluctuation metric (temporal sd over steps 250-300).
BY_FLUCTUATION = [
    "2-1-large",
    "2-1-large-vs-2-3",
    "2-2-consensus",
    "2-3-much-better-2-1",
    "2-3-better-2-2",
    "3-1-serious",
    "3-2-better-3-1",
    "3-2-noticeable",
    "3-3-comparable-2-3",
    "3-3-comparable-1",
]
#: Contradicted by the spread metric: Procedure 2's wider dead zone freezes the levels further apart.
CONTRADICTED_BY_SPREAD = [
    "2-1-large-vs-2-3",
    "2-3-much-better-2-1",
    "2-3-better-2-2",
    "3-3-comparable-1",
]


def verdict(claims: pd.DataFrame, key: str, judged_by: str) -> str:
    row = claims[(claims.claim == key) & (claims.judged_by == judged_by)]
    assert len(row) == 1, (key, judged_by)
    return row.verdict.iloc[0]


def check_claims(res, extra_supported=()):
    c = res.claims
    for key in [*BY_FLUCTUATION, *extra_supported]:
        assert verdict(c, key, "fluctuation") == "supported", key
    for key in CONTRADICTED_BY_SPREAD:
        assert verdict(c, key, "spread_window") == "contradicted", key
        assert c[c.claim == key].overall.iloc[0] == "depends on the metric"
    assert verdict(c, "1-converges", "settling_step (tol 1.5)") == "supported"
    for tol in ("1", "1.5", "2", "3"):
        assert verdict(c, "1-recovers", f"recovery_end (tol {tol})") == "supported"


@pytest.fixture(scope="module")
def small():
    return run_paper(60, figures=False, checks=False)


def test_claims_fast(small):
    check_claims(small)


def test_separated_intervals_directly(small):
    # Independent of the claims table: the estimates themselves.
    e = {c: r.estimates for c, r in small.cases.items()}
    assert ci_separated(e["2-1"]["fluctuation"], e["2-2"]["fluctuation"]) == 1
    assert ci_separated(e["3-1"]["fluctuation"], e["2-1"]["fluctuation"]) == 1
    assert ci_separated(e["2-3"]["fluctuation"], e["2-2"]["fluctuation"]) == -1
    assert ci_separated(e["2-3"]["spread_window"], e["2-2"]["spread_window"]) == 1
    # No case drives a stock negative in more than a few steps on average.
    assert all(r.estimates["negative_steps"].mean < 1 for r in small.cases.values())


@pytest.mark.slow
def test_claims_with_1000_replicates():
    check_claims(run_paper(1000, figures=False, checks=False), extra_supported=["3-2-better-2-1"])


def test_write_paper_outputs(tmp_path):
    # Few replicates and a light check budget: this test is about the files and the report.
    res = run_paper(4, steps=300, check_options={"random_states": 300, "adversarial_starts": 2})
    write_paper(res, tmp_path)
    for name in ("fig9.png", "fig10.png", "fig11.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    table = pd.read_csv(tmp_path / "table1.csv", dtype={"case": str})
    assert list(table.case) == list(CASES)
    for m in ("fluctuation", "negative_steps", "mass_balance_error"):
        assert {f"{m}_mean", f"{m}_ci_low", f"{m}_ci_high"} <= set(table.columns)
    # Times to settle / recover: the fraction that did and the Kaplan-Meier median, no mean.
    for m in ("settling_step", "recovery"):
        assert {f"{m}_settled_fraction", f"{m}_median", f"{m}_median_ci_low"} <= set(table.columns)
        assert f"{m}_mean" not in table.columns
        assert table[f"{m}_settled_fraction"].between(0, 1).all()
    report = (tmp_path / "report.md").read_text()
    for text in res.claims.text.unique():
        assert text in report
    assert "depends on the metric" in report
    # The check summary separates the propositions from the extra check, per case.
    lines = {x.split(" (")[0]: x for x in report.splitlines() if x.startswith("- case ")}
    assert "propositions **holds** (exit 0), stability certified by Prop. 6" in lines["- case 1"]
    assert "propositions **violated** (exit 1), not certified" in lines["- case 2-1"]
    line33 = lines["- case 3-3"]
    assert "(exit 0), not certified" in line33 and "extra checks violated: plant9." in line33
    # Why 3-3 is not certified, in the checks' own words (the drawn delays differ from d_n).
    assert "designed for delay 12, plant" in report
    # The multiple-testing level of the claims is stated.
    k = int(res.claims.judgments.iloc[0])
    assert f"({k} judgments in all)" in report and "at most 5%" in report
    assert not list(tmp_path.glob(".*"))  # no temporary files left behind


def test_cli_paper_rejects_one_replicate(tmp_path):
    assert main(["paper", "--replicates", "1", "--out", str(tmp_path / "x")]) == 2
    assert not (tmp_path / "x").exists()


def test_mass_balance_holds_in_every_case(small):
    # The aggregate model conserves material (buffers + in transit) to rounding.
    for case, run in small.cases.items():
        assert run.per_replicate["mass_balance_error"].max() < 1e-9, case


def test_interpretive_sentence_is_borne_out_by_the_verdicts(small):
    # The report says "In 'A', 'B' ... the case with the wider dead zone ... the claim holds for
    # how much the levels move and not for how far apart they sit" only where this run's
    # verdicts and means say so.
    from swarmsim.analysis.claims import CLAIMS
    from swarmsim.analysis.paper_report import report_markdown

    text = report_markdown(small)
    line = next(x for x in text.splitlines() if "the case with the wider dead zone" in x)
    named = re.findall(r"'([^']+)'", line.split(" the case with the wider dead zone")[0])
    assert named  # at 60 replicates the ensembles resolve several such claims
    by_text = {c.text: c for c in CLAIMS}
    c = small.claims
    for t in named:
        claim = by_text[t]
        assert verdict(c, claim.key, "fluctuation") == "supported", t
        assert verdict(c, claim.key, "spread_window") != "supported", t
        a, b = small.cases[claim.a], small.cases[claim.b]
        wide, narrow = (a, b) if max(a.design["delta"]) > max(b.design["delta"]) else (b, a)
        assert wide.estimates["fluctuation"].mean < narrow.estimates["fluctuation"].mean
        assert wide.estimates["spread_window"].mean > narrow.estimates["spread_window"].mean
