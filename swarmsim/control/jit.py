"""The laws of :mod:`swarmsim.control.laws` and the compensator output of
:mod:`swarmsim.theory.compensator`, compiled by numba from their one definition.

* Registered with ``numba.extending.register_jitable``, the plain functions become callable
  from compiled code: the aggregate step loop (:mod:`swarmsim.aggregate.kernel`) calls them
  and numba inlines them there (:data:`guidance`, :data:`compensator_output`, and
  :data:`compensator_output_lanes`, the same sums over a batch's replicates).
* :func:`guidance_ufunc` and :func:`normalize_ufunc` are NumPy ufuncs built from the same
  functions (``out=`` and ``where=`` work), for the array paths: the NumPy reference backend
  and :class:`~swarmsim.control.RouteControllers`, and the vehicle level's floors of many routes
  (:mod:`swarmsim.vehicles.floor`).

:data:`LAWS_DIGEST` fingerprints the defining source files: numba's cache notices edits to
the file of a cached function only, so the compiled step loop keys its cache on this digest
as well (an edited law is recompiled, never served stale from the cache).
"""

from __future__ import annotations

import hashlib
from functools import cache
from pathlib import Path

import numba
import numpy as np
from numba.extending import register_jitable

from swarmsim.control import actuator, laws
from swarmsim.theory import compensator

__all__ = [
    "LAWS_DIGEST",
    "compensator_output",
    "compensator_output_lanes",
    "guidance",
    "guidance_ufunc",
    "normalize_ufunc",
    "swarm_draw",
    "swarm_draw_ufunc",
]

for _f in (laws.atan, laws.normalize, compensator.weigh_levels, compensator.add_lag):
    register_jitable(inline="always")(_f)
#: The guidance of :func:`swarmsim.control.laws.guidance`, callable from compiled code.
guidance = register_jitable(inline="always")(laws.guidance)
#: The compensator output (41-a), callable from compiled code.
compensator_output = register_jitable(inline="always")(compensator.compensator_output)
#: The compensator output (41-a) of one PP over a batch's replicates, callable from compiled
#: code (lags outside, replicates inside; the same operations per element).
compensator_output_lanes = register_jitable(inline="always")(compensator.compensator_output_lanes)
#: The swarm actuator's draw, callable from compiled code.
swarm_draw = register_jitable(inline="always")(actuator.swarm_draw)

LAWS_DIGEST = hashlib.sha256(
    b"".join(Path(m.__file__).read_bytes() for m in (laws, compensator, actuator))
).hexdigest()


@cache
def guidance_ufunc() -> np.ufunc:
    """``u_c = guidance_ufunc(y, gain, delta, kind, theta_max)`` element-wise (a ufunc)."""
    return numba.vectorize(["float64(float64, float64, float64, int64, float64)"], cache=True)(
        laws.guidance
    )


@cache
def normalize_ufunc() -> np.ufunc:
    """``f = normalize_ufunc(kind, theta, theta_max)`` element-wise (a ufunc)."""
    return numba.vectorize(["float64(int64, float64, float64)"], cache=True)(laws.normalize)


@cache
def swarm_draw_ufunc() -> np.ufunc:
    """``u_a = swarm_draw_ufunc(u_c, w, vehicles)`` element-wise (a ufunc)."""
    return numba.vectorize(["float64(float64, float64, int64)"], cache=True)(actuator.swarm_draw)
