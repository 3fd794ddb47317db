"""Is a simulated run numerically sound? Its levels finite and its mass balance held to rounding.

Material is conserved by both models: buffers plus material in transit equal the initial
stock plus flows plus disturbances at every step. In float64 this holds to rounding, a few
parts in 10^12 of the material in play over 10^5 steps (measured on the paper's case 2-3 at
1, 10^6 and 10^12 times its stock). A run that breaks it by more than :data:`BALANCE_RTOL`
of that material, whose levels overflowed to inf/NaN, or whose material grew beyond 2^53
units (where one dispatched unit is lost in rounding) did not compute what its scenario
says: :func:`balance_problem` says why, and ``swarmsim run`` refuses to write it.
"""

from __future__ import annotations

import numpy as np

__all__ = ["BALANCE_RTOL", "MAX_RESOLVED", "balance_problem", "material_bound"]

#: Largest mass-balance error accepted, relative to the largest total of |levels| of the run
#: (at least one unit).
BALANCE_RTOL = 1e-9
#: Levels looked at a time when the material in play is measured (8 MB of float64).
BLOCK_VALUES = 2**20
#: Largest total material, units, at which float64 still resolves a single unit (2^53).
MAX_RESOLVED = float(2**53)


def balance_problem(levels: np.ndarray, in_transit: np.ndarray, error: np.ndarray) -> str | None:
    """Why the run is not numerically sound, or None when it is.

    ``levels``: ``(R, T+1, 2N)`` stock levels; ``in_transit``: ``(R, T+1)`` material on the
    way; ``error``: ``(R, T+1)`` mass-balance error (all in units of material).
    """
    scale = 0.0
    span = max(1, BLOCK_VALUES // max(1, levels.shape[2]))
    for r, block in enumerate(levels):  # blocks of steps: no second array of the levels' size
        for s0 in range(0, block.shape[0], span):
            part = np.abs(block[s0 : s0 + span]).sum(axis=1) + np.abs(in_transit[r, s0 : s0 + span])
            if not np.isfinite(part).all():  # a NaN or inf anywhere in these steps
                t = s0 + int(np.flatnonzero(~np.isfinite(part))[0])
                return (
                    f"the state overflowed to inf/NaN (replicate {r}, step {t}); the scenario's "
                    "levels, flows or disturbances are too large for float64"
                )
            scale = max(scale, float(part.max(initial=0.0)))
    if scale > MAX_RESOLVED:
        return (
            f"the material in play reaches {scale:.3g} units, beyond 2^53 = {MAX_RESOLVED:.3g} "
            "where float64 no longer resolves one dispatched unit; scale the scenario's "
            "levels, flows and disturbances down"
        )
    worst = float(np.abs(error).max(initial=0.0))
    allowed = BALANCE_RTOL * max(1.0, scale)
    if not worst <= allowed:
        return (
            f"the mass balance is off by {worst:.3g} units, more than {allowed:.3g} "
            f"({BALANCE_RTOL:g} of the {scale:.3g} units in play): not rounding"
        )
    return None


def material_bound(scenario, steps: int) -> float:
    """An upper bound of the total |level| + |in transit| of any step of a run of ``steps``
    steps, units: the initial stock, every step's flows, every disturbance, and two units per
    route and step (a dispatch changes the sum of |levels| by at most 2)."""
    f = scenario.factory
    return float(
        np.abs(f.x0).sum()
        + steps * np.abs(scenario.flow_vector()).sum()
        + sum(abs(d.amount) for d in scenario.disturbances)
        + 2.0 * f.n_routes * steps
    )
