"""Drift checks probe states at the dead zones' edge, where a too-small delta shows first."""

from __future__ import annotations

import dataclasses

import numpy as np

from swarmsim.analysis.checks import VIOLATED, drift_checks
from swarmsim.analysis.checks.drift_checks import LEVEL_RANGE, boundary_levels, random_levels
from swarmsim.scenario import load_scenario
from swarmsim.theory import design

STAR = "counterexamples/star-cyclic-formula"


def test_boundary_levels_put_a_route_just_past_its_dead_zone() -> None:
    sc = load_scenario(STAR)
    d = design(sc.factory, sc.control, sc.transport.delays)
    rng = np.random.default_rng(3)
    x = boundary_levels(random_levels(500, sc.factory.n_buffers, rng), d, rng)
    assert ((x >= 0) & (x <= LEVEL_RANGE)).all()
    ratio = np.abs(-(sc.factory.B.T @ x.T).T) / d.controllers.delta
    top3 = -np.sort(-ratio, axis=1)[:, :3]
    # One of the three largest ratios is in [1, 1.05]: that route acts, barely.
    assert (((top3 >= 1.0) & (top3 <= 1.05 + 1e-12)).any(axis=1)).all()


def test_the_star_with_the_cyclic_formula_has_a_state_of_positive_drift() -> None:
    # (47) fails on the star; the drift checks now also find where the storage grows.
    sc = load_scenario(STAR)
    d = design(sc.factory, sc.control, sc.transport.delays)
    res = {r.name: r for r in drift_checks(sc, d)}
    assert res["prop7.random"].verdict == VIOLATED
    assert res["prop7.random"].violating_state["drift"] > 0


def test_the_star_at_delta_min_has_none() -> None:
    sc = load_scenario(STAR)
    sc = dataclasses.replace(sc, control=dataclasses.replace(sc.control, delta="min"))
    d = design(sc.factory, sc.control, sc.transport.delays)
    assert all(r.verdict != VIOLATED for r in drift_checks(sc, d))
