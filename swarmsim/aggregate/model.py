"""The aggregate discrete-time stochastic model of the paper, vectorized over replicates.

One step of replicate ``r`` (NOTES.md, eqs. 3, 8, 12, 34):

1. the controllers read ``y_c = -B^T x(t)`` (or, under ``procedure2``, ``-B^T y`` with ``y`` the
   output of each PP's delay compensator, built from local data only);
2. each route's actuator draws once: ``u_a in {-1, 0, +1}`` with ``E[u_a] = u_c``;
3. ``x(t+1) = A x(t) + flows - (dispatches out of O^s) + (arrivals at I^d)``, where a unit
   dispatched at step ``t`` on a route with delay ``d`` arrives in the update of step ``t + d``;
4. disturbances of step ``t + 1`` are added to ``x(t+1)``.

Two backends do this, with the same numbers for the same seed (tests hold them to each other
bit for bit): the compiled numba loop (:mod:`~swarmsim.aggregate.compiled`, the default; one
pass over each replicate's state per step, batches of replicates on every core) and the NumPy
reference (:mod:`~swarmsim.aggregate.reference`; whole-array steps over the replicate axis, no
Python loop over replicates or routes). Both precompute a
:class:`~swarmsim.aggregate.plan.StepPlan` and return an
:class:`~swarmsim.aggregate.result.AggregateResult` with ``(R, T+1, 2N)`` levels. Memory
is ``O(T N R + D N R + M)``: no dense ``2N x M`` matrix.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from swarmsim.aggregate.compiled import simulate_compiled, stream_compiled
from swarmsim.aggregate.plan import StepPlan
from swarmsim.aggregate.reference import simulate_numpy
from swarmsim.aggregate.result import AggregateResult, levels_frame
from swarmsim.rng import ReplicateSeeds, replicate_streams
from swarmsim.scenario.model import Scenario
from swarmsim.theory.design import Design, design

__all__ = [
    "STREAMS",
    "AggregateResult",
    "StreamedRun",
    "levels_frame",
    "simulate_aggregate",
    "stream_aggregate",
]

#: Named random streams of a replicate (swarmsim.rng): actuator draws, per-trip delays.
STREAMS = ("actuator", "delay")


def simulate_aggregate(
    scenario: Scenario,
    replicates: int = 1,
    seed: int | None = None,
    steps: int | None = None,
    *,
    detail: Sequence[int] = (0,),
    design_override: Design | None = None,
    backend: str = "compiled",
    threads: int | None = None,
    progress: Callable[[int], None] | None = None,
    first_replicate: int = 0,
) -> AggregateResult:
    """Simulate ``replicates`` independent realizations of the aggregate model.

    Parameters
    ----------
    scenario:
        The scenario (factory, control spec, delays, flows, disturbances).
    replicates:
        Number of replicates R.
    seed:
        Root seed (default: the scenario's). Replicate ``r`` uses child ``r`` of
        ``SeedSequence(seed)``, so its result does not depend on R, the backend or threads.
    first_replicate:
        Index of the first replicate simulated: the run computes replicates
        ``first_replicate .. first_replicate + replicates - 1`` of the ensemble. Runs of
        consecutive chunks concatenate bit for bit to the run of all of them at once (the
        sweep's tasks rely on this).
    steps:
        Number of control steps T (default: the scenario's).
    detail:
        Replicates whose ``u_c`` and ``u_a`` are kept (ensemble indices; those outside this
        chunk are ignored).
    design_override:
        Use this design instead of running the scenario's design procedure.
    backend:
        ``"compiled"`` (numba kernel, parallel over replicates; the default) or ``"numpy"``
        (the reference implementation the tests hold the kernel to).
    threads:
        Worker threads over blocks of replicates (default: numba's thread count for the
        compiled backend, see ``numba.set_num_threads``; two for the NumPy reference from
        1,024 replicates). The results do not depend on it.
    progress:
        Called with the number of replicate-steps done since the last call.
    """
    seed, steps = scenario.run_parameters(seed, steps, replicates)
    if backend not in ("compiled", "numpy"):
        raise ValueError(f"backend = {backend!r}: allowed are 'compiled', 'numpy'")
    first = _first_replicate(first_replicate)
    detail = tuple(sorted({int(k) for k in detail if first <= int(k) < first + replicates}))
    dsg = design_override or _design(scenario)
    kern = StepPlan(scenario, dsg, steps)
    m = scenario.factory.n_routes
    u_c = np.zeros((len(detail), steps, m))
    u_a = np.zeros_like(u_c)
    names = STREAMS if kern.trip_delays else STREAMS[:1]
    local = tuple(k - first for k in detail)  # the backends number the chunk's rows from 0
    t0 = time.perf_counter()
    if backend == "numpy":
        streams = replicate_streams(seed, replicates, names, first=first)
        levels, transit = simulate_numpy(
            kern, scenario, streams, local, u_c, u_a, threads, progress
        )
    else:
        seeds = ReplicateSeeds(seed, replicates, names, first=first)
        levels, transit = simulate_compiled(
            kern, scenario, seeds, replicates, local, u_c, u_a, progress, threads
        )
    wall = time.perf_counter() - t0
    return AggregateResult(
        scenario=scenario,
        design=dsg,
        seed=seed,
        levels=levels,
        in_transit=transit,
        detail=detail,
        u_c=u_c,
        u_a=u_a,
        route_delays=scenario.transport.delays.copy(),
        wall_s=wall,
        backend=backend,
        first_replicate=first,
    )


def _first_replicate(value: int) -> int:
    first = int(value)
    if first < 0:
        raise ValueError(f"first_replicate = {value!r} must be an integer >= 0")
    return first


def _design(scenario: Scenario) -> Design:
    """The scenario's design procedure, run on its factory, control and transport."""
    tr = scenario.transport
    return design(scenario.factory, scenario.control, tr.delays, tr.vehicles)


@dataclass(frozen=True)
class StreamedRun:
    """What :func:`stream_aggregate` returns (the levels went to its callback).

    ``design``: the design run; ``seed``, ``steps``: the run's root seed and T;
    ``first_replicate``, ``replicates``: the ensemble indices covered; ``wall_s``: wall time of
    the simulation and the callbacks, seconds.
    """

    scenario: Scenario
    design: Design
    seed: int
    steps: int
    first_replicate: int
    replicates: int
    wall_s: float


def stream_aggregate(
    scenario: Scenario,
    replicates: int,
    seed: int | None = None,
    steps: int | None = None,
    *,
    first_replicate: int = 0,
    on_batch: Callable[[int, np.ndarray, np.ndarray], object],
    threads: int | None = None,
    progress: Callable[[int], None] | None = None,
    design_override: Design | None = None,
) -> StreamedRun:
    """Simulate like :func:`simulate_aggregate` (compiled backend), handing the replicates to
    ``on_batch`` batch by batch instead of returning an ``(R, T+1, 2N)`` array.

    The replicates are those of ``simulate_aggregate`` with the same arguments, bit for bit.
    Batches are the consecutive ranges of
    :data:`~swarmsim.aggregate.compiled.STREAM_BATCH` (64) replicates from
    ``first_replicate`` (the last one shorter), the same on any number of threads. Each worker
    thread steps one batch into buffers of its own and then calls
    ``on_batch(first, levels, transit)`` on that thread:

    * ``first``: the ensemble index of the batch's first replicate;
    * ``levels``: ``(b, T+1, 2N)`` float64, C-contiguous, the stock levels (units of
      material), input and output buffer interleaved per PP as in ``simulate_aggregate``;
    * ``transit``: ``(b, T+1)`` float64, the units in transit.

    The arrays are overwritten by the thread's next batch once the callback returns: copy what
    is kept. Callbacks run concurrently on several threads. An exception raised by a callback
    ends the run (the batches not started are dropped) and is raised here.
    ``progress`` is called with the replicate-steps done since its last call.
    """
    seed, steps = scenario.run_parameters(seed, steps, replicates)
    first = _first_replicate(first_replicate)
    if not callable(on_batch):
        raise TypeError(f"on_batch = {on_batch!r} must be callable(first, levels, transit)")
    dsg = design_override or _design(scenario)
    kern = StepPlan(scenario, dsg, steps)
    names = STREAMS if kern.trip_delays else STREAMS[:1]
    seeds = ReplicateSeeds(seed, replicates, names, first=first)  # bad indices raise here
    t0 = time.perf_counter()
    stream_compiled(kern, scenario, seeds, first, replicates, on_batch, progress, threads)
    return StreamedRun(
        scenario=scenario,
        design=dsg,
        seed=seed,
        steps=steps,
        first_replicate=first,
        replicates=int(replicates),
        wall_s=time.perf_counter() - t0,
    )
