"""The stochastic transportation actuator T of eq. (8), and the swarm actuator.

Given the controller output ``u_c`` in [-1, 1], the actuator emits ``+1`` with probability
``u_c`` when ``u_c >= 0``, ``-1`` with probability ``-u_c`` when ``u_c < 0``, and ``0``
otherwise. Hence ``E[u_a] = u_c`` and ``E[u_a^2] = |u_c|`` (NOTES.md).

The swarm actuator (docs/theory.md, 9) moves ``sign(u_c) Bin(K, |u_c| / K)`` units: K
candidate vehicles each take a unit with probability ``|u_c| / K``. :func:`swarm_draw` is its
one definition, a plain scalar function (``math`` and arithmetic only) that numba compiles
into the aggregate step loop and vectorizes for the NumPy backend
(:mod:`swarmsim.control.jit`), like the guidance of :mod:`swarmsim.control.laws`.
"""

from __future__ import annotations

import numpy as np

__all__ = ["actuate", "actuator_moments", "swarm_draw"]


def swarm_draw(u: float, w: float, vehicles: int) -> float:
    """Units a route moves in one step: ``sign(u) Bin(K, |u| / K)`` at the uniform ``w``.

    ``u``: the guidance ``u_c`` in [-1, 1]; ``w``: the route's uniform in [0, 1) for this
    step (one per route and step, as for the single actuator); ``vehicles``: K >= 1.

    K = 1 is the actuator (8) as the backends have always drawn it: one unit when
    ``w < |u|``. For K >= 2 the count is the binomial law's inverse CDF at ``w``: the
    smallest k with ``w < P(count <= k)``, the pmf accumulated in float64 from
    ``(1 - p)^K`` upwards (``p = |u| / K <= 1 / K``, so that term is at least 1/4 and nothing
    underflows; the walk stops after count + 1 terms, a few on average since the mean is
    ``|u| <= 1``).
    """
    a = abs(u)
    if vehicles == 1:
        count = 1.0 if w < a else 0.0
    else:
        p = a / vehicles
        pmf = (1.0 - p) ** vehicles
        cdf = pmf
        k = 0
        ratio = p / (1.0 - p)
        while w >= cdf and k < vehicles:
            pmf *= ratio * (vehicles - k) / (k + 1)
            k += 1
            cdf += pmf
        count = float(k)
    if count == 0.0:
        return 0.0  # never -0.0: the ledger and the recorded u_a stay as for (8)
    return count if u > 0.0 else -count


def actuate(u_c: np.ndarray, uniforms: np.ndarray) -> np.ndarray:
    """One actuator draw per entry: ``sign(u_c)`` where ``uniforms < |u_c|``, else 0.

    ``uniforms`` are i.i.d. U[0, 1) of the same shape as ``u_c``. Returns float64 in {-1, 0, 1}.
    """
    fire = uniforms < np.abs(u_c)
    return np.sign(u_c) * fire


def actuator_moments(u_c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact ``(E[u_a], E[u_a^2]) = (u_c, |u_c|)``."""
    u_c = np.asarray(u_c, dtype=float)
    return u_c.copy(), np.abs(u_c)
