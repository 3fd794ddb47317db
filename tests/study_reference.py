"""A small independent simulation of the paper's cycle for the delay studies' tests.

Written from the model's definition (README "Conventions", docs/theory.md sections 4 and 6),
not from swarmsim's simulators: its own state layout, its own loop over steps, its own
random numbers, its own metrics. The dead zone comes from the closed forms of ``gamma_m``
((44), and ``1 / (2 (1 - h))`` without compensator); from swarmsim it takes only the
compensator's output map ``Cbar`` of (41), which is the design, not the simulation.
"""

from __future__ import annotations

import math

import numpy as np

from swarmsim.theory.compensator import DelayCompensator

N = 6
H = 0.1
GAIN = 0.75
X0_IN = np.array([15, 40, 30, 10, 5, 2], dtype=float)
X0_OUT = np.array([27, 25, 2, 15, 30, 17], dtype=float)
FLOW = 0.05
STEPS = 300
DISTURBANCE = (150, 3, -15.0)  # step, PP (0-based: PP 4), amount taken out of O^4


def dead_zone(nominal_delay: int) -> float:
    """``delta_min`` of (47) on the cycle: ``2 gamma_m`` (equal gains)."""
    if nominal_delay == 0:
        gamma = 1.0 / (2.0 * (1.0 - H))
    else:
        gamma = (3.0 + math.sqrt(1.0 + ((1.0 - 2.0 * H) ** nominal_delay - 1.0) ** 2)) / 4.0
    return 2.0 * gamma


def simulate(delay: int, nominal_delay: int, replicates: int, seed: int) -> np.ndarray:
    """``(R, T+1, 2N)`` levels ``[I^1, O^1, I^2, ...]`` of the cycle with every route's delay
    ``delay`` and the compensator at ``nominal_delay`` (0: Procedure 1, no compensator)."""
    rng = np.random.default_rng(seed)
    R = replicates
    xi = np.tile(X0_IN, (R, 1))
    xo = np.tile(X0_OUT, (R, 1))
    delta = dead_zone(nominal_delay)
    # Route e goes from PP e to PP e + 1 (mod N); sent[k] holds the dispatches of step t - k.
    pipeline = np.zeros((delay + 1, R, N))
    dn = nominal_delay
    if dn:
        cbar = DelayCompensator(H, dn).C_bar  # (2, 2 (dn + 1)) on [x; z_dn; ...; z_1]
        # u^i(t - k) = [units dispatched toward I^i; -(units sent out of O^i)], k = 1..dn
        hist = np.zeros((dn, R, N, 2))  # hist[k - 1] = u(t - k)
    out = np.empty((R, STEPS + 1, 2 * N))
    for t in range(STEPS + 1):
        if t == DISTURBANCE[0]:
            xo[:, DISTURBANCE[1]] += DISTURBANCE[2]
        out[:, t, 0::2] = xi
        out[:, t, 1::2] = xo
        if t == STEPS:
            break
        if dn:
            z = [hist[k - 1] for k in range(dn, 0, -1)]  # z_dn .. z_1
            aug = np.concatenate([np.stack([xi, xo], axis=-1), *z], axis=-1)  # (R, N, 2(dn+1))
            y = aug @ cbar.T
            y_in, y_out = y[..., 0], y[..., 1]
        else:
            y_in, y_out = xi, xo
        yc = y_out - np.roll(y_in, -1, axis=1)  # route e: O^e minus I^(e+1)
        uc = np.where(np.abs(yc) < delta, 0.0, (2.0 / math.pi) * np.arctan(GAIN * yc))
        ua = np.sign(uc) * (rng.random((R, N)) < np.abs(uc))
        production = H * (xi - xo)
        xi = xi - production
        xo = xo + production
        xi[:, 0] += FLOW
        xo[:, N - 1] -= FLOW
        xo = xo - ua
        pipeline = np.roll(pipeline, 1, axis=0)
        pipeline[0] = ua
        xi = xi + np.roll(pipeline[delay], 1, axis=1)  # route e - 1 feeds I^e
        if dn:
            hist = np.roll(hist, 1, axis=0)
            hist[0] = np.stack([np.roll(ua, 1, axis=1), -ua], axis=-1)
    return out


def fluctuation(levels: np.ndarray) -> np.ndarray:
    """Per replicate: temporal std (ddof 0) of each buffer over steps 250-300, mean over 12."""
    return levels[:, 250:301, :].std(axis=1).mean(axis=1)


def spread(levels: np.ndarray) -> np.ndarray:
    """Per replicate: std across the 12 buffers at each step, mean over steps 250-300."""
    return levels[:, 250:301, :].std(axis=2).mean(axis=1)


def mean_halfwidth(values: np.ndarray) -> tuple[float, float]:
    """Mean and the half-width of its 95% t interval."""
    from scipy import stats

    n = values.size
    return float(values.mean()), float(
        stats.t.ppf(0.975, n - 1) * values.std(ddof=1) / math.sqrt(n)
    )
