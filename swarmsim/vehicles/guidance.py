"""Scalar building blocks of the route controllers and the PP sensors.

The vehicle level runs one SimPy process per route and per PP, so each evaluates the
controller on one number at a time. These helpers are the scalar forms of
:meth:`swarmsim.control.RouteControllers.guidance` (normalizer (33) with the dead zone) and
of the Prop. 8 compensator output ``y = C_1 x(t) + sum_j C_{j+1} u(t - d + j - 1)``;
tests check them against the vectorized originals.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable

from swarmsim.control.controller import RouteControllers
from swarmsim.theory.compensator import DelayCompensator

__all__ = ["LocalSensor", "route_guidance"]

_TWO_OVER_PI = 2.0 / math.pi


def route_guidance(controllers: RouteControllers, e: int) -> Callable[[float], float]:
    """The guidance ``u_c = f(L y_c)`` of route ``e`` (0-based) as a scalar function of ``y_c``
    (units of material), 0 inside the dead zone ``|y_c| < delta``."""
    gain = float(controllers.gain[e])
    delta = float(controllers.delta[e])
    name = controllers.normalizer
    if name == "arctan":

        def f(theta: float) -> float:
            return _TWO_OVER_PI * math.atan(theta)

    elif name == "tanh":
        f = math.tanh
    elif name == "linear":
        scale = 1.0 / float(controllers.theta_max)

        def f(theta: float) -> float:
            return min(1.0, max(-1.0, theta * scale))

    else:  # pragma: no cover - RouteControllers validated the name
        raise ValueError(f"normalizer = {name!r}")

    if delta > 0.0:

        def guidance(y: float) -> float:
            return 0.0 if abs(y) < delta else f(gain * y)

    else:

        def guidance(y: float) -> float:
            return f(gain * y)

    return guidance


class LocalSensor:
    """What PP ``i`` publishes to its routes' controllers each step.

    Without a compensator the sensor is the stock level itself, ``y = x^i(t)``. With the
    Prop. 8 compensator of nominal delay ``d`` it is ``y = C_1 x^i(t) + sum_{lag=1..d}
    C_{d-lag+2} u^i(t-lag)``, where ``u^i(t) = [units sent toward I^i at t; -(units sent out
    of O^i at t)]`` (signed: a virtual -1 counts -1). Only local data are used.
    """

    __slots__ = ("_coef", "_hist", "_x")

    def __init__(self, comp: DelayCompensator | None) -> None:
        if comp is None:
            self._x = (1.0, 0.0, 0.0, 1.0)
            self._coef: list[tuple[float, float, float, float]] = []
            self._hist: deque | None = None
            return
        c = comp.C_blocks
        self._x = tuple(float(v) for v in c[0].ravel())
        # self._coef[lag - 1] multiplies u(t - lag); C_{j+1} multiplies u(t - d + j - 1).
        self._coef = [
            tuple(float(v) for v in c[comp.d - lag + 1].ravel()) for lag in range(1, comp.d + 1)
        ]
        # Newest first: hist[0] = u(t-1). Before the run nothing was dispatched.
        self._hist = deque([(0.0, 0.0)] * comp.d, maxlen=comp.d)

    @property
    def compensated(self) -> bool:
        return self._hist is not None

    def read(self, xi: float, xo: float, u_prev: tuple[float, float]) -> tuple[float, float]:
        """``(y_I, y_O)`` at step t from ``x^i(t)`` and ``u^i(t-1)`` (pushed into the history)."""
        a, b, c, d = self._x
        yi = a * xi + b * xo
        yo = c * xi + d * xo
        hist = self._hist
        if hist is None:
            return yi, yo
        hist.appendleft(u_prev)
        for (a, b, c, d), (ui, uo) in zip(self._coef, hist, strict=True):
            yi += a * ui + b * uo
            yo += c * ui + d * uo
        return yi, yo
