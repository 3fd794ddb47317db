"""``[vehicles] transit = {model = "trip", distribution = "geometric", ...}``: per-trip
transit times of the vehicle level from the shifted geometric of [transport] delays
(docs/delays.md), checked and drawn by the same code (``parse_delay_law``, ``DelayLaw.draw``).

The statistical tests run at a fixed seed with the false-alarm rate ALPHA of
test_delay_law.py, whose helpers they use; each is shown to reject a slightly different law.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats
from test_delay_law import ALPHA, arrival_z, chi_square_p, run_arrivals, table

from swarmsim.errors import ScenarioError
from swarmsim.scenario import parse_scenario
from swarmsim.scenario.delay_law import DelayLaw, default_geometric_max
from swarmsim.vehicles.transit import TransitModel

FIXED = 3  # the [transport] delay, which a transit model of its own overrides


def scenario(transit: dict, mode: str = "aggregate"):
    t = table(FIXED)
    t["vehicles"] = {"mode": mode, "transit": transit}
    sc = parse_scenario(t, "<t>")
    sc.vehicle_config()  # [vehicles] is the vehicle level's to check, as `swarmsim run` does
    return sc


def draws(sc, n: int = 100_000, seed: int = 11) -> tuple[np.ndarray, TransitModel]:
    model = TransitModel(sc, sc.vehicle_config(), np.random.default_rng(seed))
    out = np.array([model.trip(0) for _ in range(n)])
    assert np.all(out == np.rint(out))
    return out.astype(np.int64), model


@pytest.mark.parametrize(("low", "mean", "high"), [(1, 8.0, None), (0, 3.4, 7), (4, 6.5, 40)])
def test_trip_transits_follow_the_geometric_law(low, mean, high):
    transit = {"model": "trip", "distribution": "geometric", "min": low, "mean": mean}
    if high is not None:
        transit["max"] = high
    sc = scenario(transit)
    top = default_geometric_max(low, mean) if high is None else high
    law = DelayLaw.geometric(low, mean, top)
    got, model = draws(sc)
    assert got.min() >= low and got.max() <= top
    assert chi_square_p(got, law) > ALPHA
    assert abs(got.mean() - mean) < 5 * law.std / np.sqrt(got.size)  # the mean asked for
    # the longest trip sizes aggregate mode's pools and the automatic fleet
    assert list(model.max_steps) == [top] and model.longest() == [top]


def test_the_chi_square_rejects_a_slightly_different_law():
    got, _ = draws(scenario({"model": "trip", "distribution": "geometric", "min": 1, "mean": 8}))
    assert chi_square_p(got, DelayLaw.geometric(1, 8.3, default_geometric_max(1, 8.0))) < ALPHA


def test_the_vehicle_level_delivers_after_a_geometric_transit():
    """Aggregate mode, one unit dispatched every step: the arrivals follow ``P(D <= t)`` of
    the transit law, not the [transport] delay of 3 steps."""
    transit = {"model": "trip", "distribution": "geometric", "min": 2, "mean": 6, "max": 30}
    sc = scenario(transit)
    arr = run_arrivals(sc, "vehicle", 600)
    bound = stats.norm.isf(ALPHA / (2 * arr.shape[1]))
    assert np.abs(arrival_z(arr, DelayLaw.geometric(2, 6, 30))).max() < bound
    assert np.abs(arrival_z(arr, DelayLaw.geometric(3, 7, 31))).max() > bound  # one step off


def test_uniform_trips_are_drawn_as_before():
    plain, _ = draws(scenario({"model": "trip", "min": 3, "max": 9}), n=5000)
    named, _ = draws(
        scenario({"model": "trip", "distribution": "uniform", "min": 3, "max": 9}), n=5000
    )
    assert np.array_equal(plain, named)
    assert np.array_equal(plain, np.random.default_rng(11).integers(3, 10, 5000))


def test_the_summary_states_the_transit_law():
    sc = scenario({"model": "trip", "distribution": "geometric", "min": 2, "mean": 6}, "physical")
    d = sc.vehicle_config().to_dict()["transit"]
    assert d["model"] == "trip" and d["distribution"] == "geometric"
    assert d["min"] == 2 and d["max"] == default_geometric_max(2, 6.0)
    assert d["mean"] == pytest.approx(6.0) and 0 < d["truncated_mass"] < 1e-6
    assert "distribution" not in scenario({"model": "trip", "min": 2, "max": 4}).vehicle_config(
    ).to_dict()["transit"]  # fmt: skip


@pytest.mark.parametrize(
    ("transit", "key", "value", "allowed"),
    [
        ({"distribution": "geometric", "min": 2}, "vehicles.transit.mean", "<missing>",
         'required with distribution = "geometric"'),
        ({"distribution": "geometric", "min": 5, "mean": 4}, "vehicles.transit.mean", "4",
         "a finite number >= 5 (steps; >= min)"),
        ({"distribution": "geometric", "min": 2, "mean": 10, "max": 12}, "vehicles.transit.max",
         "12", "an integer above 2 mean - min = 18"),
        ({"distribution": "geometric", "min": 2, "mean": 10, "max": 1}, "vehicles.transit.max",
         "1", "an integer >= vehicles.transit.min = 2"),
        ({"distribution": "geometric", "mean": 4}, "vehicles.transit.min", "<missing>",
         "required key"),
        ({"distribution": "geometric", "min": -1, "mean": 4}, "vehicles.transit.min", "-1",
         "an integer number of control steps >= 0"),
        ({"distribution": "poisson", "min": 2, "mean": 4}, "vehicles.transit.distribution",
         "'poisson'", "'uniform', 'geometric'"),
        ({"min": 2, "max": 9, "mean": 4}, "vehicles.transit.mean", "4",
         'only allowed with distribution = "geometric"'),
        ({"distribution": "geometric", "min": 2, "mean": 1e6}, "vehicles.transit.mean",
         "1000000.0", "give vehicles.transit.max"),
    ],
)  # fmt: skip
def test_a_bad_trip_law_names_the_field_the_value_and_what_is_allowed(transit, key, value, allowed):
    with pytest.raises(ScenarioError) as err:
        scenario({"model": "trip", **transit})
    text = str(err.value)
    assert text.startswith("<t>: ") and f"{key} = {value}: " in text and allowed in text, text


def test_a_geometric_law_is_only_for_trip_transits():
    with pytest.raises(ScenarioError, match=r"vehicles\.transit\.distribution = 'geometric'"):
        scenario({"model": "route", "distribution": "geometric", "min": 2, "mean": 4})
