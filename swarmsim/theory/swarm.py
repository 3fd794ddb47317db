"""The swarm actuator: K candidate vehicles per route, and the dead zone it needs (docs/theory.md, 9).

On a route with guidance ``u_c`` each of ``K`` candidate vehicles takes one unit independently
with probability ``|u_c| / K``, in the direction ``sign(u_c)``. The route moves
``u_a = sign(u_c) Bin(K, |u_c| / K)`` units, so ``E[u_a] = u_c`` as for the single actuator (8),
but ``E[u_a^2] = |u_c| + (1 - 1/K) u_c^2`` is larger. The OSP condition (46) with index ``delta``
then needs a dead zone wider than ``delta``: :func:`swarm_dead_zone`.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

__all__ = ["swarm_dead_zone", "swarm_moments", "swarm_osp_gap"]

#: Bisection steps of :func:`swarm_dead_zone`: the bracket ``[delta, delta (2 - 1/K)]`` shrinks
#: by 2^-80, far below float64 resolution, so the result is the sup to the last bits.
BISECTION_STEPS = 80


def _spread(vehicles: int | np.ndarray) -> np.ndarray:
    """``1 - 1/K`` for ``K >= 1`` vehicles (0 for the single actuator)."""
    k = np.asarray(vehicles)
    if not np.issubdtype(k.dtype, np.integer) or (k < 1).any():
        raise ValueError(f"vehicles must be integers >= 1, got {vehicles!r}")
    return 1.0 - 1.0 / k.astype(float)


def swarm_moments(u_c: np.ndarray, vehicles: int | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact ``(E[u_a], E[u_a^2])`` of the swarm actuator for guidance ``u_c`` in [-1, 1].

    ``E[u_a] = u_c`` and ``E[u_a^2] = |u_c| + (1 - 1/K) u_c^2`` (the variance of a binomial
    count ``K p (1 - p)`` with ``p = |u_c| / K``, plus the squared mean). ``K = 1`` gives the
    single actuator's ``(u_c, |u_c|)``.
    """
    u_c = np.asarray(u_c, dtype=float)
    return u_c.copy(), np.abs(u_c) + _spread(vehicles) * u_c**2


def swarm_osp_gap(
    y: np.ndarray,
    delta: float | np.ndarray,
    vehicles: int | np.ndarray,
    f: Callable[[np.ndarray], np.ndarray],
    gain: float | np.ndarray,
) -> np.ndarray:
    """``|y| - delta (1 + (1 - 1/K) f(L |y|))`` for imbalances ``y`` (units of material).

    Outside the dead zone (where ``u_c = f(L y) != 0``) condition (46),
    ``E[u_a y] - delta E[u_a^2] >= 0``, is ``|u_c|`` times this gap, so it holds exactly where
    the gap is ``>= 0``. ``f`` is the normalizer without its dead zone (odd, increasing, <= 1).
    """
    a = np.atleast_1d(np.abs(np.asarray(y, dtype=float)))
    return a - np.asarray(delta, dtype=float) * (1.0 + _spread(vehicles) * f(np.asarray(gain) * a))


def swarm_dead_zone(
    delta: float | np.ndarray,
    vehicles: int | np.ndarray,
    f: Callable[[np.ndarray], np.ndarray],
    gain: float | np.ndarray,
) -> np.ndarray:
    """The smallest dead zone ``w`` for which the swarm actuator is OSP with index ``delta``.

    ``w = sup { y >= 0 : y < delta (1 + (1 - 1/K) f(L y)) }`` (units of material), per route
    (arguments broadcast). Controllers that set ``u_c = 0`` for ``|y_c| < w`` meet (46) for
    every ``y_c``. Bounds: ``delta <= w <= delta (2 - 1/K)``; ``K = 1`` gives ``w = delta``
    exactly; as ``K -> inf``, ``w`` solves ``w = delta (1 + f(L w))``.

    The gap ``y - delta (1 + c f(L y))`` is convex in ``y >= 0`` for the concave normalizers of
    (33) (tanh, atan, linear saturated) and negative at ``y = delta`` whenever ``c f(L delta)
    > 0``, so it crosses zero once in the bracket and a bisection finds the sup. The value
    returned is the upper end of the final bracket: never below the true sup.
    """
    delta_arr = np.asarray(delta, dtype=float)
    if (delta_arr < 0).any() or not np.isfinite(delta_arr).all():
        raise ValueError(f"delta must be finite and >= 0, got {delta!r}")
    delta_b, c, gain_b = np.broadcast_arrays(delta_arr, _spread(vehicles), np.asarray(gain, float))
    shape = delta_b.shape
    # 1-d work arrays: normalizers are written for arrays (0-d inputs would come back as scalars).
    delta_b, c, gain_b = (np.atleast_1d(a).astype(float) for a in (delta_b, c, gain_b))
    lo = delta_b.copy()
    hi = delta_b * (1.0 + c)
    for _ in range(BISECTION_STEPS):
        mid = 0.5 * (lo + hi)
        inside = mid < delta_b * (1.0 + c * f(gain_b * mid))
        lo = np.where(inside, mid, lo)
        hi = np.where(inside, hi, mid)
    # K = 1 (c = 0) or delta = 0: the bracket is the single point w = delta.
    return np.where(c * delta_b == 0.0, delta_b, hi).reshape(shape)
