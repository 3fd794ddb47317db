"""Exact one-step drift (NOTES.md) against Monte Carlo, and its sign at and below the bound."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from swarmsim.control import actuate
from swarmsim.control.spec import ControlSpec
from swarmsim.factory import build_topology
from swarmsim.theory import design
from swarmsim.theory.drift import augmented_system, drift_compensated, drift_no_delay

#: False-alarm rate of each Monte Carlo comparison.
ALPHA = 1e-3
DRAWS = 200_000

LEVELS_I = [15, 40, 30, 10, 5, 2]
LEVELS_O = [27, 25, 2, 15, 30, 17]


def paper_cycle():
    return build_topology("cycle", 6, h=0.1, input_levels=LEVELS_I, output_levels=LEVELS_O)


def star():
    return build_topology(
        "star", 5, h=0.2, input_levels=[9, 1, 4, 0, 7], output_levels=[2, 8, 3, 6, 1]
    )


def _z(samples: np.ndarray, exact: float) -> float:
    return (samples.mean() - exact) / (samples.std(ddof=1) / np.sqrt(samples.size))


@pytest.mark.parametrize("factory", [paper_cycle, star], ids=["cycle", "star"])
@pytest.mark.parametrize("center", ["mean", "none"])
def test_no_delay_drift_matches_monte_carlo(factory, center):
    f = factory()
    dsg = design(f, ControlSpec("procedure1", gain=0.3, delta=0.4))
    rng = np.random.default_rng(7)
    x = f.x0 + rng.normal(0, 2, f.n_buffers)
    exact = drift_no_delay(dsg, x[None], center=center)[0]
    mu = dsg.controllers.guidance(-(f.B.T @ x))
    assert np.count_nonzero(mu) >= 2
    ua = actuate(np.broadcast_to(mu, (DRAWS, f.n_routes)), rng.random((DRAWS, f.n_routes)))
    nxt = (f.A @ x)[None] + (f.B @ ua.T).T
    c = x.mean() if center == "mean" else 0.0
    samples = 0.5 * ((nxt - c) ** 2).sum(axis=1) - 0.5 * ((x - c) ** 2).sum()
    z = _z(samples, exact)
    assert abs(z) < stats.norm.ppf(1 - ALPHA / 2), (exact, samples.mean())
    # a drift that ignored the actuator's variance (the diag(|mu|) - diag(mu^2) term) is rejected
    biased = exact - np.sum(np.abs(mu) - mu**2)
    assert abs(_z(samples, biased)) > stats.norm.ppf(1 - ALPHA / 2)


def test_compensated_drift_matches_monte_carlo():
    f = paper_cycle()
    dsg = design(f, ControlSpec("procedure2", gain=0.75, nominal_delay=3))
    sysm = augmented_system(dsg)
    rng = np.random.default_rng(3)
    x = f.x0 + rng.normal(0, 1, f.n_buffers)
    route_hist = rng.integers(-1, 2, size=(3, f.n_routes)).astype(float)
    u_hist = (f.B @ route_hist.T).T  # u(t-3), u(t-2), u(t-1) as stacked [u_I; u_O] per PP
    xbar = sysm.augment(x[None], u_hist[None])[0]
    exact = drift_compensated(dsg, xbar[None], sysm)[0]
    y = sysm.C_bar @ xbar
    mu = dsg.controllers.guidance(-(f.B.T @ y))
    assert np.count_nonzero(mu) >= 2
    ua = actuate(np.broadcast_to(mu, (DRAWS, f.n_routes)), rng.random((DRAWS, f.n_routes)))
    # the augmented plant (39), stepped block by block by hand: x+ = A x + B_I u(t-d) + B_O u,
    # z_d+ = z_{d-1}, ..., z_1+ = u(t)
    u_now = (f.B @ ua.T).T
    om = sysm.Omega.toarray()
    d = 3
    nxt = np.empty((DRAWS, sysm.size))
    for i in range(f.n_pp):
        o = int(sysm.offsets[i])
        a = f.A_blocks[i]
        xi = xbar[o : o + 2]
        z_d = xbar[o + 2 : o + 4]
        ui = u_now[:, 2 * i : 2 * i + 2]
        nxt[:, o : o + 2] = (
            a @ xi + np.array([z_d[0], 0.0]) + np.column_stack([np.zeros(DRAWS), ui[:, 1]])
        )
        for k in range(d - 1):
            nxt[:, o + 2 + 2 * k : o + 4 + 2 * k] = xbar[o + 4 + 2 * k : o + 6 + 2 * k]
        nxt[:, o + 2 * d : o + 2 * d + 2] = ui
    samples = 0.5 * np.einsum("bi,ij,bj->b", nxt, om, nxt) - 0.5 * xbar @ om @ xbar
    assert abs(_z(samples, exact)) < stats.norm.ppf(1 - ALPHA / 2), (exact, samples.mean())


def test_augment_uses_the_error_state_and_the_last_d_inputs():
    f = paper_cycle()
    dsg = design(f, ControlSpec("procedure2", gain=0.75, nominal_delay=2))
    sysm = augmented_system(dsg)
    x = np.arange(12.0)
    u_hist = np.stack([np.full(12, 9.0), np.full(12, 1.0), np.full(12, 2.0)])  # t-3, t-2, t-1
    xb = sysm.augment(x[None], u_hist[None])[0]
    assert sysm.size == 6 * 6
    np.testing.assert_allclose(xb[0:2], x[0:2] - x.mean())
    np.testing.assert_allclose(xb[2:4], [1.0, 1.0])  # z_2 = u(t-2)
    np.testing.assert_allclose(xb[4:6], [2.0, 2.0])  # z_1 = u(t-1)


def _random_states(f, count, scale, rng):
    return f.x0.mean() + rng.uniform(-scale, scale, size=(count, f.n_buffers))


@pytest.mark.parametrize("scale", [0.6, 2.0])
def test_procedure1_drift_sign_at_and_below_the_bound(scale):
    """Prop. 7 at delta_min: drift <= 0 at 20,000 random states; at half the bound the same
    search finds states with positive drift (NOTES.md saw about +0.43)."""
    f = paper_cycle()
    rng = np.random.default_rng(1)
    good = design(f, ControlSpec("procedure1", gain=0.75))
    bad = design(f, ControlSpec("procedure1", gain=0.75, delta=good.delta_min / 2))
    x = _random_states(f, 20_000, scale, rng)
    assert drift_no_delay(good, x).max() <= 1e-12
    assert drift_no_delay(bad, x).max() > 0.01


def test_procedure2_drift_sign_at_and_below_the_bound():
    f = paper_cycle()
    rng = np.random.default_rng(2)
    good = design(f, ControlSpec("procedure2", gain=0.75, nominal_delay=5))
    bad = design(f, ControlSpec("procedure2", gain=0.75, nominal_delay=5, delta=good.delta_min / 2))
    sysm = augmented_system(good)
    x = _random_states(f, 20_000, 0.6, rng)
    routes = rng.integers(-1, 2, size=(20_000, 5, f.n_routes)) * (
        rng.random((20_000, 5, f.n_routes)) < 0.3
    )
    u_hist = np.einsum("ie,bke->bki", f.B.toarray(), routes.astype(float))
    xb = sysm.augment(x, u_hist)
    assert drift_compensated(good, xb, sysm).max() <= 1e-12
    assert drift_compensated(bad, xb, augmented_system(bad)).max() > 0.01
