"""Route transportation controllers C_T (paper Fig. 6).

Each route ``e`` maps its imbalance signal ``y_c^e`` to a guidance probability
``u_c^e = f(L_e * y_c^e)`` with a dead zone: ``u_c^e = 0`` when ``|y_c^e| < delta_e``.
With the dead zone the controller-actuator cascade is output strictly passive with
index ``delta_e`` (eq. 46, NOTES.md); without it (``delta_e = 0``) only passive.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarmsim.control.laws import normalizer_code
from swarmsim.control.normalizers import Normalizer, make_normalizer

__all__ = ["LAWS", "RouteControllers"]

#: Control laws: the paper's consensus algorithm [22] and Procedures 1 and 2.
LAWS = ("consensus", "procedure1", "procedure2")


@dataclass(frozen=True, eq=False)
class RouteControllers:
    """The controllers of all ``M`` routes, vectorized over the last axis.

    The law itself (normalizer, dead zone) is :func:`swarmsim.control.laws.guidance`; this
    class holds its parameters per route and applies it to arrays.

    Attributes
    ----------
    normalizer:
        Name of the normalizer (``arctan``, ``tanh``, ``linear``).
    gain:
        ``(M,)`` control gains ``L`` (1 / units of material).
    delta:
        ``(M,)`` dead-zone half-widths ``delta`` in units of material (0 = no dead zone).
    theta_max:
        Saturation threshold of the ``linear`` normalizer.
    """

    normalizer: str
    gain: np.ndarray
    delta: np.ndarray
    theta_max: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "gain", np.asarray(self.gain, dtype=float))
        object.__setattr__(self, "delta", np.asarray(self.delta, dtype=float))
        object.__setattr__(self, "_f", make_normalizer(self.normalizer, self.theta_max))
        if (self.gain <= 0).any() or not np.isfinite(self.gain).all():
            raise ValueError(f"control gains must be finite and > 0, got {self.gain}")
        if (self.delta < 0).any() or not np.isfinite(self.delta).all():
            raise ValueError(f"dead zones delta must be finite and >= 0, got {self.delta}")

    @property
    def f(self) -> Normalizer:
        """The normalizer function."""
        return self._f  # type: ignore[attr-defined]

    def guidance(self, y_c: np.ndarray) -> np.ndarray:
        """``u_c`` in [-1, 1] for imbalance signals ``y_c`` (``(..., M)``, units of material)."""
        from swarmsim.control.jit import guidance_ufunc  # numba loads on first use

        y_c = np.asarray(y_c, dtype=float)
        return guidance_ufunc()(y_c, self.gain, self.delta, self.kind, self.theta_arg)

    @property
    def kind(self) -> int:
        """The normalizer's code (:data:`swarmsim.control.laws.NORMALIZERS`)."""
        return normalizer_code(self.normalizer, self.theta_max)

    @property
    def theta_arg(self) -> float:
        """``theta_max`` as the compiled law takes it (1.0 where no normalizer reads it)."""
        return 1.0 if self.theta_max is None else float(self.theta_max)

    @property
    def has_dead_zone(self) -> bool:
        """True when any route has a dead zone (``delta > 0``)."""
        return bool((self.delta > 0).any())
