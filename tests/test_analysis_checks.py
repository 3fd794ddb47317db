"""Proposition checks: they hold on the paper's designs and fail where a bound is broken."""

from __future__ import annotations

import dataclasses
import json
import re

import numpy as np
import pytest

from swarmsim.aggregate import simulate_aggregate
from swarmsim.analysis.checks import (
    HOLDS,
    NOT_APPLICABLE,
    VIOLATED,
    CheckResult,
    applicability,
    drift_checks,
    local_check,
    montecarlo_check,
    network_check,
    osp_check,
    prop8_check,
    run_checks,
)
from swarmsim.analysis.checks.plant import route_plant
from swarmsim.cli.main import main
from swarmsim.scenario import load_scenario
from swarmsim.theory import design
from swarmsim.theory.drift import drift_compensated

COUNTER = "scenarios/counterexamples"


def dsg(name: str):
    sc = load_scenario(name)
    return sc, design(sc.factory, sc.control, sc.transport.delays)


def test_result_rejects_unknown_verdict_and_serializes():
    with pytest.raises(ValueError, match="passed"):
        CheckResult("x", "P", "passed", "r")
    r = CheckResult(
        "x", "P", VIOLATED, "r", -1.0, certificate={"v": np.float64(2.0), "a": np.arange(2)}
    )
    assert json.loads(json.dumps(r.to_dict()))["certificate"] == {"v": 2.0, "a": [0, 1]}
    assert r.to_pandas().loc[0, "verdict"] == VIOLATED


def test_osp_holds_at_the_dead_zone_and_fails_above_it():
    _, d = dsg("paper/case-1")
    ok = osp_check(d)
    assert ok.verdict == HOLDS and ok.margin >= 0
    # An index above the dead zone: just outside it u_c y_c < delta' |u_c|.
    bad = osp_check(d, index=2 * d.delta)
    assert bad.verdict == VIOLATED
    y = bad.violating_state["y_c"]
    assert d.delta[0] <= abs(y) < 2 * d.delta[0]
    assert bad.violating_state["value"] < 0


def test_osp_sampling_catches_a_wrong_actuator():
    _, d = dsg("paper/case-1")

    def fires_half_the_time(u_c, uniforms):  # ignores |u_c|: not the actuator (8)
        return np.sign(u_c) * (uniforms < 0.5)

    bad = osp_check(d, actuator=fires_half_the_time)
    assert bad.verdict == VIOLATED and "sampled actuator" in bad.reason
    assert bad.violating_state["pvalue"] <= bad.certificate["level"]


def test_network_condition_margin_is_delta_minus_two_gamma_on_the_cycle():
    _, d = dsg(f"{COUNTER}/procedure1-half-delta.toml")
    r = network_check(d)
    assert r.verdict == VIOLATED
    # Cycle, h = 0.1: B^T Gamma B = 2 gamma_m I = I / 0.9; margin = 0.5556 - 1/0.9.
    assert r.margin == pytest.approx(0.5556 - 1 / 0.9, abs=1e-9)
    assert network_check(dsg("paper/case-1")[1]).verdict == HOLDS


def test_star_with_cyclic_formula_violates_the_network_condition():
    _, d = dsg(f"{COUNTER}/star-cyclic-formula.toml")
    r = network_check(d)
    assert r.verdict == VIOLATED
    assert r.certificate["delta_min"] > r.certificate["cyclic_formula"] + 0.5
    assert r.violating_state["eigenvalue"] < 0


def test_local_and_prop8_certificates_hold_and_can_fail():
    _, d1 = dsg("paper/case-1")
    assert local_check(d1).verdict == HOLDS
    assert local_check(d1, gamma=0.9 * d1.gamma_m).verdict == VIOLATED
    assert prop8_check(d1).verdict == NOT_APPLICABLE
    _, d2 = dsg("paper/case-2-3")
    assert prop8_check(d2).verdict == HOLDS
    assert local_check(d2).verdict == NOT_APPLICABLE
    # A compensator whose output map is not Bbar^T Omega Abar: the certificate must fail.
    comp = d2.compensators[0]
    bad = type(comp)(comp.h, comp.d)
    bad.__dict__["C_bar"] = comp.C_bar + 0.1
    broken = dataclasses.replace(d2, compensators=(bad, *d2.compensators[1:]))
    r = prop8_check(broken)
    assert r.verdict == VIOLATED and r.violating_state["residual"] == pytest.approx(0.1)


@pytest.mark.parametrize(
    ("case", "na", "words"),
    [
        ("paper/case-2-2", ["prop6", "prop7", "prop9"], "no delay"),
        ("paper/case-2-1", ["prop6", "prop7", "prop9"], "only passive"),
        ("paper/case-3-3", ["prop6", "prop7", "prop9"], "designed for delay 12"),
        ("paper/case-1", ["prop9"], "Procedure 2"),
    ],
)
def test_not_applicable_with_the_reason(case, na, words):
    sc, d = dsg(case)
    app = applicability(sc, d)
    assert [k for k in ("prop6", "prop7", "prop9") if app[k] is not None] == na
    assert any(words in app[k] for k in na)


def test_drift_holds_on_case_1_at_ten_thousand_states():
    sc, d = dsg("paper/case-1")
    res = {r.name: r for r in drift_checks(sc, d)}
    for kind in ("visited", "random", "adversarial"):
        for p in ("prop6", "prop7"):
            assert res[f"{p}.{kind}"].verdict == HOLDS, res[f"{p}.{kind}"].reason
    assert res["prop7.random"].certificate["states"] >= 10_000
    assert res["prop9"].verdict == NOT_APPLICABLE


def test_drift_holds_on_case_2_3():
    sc, d = dsg("paper/case-2-3")
    res = {r.name: r for r in drift_checks(sc, d, random_states=3000)}
    assert all(res[f"prop9.{k}"].verdict == HOLDS for k in ("visited", "random", "adversarial"))


def test_route_plant_reproduces_prop9_when_delays_match():
    sc, d = dsg("paper/case-2-3")
    plant = route_plant(d, sc.transport.delays)
    rng = np.random.default_rng(5)
    x = rng.uniform(0, 40, (300, 12))
    x -= x.mean(axis=1, keepdims=True)
    s = plant.state(x, rng.integers(-1, 2, (300, plant.D, 6)))
    np.testing.assert_allclose(
        plant.drift(s), drift_compensated(d, (plant.G @ s.T).T, plant.system), atol=1e-9
    )


def run_cli(capsys, *args):
    status = main(["check", *args])
    return status, capsys.readouterr().out


@pytest.mark.parametrize(
    ("file", "violated"),
    [
        (
            "procedure1-half-delta",
            [
                "network",
                *(f"prop{p}.{k}" for p in (6, 7) for k in ("visited", "random", "adversarial")),
            ],
        ),
        (
            "procedure2-half-delta",
            ["network", "prop9.visited", "prop9.random", "prop9.adversarial"],
        ),
        (
            "procedure2-nominal-below-true",
            ["plant9.visited", "plant9.random", "plant9.adversarial"],
        ),
        ("star-cyclic-formula", ["network"]),
    ],
)
def test_counterexamples_are_reported_violated_with_a_state(capsys, file, violated):
    args = [f"{COUNTER}/{file}.toml", "--json", "--no-montecarlo", "--random-states", "3000"]
    extra_only = file == "procedure2-nominal-below-true"
    # The nominal-below-true counterexample breaks a hypothesis, not a bound: only the extra
    # robustness check fails, and only strict mode turns that into exit status 1.
    status, out = run_cli(capsys, *args, *(["--strict"] if extra_only else []))
    rep = json.loads(out)
    assert status == 1 and rep["exit_status"] == 1
    assert rep["verdict"] == (HOLDS if extra_only else VIOLATED)
    checks = {
        c["name"]: c for key in ("propositions", "extra_checks") for c in rep[key]
    }
    for name in violated:
        assert checks[name]["verdict"] == VIOLATED, name
        assert checks[name]["kind"] == ("extra" if name.startswith("plant") else "proposition")
        assert checks[name]["violating_state"], name
        if name.startswith(("prop", "plant")):
            assert checks[name]["violating_state"]["drift"] > 0
        if name in ("prop9.adversarial", "plant9.adversarial"):
            # A reachable state: every actuator output in the history is -1, 0 or +1.
            hist = [v for k, v in checks[name]["violating_state"].items() if k.startswith("a[t-")]
            assert hist and set(hist) <= {-1.0, 0.0, 1.0}
    if extra_only:
        assert rep["extra_verdict"] == VIOLATED and rep["certified_by"] == []
        assert (
            checks["prop9"]["verdict"] == NOT_APPLICABLE
            and "designed for delay 2, plant 5" in checks["prop9"]["reason"]
        )


def test_extra_check_is_labelled_and_sets_the_exit_status_only_when_strict():
    # Case 3-3 (d_n = 12, true delays 8-11): no proposition is violated, none certifies it,
    # and Prop. 9's storage function increases on the true plant (an extra check).
    sc = load_scenario("paper/case-3-3")
    rep = run_checks(sc, random_states=300, adversarial_starts=2, montecarlo=False)
    assert rep.exit_status == 0 and rep.verdict == HOLDS and rep.certified_by == []
    assert rep.extra_verdict == VIOLATED and all(r.extra for r in rep.extras)
    assert {r.name for r in rep.extras} == {
        f"plant9.{k}" for k in ("visited", "random", "adversarial")
    }
    text = rep.text()
    head = rep.headline()
    assert text.startswith(head)
    assert "not certified" in head and head.endswith("exit status 0")
    assert "does not change the exit status without --strict" in head
    props, extras = text[len(head) :].split("Extra robustness checks (not propositions")
    assert "plant9" not in props
    assert "[not applicable] Prop. 9 (49)" in props
    assert "unless --strict" in extras and "[   violated   ]" in extras
    assert "violating state for plant9.visited [extra]" in extras
    strict = dataclasses.replace(rep, strict=True)
    assert strict.exit_status == 1 and "strict mode" in strict.text()


def test_half_delta_drift_is_positive_by_a_clear_amount():
    # NOTES.md: with delta at half the bound, random states with positive drift exist.
    sc, d = dsg(f"{COUNTER}/procedure2-half-delta.toml")
    res = {r.name: r for r in drift_checks(sc, d, random_states=3000)}
    assert res["prop9.adversarial"].certificate["max_drift"] > 0.05


def test_paper_cases_exit_status(capsys):
    status, out = run_cli(capsys, "paper/case-1", "--no-montecarlo", "--random-states", "2000")
    assert status == 0 and "stability certified by Prop. 6, Prop. 7 (30)" in out
    assert "on the boundary of (47) (margin 0 to rounding): exit status 0" in out
    status, out = run_cli(capsys, "paper/case-2-2", "--no-montecarlo", "--random-states", "2000")
    assert status == 0 and "not applicable" in out  # never counted as passed, but not a failure
    assert "not certified" in out and "Extra robustness" not in out
    assert run_cli(capsys, "paper/case-2-1", "--no-montecarlo", "--random-states", "2000")[0] == 1


def test_usage_and_scenario_errors_exit_2(capsys, tmp_path):
    assert main(["check", "no/such-scenario"]) == 2
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nsteps = -3\n')
    assert main(["check", str(bad)]) == 2
    assert main(["check", "paper/case-1", "--random-states", "0"]) == 2
    assert main(["check", "paper/case-1", "--alpha", "1.5"]) == 2
    assert main(["check", "paper/case-1", "--adversarial-starts", "0"]) == 2


def test_montecarlo_agrees_with_the_simulator_and_catches_a_wrong_one():
    sc, d = dsg("paper/case-1")
    ok = montecarlo_check(sc, d, simulator=simulate_aggregate, replicates=1500, states=4)
    assert ok.verdict == HOLDS

    def wrong_gain(scenario, replicates, seed=None, steps=None, **kw):
        # A simulator whose controllers act twice as hard as the design says.
        spec = dataclasses.replace(scenario.control, gain=2 * float(scenario.control.gain))
        return simulate_aggregate(
            dataclasses.replace(scenario, control=spec), replicates, seed=seed, steps=steps
        )

    bad = montecarlo_check(sc, d, simulator=wrong_gain, replicates=1500, states=4)
    assert bad.verdict == VIOLATED and bad.violating_state is not None


def test_montecarlo_with_delay_and_compensator():
    sc, d = dsg("paper/case-2-3")
    r = montecarlo_check(sc, d, simulator=simulate_aggregate, replicates=1500, states=4)
    assert r.verdict == HOLDS, r.reason
    assert (
        montecarlo_check(*dsg("paper/case-2-2"), simulator=simulate_aggregate).verdict
        == NOT_APPLICABLE
    )


def test_montecarlo_from_the_vehicle_level():
    # The default simulator is the SimPy vehicle level in aggregate mode.
    sc, d = dsg("paper/case-1")
    r = montecarlo_check(sc, d, replicates=600, states=3)
    assert r.verdict == HOLDS and r.certificate["simulator"].startswith("vehicle level"), r.reason


def test_pp_without_inbound_routes_is_no_delay_mismatch():
    # custom-graph: PP 1 has no inbound route (fine); PP 4's inbound routes take 3 and 1 steps.
    sc, d = dsg("examples/custom-graph")
    reason = applicability(sc, d)["prop9"]
    assert "PP 4: designed for delay 3, plant [1, 3]" in reason and "PP 1" not in reason


# ------------------------------------------------------------------ report structure (issue 9 §1)
SELF_CHECKS = {"osp", "local", "prop8", "montecarlo"}


def test_self_checks_have_their_own_section_and_are_not_counted_as_propositions(capsys):
    rep = run_checks(
        load_scenario("paper/case-1"),
        random_states=500,
        adversarial_starts=1,
        simulator=simulate_aggregate,
        mc_replicates=300,
    )
    assert {r.name for r in rep.self_checks} == SELF_CHECKS
    assert not SELF_CHECKS & {r.name for r in rep.propositions}
    assert rep.counts()[HOLDS] == sum(r.holds for r in rep.propositions)
    head, *sections = rep.text().split("\n\n")
    props = next(s for s in sections if s.startswith("Proposition checks"))
    selfs = next(s for s in sections if s.startswith("Implementation self-checks"))
    assert "osp" not in props and "montecarlo" not in props and "KYP" not in props
    assert all(name in selfs for name in ("osp", "local", "prop8", "montecarlo"))
    assert "implementation self-checks: 3 pass, 0 fail, 1 not applicable" in head
    d = rep.to_dict()
    assert {c["name"] for c in d["self_checks"]} == SELF_CHECKS
    assert all(c["kind"] == "self-check" for c in d["self_checks"])
    assert all(c["kind"] == "proposition" for c in d["propositions"])
    assert d["alpha"] == 1e-3 and d["headline"] == rep.headline()
    # The sampled checks share alpha (Bonferroni): the family-wise rate is the report's alpha.
    assert rep["osp"].certificate["alpha"] + rep["montecarlo"].certificate["alpha"] == 1e-3


def test_checks_at_another_index_are_propositions_not_self_checks():
    _, d = dsg("paper/case-1")
    assert local_check(d).kind == "self-check" and osp_check(d).kind == "self-check"
    assert local_check(d, gamma=0.9 * d.gamma_m).kind == "proposition"
    assert osp_check(d, index=2 * d.delta).kind == "proposition"


def test_a_failing_self_check_sets_exit_status_1_and_says_why():
    sc, d = dsg("paper/case-1")
    rep = run_checks(sc, random_states=300, adversarial_starts=1, montecarlo=False)
    broken = osp_check(d, actuator=lambda u, r: np.sign(u) * (r < 0.5))
    bad = dataclasses.replace(
        rep, results=tuple(broken if r.name == "osp" else r for r in rep.results)
    )
    assert bad.verdict == HOLDS and bad.self_check_verdict == VIOLATED
    assert bad.exit_status == 1 and bad.certified_by == []
    assert "implementation self-check failed (osp)" in bad.headline()
    assert bad.headline().endswith("exit status 1")


def test_a_design_on_the_boundary_says_so():
    sc, d = dsg("paper/case-1")  # delta = "min": margin 0 exactly
    r = network_check(d)
    assert r.holds and r.margin_is_zero and r.reason.startswith("on the boundary of (47)")
    assert "margin +0" not in r.line()
    above = design(sc.factory, dataclasses.replace(sc.control, delta=1.5), sc.transport.delays)
    r2 = network_check(above)
    assert r2.holds and not r2.margin_is_zero and "boundary" not in r2.reason
    assert "margin +0.3889" in r2.line()


@pytest.mark.parametrize(
    ("target", "strict"),
    [
        ("paper/case-1", False),
        ("paper/case-2-1", False),
        ("paper/case-3-3", False),
        ("paper/case-3-3", True),
        (f"{COUNTER}/procedure2-nominal-below-true.toml", False),
        (f"{COUNTER}/procedure2-nominal-below-true.toml", True),
        (f"{COUNTER}/star-cyclic-formula.toml", True),
    ],
)
def test_headline_states_the_exit_status_really_returned(capsys, target, strict):
    args = [target, "--no-montecarlo", "--random-states", "300", "--adversarial-starts", "1"]
    args += ["--strict"] if strict else []
    status, out = run_cli(capsys, *args)
    headline = out.split("\n\n")[0]
    assert headline.endswith(f"exit status {status}"), headline
    assert len(re.findall(r"exit status \d", out)) == 1  # no other, contradicting, claim
    status_json, out_json = run_cli(capsys, *args, "--json")
    rep = json.loads(out_json)
    assert status_json == status == rep["exit_status"]
    assert rep["headline"].endswith(f"exit status {status}")
    if strict and "nominal-below" in target:
        assert status == 1 and "strict mode: extra robustness check violated" in headline


def test_design_and_run_say_on_the_boundary_not_margin_plus_zero(capsys, tmp_path):
    assert main(["design", "paper/case-1"]) == 0
    out = capsys.readouterr().out
    assert "verdict: stable, on the boundary of (47)" in out
    assert main(["run", "paper/case-1", "-R", "1", "--steps", "3", "--out", str(tmp_path / "r")]) == 0
    out = capsys.readouterr().out
    assert "on the boundary of (47)" in out and "margin +0.0000" not in out
    _, d = dsg("paper/case-1")
    assert d.on_boundary and d.to_dict()["on_boundary"] is True
    sc = load_scenario("paper/case-1")
    above = design(sc.factory, dataclasses.replace(sc.control, delta=1.2), sc.transport.delays)
    assert not above.on_boundary and above.verdict == "stable"
    assert not dsg(f"{COUNTER}/procedure1-half-delta.toml")[1].on_boundary  # violated, not 0
