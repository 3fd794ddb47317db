"""The swarm actuator's moments and the dead zone it needs, checked against the binomial law itself.

The expected values are computed from ``scipy.stats.binom`` probabilities, not from the formulas
under test, and the dead zone is checked against a brute-force scan of condition (46).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from swarmsim.control.normalizers import make_normalizer
from swarmsim.theory.swarm import swarm_dead_zone, swarm_moments, swarm_osp_gap

KS = (1, 2, 4, 16)
NORMALIZERS = {
    "arctan": make_normalizer("arctan"),
    "tanh": make_normalizer("tanh"),
    "linear": make_normalizer("linear", theta_max=2.5),
}


def _binomial_osp(y: float, delta: float, k: int, f, gain: float) -> float:
    """``E[u_a y] - delta E[u_a^2]`` from the binomial pmf (no dead zone)."""
    u_c = float(f(np.array([gain * y]))[0])
    counts = np.arange(k + 1)
    pmf = stats.binom.pmf(counts, k, abs(u_c) / k)
    u_a = np.sign(u_c) * counts
    return float(pmf @ (u_a * y) - delta * (pmf @ u_a**2))


@pytest.mark.parametrize("k", KS)
def test_moments_are_the_binomial_ones(k: int) -> None:
    u_c = np.array([-1.0, -0.7, -1e-9, 0.0, 0.3, 0.999, 1.0])
    mean, second = swarm_moments(u_c, k)
    for u, m, s in zip(u_c, mean, second, strict=True):
        counts = np.arange(k + 1)
        pmf = stats.binom.pmf(counts, k, abs(u) / k)
        assert m == pytest.approx(np.sign(u) * (pmf @ counts), abs=1e-12)
        assert s == pytest.approx(pmf @ counts**2, abs=1e-12)


def test_single_vehicle_dead_zone_is_delta_exactly() -> None:
    delta = np.array([0.0, 0.37, 1.1111, 2.102498])
    w = swarm_dead_zone(delta, 1, NORMALIZERS["arctan"], 0.75)
    np.testing.assert_array_equal(w, delta)


def test_dead_zone_is_the_sup_of_the_violating_set() -> None:
    rng = np.random.default_rng(20261215)
    for _ in range(200):
        name = rng.choice(list(NORMALIZERS))
        f = NORMALIZERS[name]
        delta = float(rng.uniform(0.05, 4.0))
        gain = float(np.exp(rng.uniform(np.log(0.05), np.log(5.0))))
        k = int(rng.choice([2, 3, 4, 8, 16, 1000]))
        w = float(swarm_dead_zone(delta, k, f, gain))
        assert delta <= w <= delta * (2 - 1 / k) + 1e-12
        # Brute force: the largest y on a fine grid where (46) fails without a dead zone.
        grid = np.linspace(0.0, delta * (2 - 1 / k), 20001)
        failing = grid[swarm_osp_gap(grid, delta, k, f, gain) < 0]
        step = grid[1] - grid[0]
        assert failing.max() <= w + 1e-12
        assert w - failing.max() <= step + 1e-9


@pytest.mark.parametrize("k", (2, 4, 16))
@pytest.mark.parametrize("name", sorted(NORMALIZERS))
def test_osp_holds_outside_the_dead_zone_and_fails_just_inside(k: int, name: str) -> None:
    f, delta, gain = NORMALIZERS[name], 2.102498, 0.75
    w = float(swarm_dead_zone(delta, k, f, gain))
    for y in (w, w * 1.001, w * 1.5, 3 * w, 50.0):
        assert _binomial_osp(y, delta, k, f, gain) >= -1e-12
    # Just inside the derived dead zone the single-vehicle one (delta) would let u_c != 0,
    # and (46) fails there: the wider dead zone is needed, not only sufficient.
    assert _binomial_osp(w * 0.999, delta, k, f, gain) < 0
    assert _binomial_osp(0.5 * (delta + w), delta, k, f, gain) < 0


def test_many_vehicles_limit_solves_the_fixed_point() -> None:
    f, delta, gain = NORMALIZERS["tanh"], 1.5, 0.4
    w = float(swarm_dead_zone(delta, 10**9, f, gain))
    assert w == pytest.approx(delta * (1 + float(np.tanh(gain * w))), rel=1e-9)


def test_bad_arguments_are_refused() -> None:
    with pytest.raises(ValueError, match="vehicles"):
        swarm_moments(np.array([0.5]), 0)
    with pytest.raises(ValueError, match="delta"):
        swarm_dead_zone(-1.0, 4, NORMALIZERS["tanh"], 1.0)
