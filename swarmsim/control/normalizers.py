"""Normalizers f(theta) of the transportation controller (paper eqs. 33-a/b/c).

A normalizer maps ``theta = L * y_c`` to a signed probability in [-1, 1]. The dead zone
of (33) (``f = 0`` when ``|theta| < L * delta``) is applied by the controller
(:mod:`swarmsim.control.controller`), not here, so that one normalizer serves every law.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

__all__ = ["NORMALIZERS", "Normalizer", "make_normalizer"]

Normalizer = Callable[[np.ndarray], np.ndarray]

NORMALIZERS = ("arctan", "tanh", "linear")

_TWO_OVER_PI = 2.0 / np.pi


def _arctan(theta: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """(33-b): (2 / pi) atan(theta)."""
    res = np.arctan(theta, out=out)
    res *= _TWO_OVER_PI
    return res


def _tanh(theta: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """(33-a): tanh(theta)."""
    return np.tanh(theta, out=out)


def make_normalizer(name: str, theta_max: float | None = None) -> Normalizer:
    """The normalizer called ``name`` (``arctan``, ``tanh`` or ``linear``).

    ``linear`` is (33-c): ``theta / theta_max`` saturated at +-1; it needs ``theta_max > 0``.
    The returned callable accepts an optional ``out=`` array for in-place evaluation.
    """
    if name == "arctan":
        return _arctan
    if name == "tanh":
        return _tanh
    if name == "linear":
        if theta_max is None or not np.isfinite(theta_max) or theta_max <= 0:
            raise ValueError(f"normalizer 'linear' needs theta_max > 0, got {theta_max!r}")
        scale = 1.0 / float(theta_max)

        def _linear(theta: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
            res = np.multiply(theta, scale, out=out)
            return np.clip(res, -1.0, 1.0, out=res)

        return _linear
    raise ValueError(f"normalizer = {name!r}: allowed are {', '.join(NORMALIZERS)}")
