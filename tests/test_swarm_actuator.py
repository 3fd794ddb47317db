"""The swarm actuator: the scenario option, the design's dead zone, the aggregate model's draw.

The theory (moments, dead zone) is tested in tests/test_swarm_theory.py; here: what a user
reaches through ``[transport] actuator`` and ``[control] dead_zone``.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scenario_tables import cycle_toml
from scipy import stats

from swarmsim.aggregate import simulate_aggregate
from swarmsim.cli.main import main
from swarmsim.control.actuator import swarm_draw
from swarmsim.control.jit import swarm_draw_ufunc
from swarmsim.errors import ScenarioError
from swarmsim.scenario import load_scenario, parse_scenario
from swarmsim.scenario.limits import MAX_SWARM_VEHICLES
from swarmsim.theory.design import design
from swarmsim.theory.swarm import swarm_dead_zone

#: Family-wise false-alarm rate of the statistical tests in this file.
ALPHA = 1e-3
#: Mass balance must hold to this (units of material) at every step, as in test_aggregate.
MASS_TOL = 1e-9
SWARM_SIZES = [1, 2, 4, 16]


def swarm(k: int) -> dict:
    return {"model": "swarm", "vehicles": k}


def table(**transport) -> dict:
    return {
        "name": "t",
        "steps": 60,
        "seed": 5,
        "factory": {
            "topology": "cycle",
            "size": 4,
            "production_gain": 0.2,
            "input_levels": [3.0, 20.0, 9.0, 0.0],
            "output_levels": [25.0, 1.0, 14.0, 30.0],
        },
        "control": {"law": "procedure1", "normalizer": "arctan", "gain": 0.75},
        "transport": {"delay": 2, **transport},
        "flows": [{"pp": 1, "buffer": "input", "rate": 0.05}],
        "disturbances": [{"step": 30, "pp": 2, "buffer": "output", "amount": -4.0}],
    }


def design_of(sc):
    return design(sc.factory, sc.control, sc.transport.delays, sc.transport.vehicles)


# ---------------------------------------------------------------------- the scenario option
def test_default_is_the_single_actuator():
    sc = parse_scenario(table(), "<test>")
    assert (sc.transport.actuator, sc.transport.vehicles) == ("single", 1)
    for value in ("single", {"model": "single"}):
        sc = parse_scenario(table(actuator=value), "<test>")
        assert (sc.transport.actuator, sc.transport.vehicles) == ("single", 1)


def test_swarm_option_is_read():
    sc = parse_scenario(table(actuator=swarm(4)), "<test>")
    assert (sc.transport.actuator, sc.transport.vehicles) == ("swarm", 4)


@pytest.mark.parametrize(
    ("actuator", "key", "allowed"),
    [
        ("swarm", "transport.actuator", '"single", or a table'),
        (4, "transport.actuator", '"single", or a table'),
        ({"model": "crowd", "vehicles": 2}, "transport.actuator.model", "one of 'single'"),
        ({"vehicles": 2}, "transport.actuator.model", "required key"),
        ({"model": "swarm"}, "transport.actuator.vehicles", "required with model"),
        ({"model": "swarm", "vehicles": 0}, "transport.actuator.vehicles", "an integer in 1.."),
        ({"model": "swarm", "vehicles": 2.0}, "transport.actuator.vehicles", "an integer in"),
        ({"model": "swarm", "vehicles": True}, "transport.actuator.vehicles", "an integer in"),
        (
            {"model": "swarm", "vehicles": MAX_SWARM_VEHICLES + 1},
            "transport.actuator.vehicles",
            f"an integer in 1..{MAX_SWARM_VEHICLES}",
        ),
        ({"model": "single", "vehicles": 3}, "transport.actuator.vehicles", "only allowed"),
        ({"model": "swarm", "vehicles": 3, "k": 1}, "transport.actuator.k", "unknown key"),
    ],
)
def test_bad_actuator_is_one_line_naming_file_key_value(actuator, key, allowed):
    with pytest.raises(ScenarioError) as err:
        parse_scenario(table(actuator=actuator), "f.toml")
    msg = str(err.value)
    assert "\n" not in msg
    assert msg.startswith(f"f.toml: {key} = ")
    assert allowed in msg


def test_with_overrides_goes_through_the_same_validation():
    sc = load_scenario("paper/case-2-3")
    four = sc.with_overrides({"transport.actuator": swarm(4)})
    assert four.transport.vehicles == 4
    sixteen = four.with_overrides({"transport.actuator.vehicles": 16})
    assert (sixteen.transport.actuator, sixteen.transport.vehicles) == ("swarm", 16)
    with pytest.raises(ScenarioError, match=r"\(with overrides\): transport.actuator.vehicles = 0"):
        four.with_overrides({"transport.actuator.vehicles": 0})
    # a key inside a table the file does not have: the model is still required
    with pytest.raises(ScenarioError, match=r"transport.actuator.model = <missing>"):
        sc.with_overrides({"transport.actuator.vehicles": 4})


@pytest.mark.parametrize(
    ("control", "key"),
    [
        ({"dead_zone": -1.0}, "control.dead_zone"),
        ({"dead_zone": "wide"}, "control.dead_zone"),
        ({"dead_zone": [1.0, 2.0]}, "control.dead_zone"),
        ({"dead_zone": [1.0, 2.0, -3.0, 1.0]}, "control.dead_zone[3]"),
        ({"law": "consensus", "delta": "min", "dead_zone": 1.0}, "control.dead_zone"),
    ],
)
def test_bad_dead_zone_override(control, key):
    t = table()
    t["control"].update(control)
    with pytest.raises(ScenarioError) as err:
        parse_scenario(t, "f.toml")
    assert str(err.value).startswith(f"f.toml: {key} = ")


def test_readme_documents_the_options():
    from pathlib import Path

    readme = (Path(__file__).parents[1] / "README.md").read_text()
    assert 'actuator = { model = "swarm", vehicles = ' in readme
    assert "dead_zone = " in readme


# ---------------------------------------------------------------------- the design
def test_single_actuator_dead_zone_is_delta_exactly():
    for actuator in ("single", swarm(1)):
        dsg = design_of(parse_scenario(table(actuator=actuator), "<test>"))
        assert np.array_equal(dsg.dead_zone, dsg.delta)
        assert np.all(dsg.delta == dsg.delta_min)
        assert dsg.verdict == "stable"


@pytest.mark.parametrize("k", [2, 4, 16])
def test_swarm_dead_zone_is_derived_and_wider(k):
    dsg = design_of(parse_scenario(table(actuator=swarm(k)), "<test>"))
    assert np.all(dsg.delta == dsg.delta_min)  # delta keeps its meaning
    bare = dsg.controllers.f
    expected = swarm_dead_zone(dsg.delta, k, bare, dsg.controllers.gain)
    np.testing.assert_array_equal(dsg.dead_zone, expected)
    assert np.all(dsg.dead_zone > dsg.delta)
    assert dsg.verdict == "stable"
    # the network condition (47) is judged at delta, not at the wider dead zone
    single = design_of(parse_scenario(table(), "<test>"))
    assert dsg.margin == single.margin


def test_paper_case_2_3_dead_zones_match_the_worked_example():
    """docs/theory.md, 9: case 2-3 needs 2.862 (K = 2), 3.293 (K = 4), 3.632 (K = 16)."""
    sc = load_scenario("paper/case-2-3")
    for k, w in ((2, 2.862), (4, 3.293), (16, 3.632)):
        dsg = design_of(sc.with_overrides({"transport.actuator": swarm(k)}))
        assert dsg.dead_zone == pytest.approx([w] * 6, abs=5e-4)


def test_dead_zone_override_and_the_verdict():
    t = table(actuator=swarm(4))
    t["control"]["dead_zone"] = 50.0
    wide = design_of(parse_scenario(t, "<test>"))
    assert np.all(wide.dead_zone == 50.0) and wide.verdict == "stable"
    narrow = parse_scenario(t, "<test>").with_overrides(
        {"control.dead_zone": float(wide.delta_min)}
    )
    dsg = design_of(narrow)
    assert np.all(dsg.dead_zone == dsg.delta)  # the single vehicle's dead zone under K = 4
    assert not dsg.dead_zone_admissible.any()
    assert dsg.verdict == "violated"


def _toml(tmp_path, actuator_line: str, control_extra: str = "") -> str:
    path = tmp_path / "swarm.toml"
    path.write_text(
        cycle_toml(
            "swarm",
            [15, 40, 30],
            [27, 25, 2],
            0.75,
            0,
            control=control_extra,
            transport=actuator_line,
        )
    )
    return str(path)


def test_design_json_reports_delta_and_dead_zone(tmp_path, capsys):
    path = _toml(tmp_path, 'actuator = { model = "swarm", vehicles = 4 }')
    assert main(["design", path, "--json"]) == 0
    block = json.loads(capsys.readouterr().out)["design"]
    assert block["actuator"] == "swarm" and block["vehicles"] == 4
    assert len(block["delta"]) == len(block["dead_zone"]) == len(block["routes"]) == 3
    assert block["delta"] == pytest.approx([block["delta_min"]] * 3)
    assert all(w > d for w, d in zip(block["dead_zone"], block["delta"], strict=True))
    assert main(["design", path]) == 0
    text = capsys.readouterr().out
    assert "swarm of 4 vehicles per route" in text and "dead zone" in text
    assert "not OSP" not in text


def test_design_text_flags_a_too_narrow_dead_zone(tmp_path, capsys):
    path = _toml(tmp_path, 'actuator = { model = "swarm", vehicles = 4 }', "dead_zone = 1.0")
    assert main(["design", path]) == 0
    text = capsys.readouterr().out
    assert "verdict: violated" in text and "not OSP with this delta" in text


# ---------------------------------------------------------------------- the draw
def test_k1_draw_is_the_single_actuators_bit_for_bit():
    rng = np.random.default_rng(1)
    u = np.concatenate([rng.uniform(-1, 1, 4000), [0.0, -0.0, 1.0, -1.0, 0.5, -0.5]])
    w = np.concatenate(
        [rng.random(4000, dtype=np.float32).astype(float), [0.0, 0.0, 0.999, 0.0, 0.5, 0.5]]
    )
    old = (w < u).astype(float) - (w < -u)  # the draw of (8) the backends always made
    new = swarm_draw_ufunc()(u, w, 1)
    assert np.array_equal(new, old)
    assert not np.signbit(new[new == 0]).any()  # no -0.0 in the ledger
    assert [swarm_draw(float(a), float(b), 1) for a, b in zip(u, w, strict=True)] == old.tolist()


def test_single_and_swarm_of_one_run_identically():
    a = simulate_aggregate(parse_scenario(table(), "<test>"), replicates=8, detail=range(8))
    b = simulate_aggregate(
        parse_scenario(table(actuator=swarm(1)), "<test>"), replicates=8, detail=range(8)
    )
    assert np.array_equal(a.levels, b.levels) and np.array_equal(a.u_a, b.u_a)


@pytest.mark.parametrize("k", SWARM_SIZES)
@pytest.mark.parametrize("delay", [2, {"min": 0, "max": 3, "per": "trip"}], ids=["fixed", "trip"])
def test_backends_agree_bit_for_bit_and_mass_balances(k, delay):
    sc = parse_scenario(table(actuator=swarm(k), delay=delay), "<test>")
    a = simulate_aggregate(sc, replicates=12, seed=7, backend="compiled", detail=(0, 5))
    b = simulate_aggregate(sc, replicates=12, seed=7, backend="numpy", detail=(0, 5))
    np.testing.assert_array_equal(a.u_a, b.u_a)
    np.testing.assert_array_equal(a.levels, b.levels)
    np.testing.assert_array_equal(a.in_transit, b.in_transit)
    for res in (a, b):
        assert np.abs(res.mass_balance_error()).max() <= MASS_TOL
    moved = np.abs(a.u_a)
    assert moved.sum() > 0 and moved.max() <= k
    assert np.all(moved == np.round(moved))  # whole units
    assert np.all(np.sign(a.u_a) * np.sign(a.u_c) >= 0)  # in the guidance's direction


def test_procedure2_backends_agree_with_a_swarm():
    sc = load_scenario("paper/case-2-3").with_overrides({"transport.actuator": swarm(4)})
    a = simulate_aggregate(sc, replicates=6, seed=2, backend="compiled", detail=(0,))
    b = simulate_aggregate(sc, replicates=6, seed=2, backend="numpy", detail=(0,))
    np.testing.assert_array_equal(a.levels, b.levels)
    assert np.abs(a.u_a).max() >= 2  # several vehicles did move on one route in one step


@pytest.mark.parametrize("k", [2, 4, 16])
@pytest.mark.parametrize("u", [0.9, -0.35])
def test_counts_follow_the_binomial_law(k, u):
    """At one guidance, the counts drawn from the backends' float32 uniforms are Bin(K, |u|/K):
    Pearson's chi-square on the counts, the tail beyond the 1e-4 quantile pooled into one
    bin; family-wise false-alarm rate ALPHA over the 6 cases (Bonferroni)."""
    n = 200_000
    rng = np.random.default_rng(np.random.SeedSequence(12, spawn_key=(k, int(u < 0))))
    w = rng.random(n, dtype=np.float32).astype(float)
    counts = swarm_draw_ufunc()(np.full(n, u), w, k)
    assert np.all(np.sign(counts[counts != 0]) == np.sign(u))
    c = np.abs(counts).astype(int)
    law = stats.binom(k, abs(u) / k)
    top = int(law.ppf(1 - 1e-4))  # counts above are pooled (expected frequency >= 5)
    observed = np.bincount(np.minimum(c, top), minlength=top + 1)
    expected = n * np.append(law.pmf(np.arange(top)), law.sf(top - 1))
    assert observed.sum() == n and math.isclose(expected.sum(), n)
    p = stats.chisquare(observed, expected).pvalue
    assert p > ALPHA / 6
    # and the test can fail: the single actuator's counts are not Bin(K, |u|/K) for K > 1
    single = np.abs(swarm_draw_ufunc()(np.full(n, u), w, 1)).astype(int)
    wrong = np.bincount(np.minimum(single, top), minlength=top + 1)
    assert stats.chisquare(wrong, expected).pvalue < ALPHA / 6


def test_simulated_route_counts_follow_the_binomial_law():
    """Pooled over routes and steps of a run with K = 4: the number of route-steps that moved
    k units against the sum over those route-steps of P(Bin(4, |u_c|/4) = k) (a chi-square
    with heterogeneous cells: conservative), rate ALPHA."""
    sc = parse_scenario(table(actuator=swarm(4)), "<test>")
    res = simulate_aggregate(sc, replicates=400, seed=3, detail=range(400))
    u_c, u_a = res.u_c.ravel(), res.u_a.ravel()
    live = u_c != 0
    u_c, c = np.abs(u_c[live]), np.abs(u_a[live]).astype(int)
    assert live.sum() > 5_000
    pmf = stats.binom.pmf(np.arange(5)[:, None], 4, u_c[None, :] / 4)  # (5, n)
    expected = pmf.sum(axis=1)
    observed = np.bincount(c, minlength=5).astype(float)
    # pool the cells with few expected counts into the last one kept
    keep = int(np.flatnonzero(expected >= 5).max())
    expected = np.append(expected[:keep], expected[keep:].sum())
    observed = np.append(observed[:keep], observed[keep:].sum())
    assert stats.chisquare(observed, expected).pvalue > ALPHA


def test_vehicle_level_applies_the_dead_zone_derived_for_k():
    from swarmsim.vehicles.simulate import simulate_vehicles

    sc = parse_scenario(table(actuator=swarm(4)), "f.toml")
    res = simulate_vehicles(sc, replicates=1)
    np.testing.assert_array_equal(res.design.dead_zone, design_of(sc).dead_zone)
    assert (res.design.dead_zone > res.design.delta).all()  # wider than the OSP index
