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
from operator import mul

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

    __slots__ = ("_c", "_hi", "_ho", "_x")

    def __init__(self, comp: DelayCompensator | None) -> None:
        if comp is None:
            self._x = (1.0, 0.0, 0.0, 1.0)
            self._hi: deque | None = None
            self._ho: deque | None = None
            self._c: tuple = ()
            return
        c = comp.C_blocks
        d = comp.d
        self._x = tuple(float(v) for v in c[0].ravel())
        # Lag ``lag`` (u(t - lag), lag = 1..d) is multiplied by C_{d - lag + 2}, i.e.
        # C_blocks[d - lag + 1]; newest first, as the histories below.
        blocks = [c[d - lag + 1] for lag in range(1, d + 1)]
        # (y_I from u_I, y_O from u_I, y_I from u_O, y_O from u_O), per lag.
        self._c = tuple(tuple(float(b[a, k]) for b in blocks) for k in (0, 1) for a in (0, 1))
        # Before the run nothing was dispatched. Prop. 8's blocks only weigh the delayed
        # (input) part, so the output history is kept only when some weight needs it.
        self._hi = deque([0.0] * d, maxlen=d)
        self._ho = deque([0.0] * d, maxlen=d) if any(self._c[2]) or any(self._c[3]) else None

    @property
    def compensated(self) -> bool:
        return self._hi is not None

    def read(self, xi: float, xo: float, u_prev: tuple[float, float]) -> tuple[float, float]:
        """``(y_I, y_O)`` at step t from ``x^i(t)`` and ``u^i(t-1)`` (pushed into the history)."""
        a, b, c, d = self._x
        yi = a * xi + b * xo
        yo = c * xi + d * xo
        hi = self._hi
        if hi is None:
            return yi, yo
        hi.appendleft(u_prev[0])
        cii, coi, cio, coo = self._c
        yi += sum(map(mul, cii, hi))
        yo += sum(map(mul, coi, hi))
        ho = self._ho
        if ho is not None:
            ho.appendleft(u_prev[1])
            yi += sum(map(mul, cio, ho))
            yo += sum(map(mul, coo, ho))
        return yi, yo
