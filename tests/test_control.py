"""Normalizers (33-a/b/c), route controllers with the dead zone, the actuator (8), OSP (46)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from swarmsim.control import (
    NORMALIZERS,
    RouteControllers,
    actuate,
    actuator_moments,
    make_normalizer,
)
from swarmsim.control.spec import ControlSpec
from swarmsim.factory import Factory, cycle
from swarmsim.theory import design

#: False-alarm rate of each statistical test below (fixed seeds make them deterministic).
ALPHA = 1e-3
#: Two-sided normal quantile for ALPHA.
Z_ALPHA = stats.norm.isf(ALPHA / 2)
THETA_MAX = 2.0


def normalizer(name: str):
    return make_normalizer(name, THETA_MAX if name == "linear" else None)


# ---------------------------------------------------------------- normalizers
@pytest.mark.parametrize(
    "name, theta, expected",
    [
        ("arctan", 1.0, 0.5),  # (2/pi) * pi/4
        ("arctan", -1.0, -0.5),
        ("arctan", math.sqrt(3.0), 2.0 / 3.0),  # (2/pi) * pi/3
        ("arctan", 0.0, 0.0),
        ("tanh", math.log(2.0), 0.6),  # (2 - 1/2) / (2 + 1/2)
        ("tanh", -math.log(3.0), -0.8),  # (3 - 1/3) / (3 + 1/3)
        ("linear", 1.0, 0.5),  # theta / theta_max, theta_max = 2
        ("linear", -1.5, -0.75),
        ("linear", 2.0, 1.0),  # saturation at theta_max
        ("linear", 3.0, 1.0),
        ("linear", -40.0, -1.0),
    ],
)
def test_normalizer_values_by_hand(name, theta, expected):
    f = normalizer(name)
    assert f(np.array([theta]))[0] == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize("name", NORMALIZERS)
def test_normalizer_bounded_odd_monotone(name):
    f = normalizer(name)
    theta = np.concatenate([np.linspace(-50, 50, 20001), [-1e9, 1e9]])
    theta.sort()
    v = f(theta)
    assert np.all(np.abs(v) <= 1.0)
    np.testing.assert_allclose(f(-theta), -v, atol=0, rtol=0)
    assert np.all(np.diff(v) >= 0)
    core = np.linspace(-1.9, 1.9, 401)  # strictly increasing before saturation
    assert np.all(np.diff(f(core)) > 0)


@pytest.mark.parametrize("name", NORMALIZERS)
def test_normalizer_out_argument(name):
    f = normalizer(name)
    theta = np.linspace(-5, 5, 11)
    buf = theta.copy()
    res = f(buf, out=buf)
    assert res is buf
    np.testing.assert_array_equal(buf, f(theta))


@pytest.mark.parametrize("theta_max", [None, 0.0, -1.0, float("nan"), float("inf")])
def test_linear_needs_positive_theta_max(theta_max):
    with pytest.raises(ValueError, match="theta_max"):
        make_normalizer("linear", theta_max)


def test_unknown_normalizer():
    with pytest.raises(ValueError, match="sigmoid"):
        make_normalizer("sigmoid")


# ---------------------------------------------------------------- controllers
@pytest.mark.parametrize("name", NORMALIZERS)
def test_dead_zone_and_sign(name):
    delta = np.array([0.0, 0.5, 2.0])
    ctl = RouteControllers(name, gain=np.array([0.3, 1.0, 0.75]), delta=delta, theta_max=THETA_MAX)
    y = np.linspace(-6, 6, 2401)[:, None] * np.ones(3)
    y = np.vstack([y, [[0.5, 0.5, 2.0], [-0.5, -0.5, -2.0]]])  # exactly at the edges
    u = ctl.guidance(y)
    assert u.shape == y.shape
    in_zone = np.abs(y) < delta
    assert np.all(u[in_zone] == 0.0)
    nonzero_y = ~in_zone & (y != 0)
    assert np.all(np.sign(u[nonzero_y]) == np.sign(y[nonzero_y]))
    assert np.all(u[y == 0] == 0)
    assert np.all(np.abs(u) <= 1)
    # at |y| = delta the controller is already active (the zone is open)
    assert np.all(u[-2:, 1:] != 0)


def test_guidance_value_by_hand():
    ctl = RouteControllers("arctan", gain=[2.0, 2.0], delta=[0.2, 0.6])
    # theta = 2 * 0.5 = 1 -> (2/pi) atan(1) = 0.5; route 2 is inside its dead zone
    np.testing.assert_allclose(ctl.guidance(np.array([0.5, 0.5])), [0.5, 0.0], atol=1e-15)
    np.testing.assert_allclose(
        ctl.guidance(np.array([-0.5, -0.7])), [-0.5, -(2 / np.pi) * np.arctan(1.4)]
    )


@pytest.mark.parametrize("delta", [0.0, 1.5, [0.0, 1.0, 3.0, 0.2]])
def test_has_dead_zone_when_any_route_has_one(delta):
    ctl = RouteControllers("arctan", gain=np.full(4, 0.5), delta=np.broadcast_to(delta, (4,)))
    assert ctl.has_dead_zone == bool(np.any(np.asarray(delta) > 0))


@pytest.mark.parametrize(
    "gain, delta",
    [([0.0], [1.0]), ([-1.0], [1.0]), ([np.nan], [1.0]), ([1.0], [-0.1]), ([1.0], [np.inf])],
)
def test_controller_validation(gain, delta):
    with pytest.raises(ValueError):
        RouteControllers("arctan", gain=np.array(gain), delta=np.array(delta))


def test_control_spec_gain_per_route():
    np.testing.assert_array_equal(ControlSpec(gain=0.75).gain_per_route(3), [0.75, 0.75, 0.75])
    np.testing.assert_array_equal(ControlSpec(gain=(0.1, 0.2)).gain_per_route(2), [0.1, 0.2])
    with pytest.raises(ValueError):
        ControlSpec(gain=(0.1, 0.2)).gain_per_route(3)


# ---------------------------------------------------------------- actuator
def test_actuator_deterministic_cases():
    u_c = np.array([0.3, 0.3, -0.5, -0.5, 0.0, 1.0, -1.0])
    uni = np.array([0.29, 0.3, 0.49, 0.5, 0.0, 0.999, 0.999])
    np.testing.assert_array_equal(actuate(u_c, uni), [1, 0, -1, 0, 0, 1, -1])


def test_actuator_frequencies_match_guidance():
    """Binomial test per u_c at false-alarm ALPHA; the impossible sign never occurs."""
    u_values = np.array([0.0, 0.05, 0.3, 0.5, -0.7, -0.02, 1.0, -1.0])
    n = 100_000
    rng = np.random.default_rng(20261213)
    u_c = np.broadcast_to(u_values, (n, u_values.size))
    u_a = actuate(u_c, rng.random(u_c.shape))
    assert set(np.unique(u_a).tolist()) <= {-1.0, 0.0, 1.0}
    for k, u in enumerate(u_values):
        col = u_a[:, k]
        fired = int(np.count_nonzero(col))
        if u == 0:
            assert fired == 0
            continue
        assert np.all(col[col != 0] == np.sign(u))  # only sign(u_c) is ever emitted
        if abs(u) == 1:
            assert fired == n
            continue
        assert stats.binomtest(fired, n, abs(u)).pvalue > ALPHA


def test_actuator_chi_square_over_three_outcomes():
    # One route with u_c = 0.4 and one with -0.25: outcomes {-1, 0, +1} pooled with a
    # chi-square goodness-of-fit test (df = 2 for the non-degenerate pair).
    n = 60_000
    rng = np.random.default_rng(7)
    u_c = np.where(np.arange(2 * n) % 2 == 0, 0.4, -0.25)
    u_a = actuate(u_c, rng.random(u_c.size))
    observed = [np.sum(u_a == -1), np.sum(u_a == 0), np.sum(u_a == 1)]
    expected = [0.25 * n, 0.6 * n + 0.75 * n, 0.4 * n]
    assert stats.chisquare(observed, expected).pvalue > ALPHA


def test_actuator_moments_sample_and_exact():
    u_values = np.array([0.1, -0.35, 0.6, -0.9])
    n = 200_000
    rng = np.random.default_rng(11)
    u_a = actuate(np.broadcast_to(u_values, (n, 4)), rng.random((n, 4)))
    mean, mean_sq = actuator_moments(u_values)
    np.testing.assert_array_equal(mean, u_values)
    np.testing.assert_array_equal(mean_sq, np.abs(u_values))
    sd = np.sqrt(np.abs(u_values) - u_values**2)  # sd of u_a
    assert np.all(np.abs(u_a.mean(axis=0) - u_values) <= Z_ALPHA * sd / np.sqrt(n))
    # u_a^2 is Bernoulli(|u_c|)
    sd_sq = np.sqrt(np.abs(u_values) * (1 - np.abs(u_values)))
    assert np.all(np.abs((u_a**2).mean(axis=0) - np.abs(u_values)) <= Z_ALPHA * sd_sq / np.sqrt(n))


# ---------------------------------------------------------------- OSP (46)
def osp_violations(ctl: RouteControllers, delta: float, y: np.ndarray) -> np.ndarray:
    """y_c values where E[u_a y_c] >= delta E[u_a^2], i.e. u_c y_c >= delta |u_c|, fails."""
    u = ctl.guidance(np.broadcast_to(y[:, None], (y.size, ctl.gain.size)))
    mean, mean_sq = actuator_moments(u)
    bad = mean * y[:, None] < delta * mean_sq
    return y[bad.any(axis=1)]


@pytest.fixture(params=[("procedure1", None), ("procedure2", 5), ("procedure2", 12)])
def route_design(request):
    law, d_n = request.param
    f = Factory.from_graph(cycle(6), h=0.1, input_levels=0.0, output_levels=0.0)
    return design(f, ControlSpec(law=law, normalizer="arctan", gain=0.75, nominal_delay=d_n))


def test_designs_are_output_strictly_passive(route_design):
    delta = float(route_design.delta[0])
    assert delta > 0
    y = np.concatenate([np.linspace(-20 * delta, 20 * delta, 40001), [delta, -delta]])
    assert osp_violations(route_design.controllers, delta, y).size == 0


def test_osp_fails_without_dead_zone(route_design):
    delta = float(route_design.delta[0])
    ctl = route_design.controllers
    no_zone = RouteControllers(ctl.normalizer, ctl.gain, np.zeros_like(ctl.delta))
    y = np.linspace(-3 * delta, 3 * delta, 6001)
    bad = osp_violations(no_zone, delta, y)
    assert bad.size > 0 and np.all(np.abs(bad) < delta)


def test_osp_fails_for_index_above_dead_zone(route_design):
    delta = float(route_design.delta[0])
    y = np.linspace(-3 * delta, 3 * delta, 6001)
    bad = osp_violations(route_design.controllers, 1.2 * delta, y)
    assert bad.size > 0
    assert np.all((np.abs(bad) >= delta) & (np.abs(bad) < 1.2 * delta))
