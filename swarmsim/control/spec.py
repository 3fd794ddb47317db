"""What a scenario says about control, before the design procedure resolves it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ControlSpec"]


@dataclass(frozen=True)
class ControlSpec:
    """The ``[control]`` table of a scenario.

    Attributes
    ----------
    law:
        ``consensus`` (no dead zone, delta = 0), ``procedure1`` or ``procedure2``.
    normalizer:
        ``arctan`` (33-b), ``tanh`` (33-a) or ``linear`` (33-c, needs ``theta_max``).
    gain:
        Control gain ``L`` (1 / units of material): one number, or one per route.
    delta:
        ``"min"`` for the smallest dead zone the law admits, or a number (units of material),
        or one number per route. Ignored (forced to 0) for ``consensus``.
    theta_max:
        Saturation of the ``linear`` normalizer.
    nominal_delay:
        ``procedure2`` only: the compensator's nominal delay ``d_n`` in steps, one number or
        one per PP (0 = no compensator at that PP). ``None`` uses each PP's true inbound
        delay when that is fixed.
    dead_zone:
        ``None`` (the default): the controllers apply the smallest dead zone that makes the
        route OSP with index ``delta`` under the scenario's actuator (``delta`` itself for the
        single actuator, wider for a swarm; docs/theory.md, 9). A number (units of material),
        or one per route, overrides it (experiments and counterexamples).
    """

    law: str = "procedure1"
    normalizer: str = "arctan"
    gain: float | tuple[float, ...] = 0.3
    delta: str | float | tuple[float, ...] = "min"
    theta_max: float | None = None
    nominal_delay: int | tuple[int, ...] | None = None
    dead_zone: float | tuple[float, ...] | None = None

    def gain_per_route(self, m: int) -> np.ndarray:
        return np.broadcast_to(np.asarray(self.gain, dtype=float), (m,)).copy()
