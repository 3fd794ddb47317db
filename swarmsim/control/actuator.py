"""The stochastic transportation actuator T of eq. (8).

Given the controller output ``u_c`` in [-1, 1], the actuator emits ``+1`` with probability
``u_c`` when ``u_c >= 0``, ``-1`` with probability ``-u_c`` when ``u_c < 0``, and ``0``
otherwise. Hence ``E[u_a] = u_c`` and ``E[u_a^2] = |u_c|`` (NOTES.md).
"""

from __future__ import annotations

import numpy as np

__all__ = ["actuate", "actuator_moments"]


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
