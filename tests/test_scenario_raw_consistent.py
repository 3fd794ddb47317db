"""The analysis functions that change a scenario hand on one whose raw table says what its
fields say (``Scenario.with_overrides`` on it, or the rerun of its table, gives the same
scenario back), not a ``dataclasses.replace`` copy whose ``raw`` is the original's."""

from __future__ import annotations

import importlib

import numpy as np
import pytest

import swarmsim.vehicles
from swarmsim.aggregate import simulate_aggregate
from swarmsim.analysis import compare, sweep
from swarmsim.analysis.checks import calibration
from swarmsim.analysis.checks.montecarlo import montecarlo_check
from swarmsim.scenario import load_scenario
from swarmsim.theory import design

# the module, not the function swarmsim.analysis.checks exports under the same name
dc = importlib.import_module("swarmsim.analysis.checks.drift_checks")


class _Seen(Exception):
    """Stops the function under test once it handed a scenario on."""


def assert_consistent(sc):
    """``sc``'s raw table validates to ``sc`` itself."""
    again = sc.with_overrides({})
    assert again.steps == sc.steps and again.seed == sc.seed
    np.testing.assert_array_equal(again.factory.input_levels, sc.factory.input_levels)
    np.testing.assert_array_equal(again.factory.output_levels, sc.factory.output_levels)
    np.testing.assert_array_equal(again.transport.delays, sc.transport.delays)
    assert again.flows == sc.flows and again.disturbances == sc.disturbances
    assert again.vehicles == sc.vehicles
    assert again.control == sc.control


def _recorder(seen: list, stop: bool = False):
    def sim(scenario, replicates, seed=None, steps=None, detail=(), **kw):
        seen.append(scenario)
        if stop:
            raise _Seen
        return simulate_aggregate(scenario, replicates, seed=seed, steps=steps, detail=detail)

    return sim


@pytest.mark.parametrize("case", ["paper/case-1", "paper/case-2-3"])
def test_montecarlo_states_are_scenarios_of_their_own(case):
    sc = load_scenario(case)
    d = design(sc.factory, sc.control, sc.transport.delays)
    seen: list = []
    montecarlo_check(sc, d, simulator=_recorder(seen), replicates=50, states=2)
    assert len(seen) == 2
    for s in seen:
        assert s.steps == 1 and s.flows == () and s.disturbances == ()
        assert not np.array_equal(s.factory.input_levels, sc.factory.input_levels)
        assert_consistent(s)


def test_visited_states_come_from_a_consistent_quiet_scenario(monkeypatch):
    sc = load_scenario("paper/case-1")
    d = design(sc.factory, sc.control, sc.transport.delays)
    seen: list = []
    monkeypatch.setattr(dc, "simulate_aggregate", _recorder(seen))
    dc.largest_visited_drift(sc, d, "prop6")
    (quiet,) = seen
    assert quiet.flows == () and quiet.disturbances == () and sc.flows and sc.disturbances
    assert_consistent(quiet)


def test_half_dead_zone_defect_is_a_consistent_scenario():
    sc = load_scenario("paper/case-1")
    d = design(sc.factory, sc.control, sc.transport.delays)
    half = calibration.half_dead_zone(sc, d)
    np.testing.assert_allclose(half.control.delta, d.delta / 2)
    assert_consistent(half)


def test_compare_with_another_vehicles_table_is_consistent():
    sc = load_scenario("paper/case-1")
    seen: list = []
    with pytest.raises(_Seen):
        compare.compare_models(
            sc, 2, vehicles={"mode": "aggregate"}, simulate_vehicles=_recorder(seen, stop=True)
        )
    (veh,) = seen
    assert veh.vehicles == {"mode": "aggregate"}
    assert_consistent(veh)


def test_physical_sweep_variants_are_consistent(monkeypatch):
    sc = load_scenario("paper/case-1")
    seen: list = []
    monkeypatch.setattr(swarmsim.vehicles, "simulate_vehicles", _recorder(seen, stop=True))
    with pytest.raises(_Seen):
        sweep.physical_sweep(sc, 2, steps=5)
    (probe,) = seen
    assert probe.vehicles["mode"] == "physical"
    assert_consistent(probe)


def test_autonomous_dispatch_cases_and_runs_are_consistent(monkeypatch):
    ad = importlib.import_module("swarmsim.analysis.studies.autonomous_dispatch")
    seen: list = []
    monkeypatch.setattr(ad, "simulate_vehicles", _recorder(seen, stop=True))
    cases = ad.cases(large=False)
    for label, sc, _ in cases:
        assert_consistent(sc)
        for dispatch in ad.DISPATCH:
            with pytest.raises(_Seen):
                ad.replicate_rows(label, sc, dispatch, replicates=1, seed=0)
    assert len(seen) == 2 * len(cases)
    short = [sc for label, sc, _ in cases if label.endswith("fleet 12")]
    assert len(short) == 3 and all(sc.vehicles["fleet"] == 12 for sc in short)
    for sc in seen:
        assert sc.vehicles["mode"] == "physical" and sc.vehicles["dispatch"] in ad.DISPATCH
        assert_consistent(sc)
