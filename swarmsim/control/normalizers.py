"""The normalizers f(theta) of (33) as array functions.

A normalizer maps ``theta = L * y_c`` to a signed probability in [-1, 1]. The definitions are
in :mod:`swarmsim.control.laws`; this module hands out their NumPy form (a numba ufunc built
from the same scalar code). The dead zone of (33) is the controller's
(:mod:`swarmsim.control.controller`), so that one normalizer serves every law.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from swarmsim.control.laws import NORMALIZERS, normalizer_code

__all__ = ["NORMALIZERS", "Normalizer", "make_normalizer"]

Normalizer = Callable[..., np.ndarray]


class _ArrayNormalizer:
    """``f(theta, out=None)``: normalizer ``kind`` on arrays (picklable, for worker processes)."""

    __slots__ = ("kind", "theta_max")

    def __init__(self, kind: int, theta_max: float) -> None:
        self.kind, self.theta_max = kind, theta_max

    def __call__(self, theta: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        from swarmsim.control.jit import normalize_ufunc  # numba loads on first use

        return normalize_ufunc()(self.kind, theta, self.theta_max, out=out)

    def __reduce__(self):
        return (_ArrayNormalizer, (self.kind, self.theta_max))


def make_normalizer(name: str, theta_max: float | None = None) -> Normalizer:
    """The normalizer called ``name`` (``arctan``, ``tanh`` or ``linear``) on arrays.

    ``linear`` is (33-c): ``theta / theta_max`` saturated at +-1; it needs ``theta_max > 0``.
    The returned callable ``f(theta, out=None)`` accepts an ``out=`` array for in-place
    evaluation.
    """
    kind = normalizer_code(name, theta_max)
    return _ArrayNormalizer(kind, float(theta_max) if theta_max is not None else 1.0)
