"""Run R replicates of the vehicle level, in this process or in a process pool."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from functools import partial

import numpy as np

from swarmsim.errors import ScenarioError
from swarmsim.processes import VEHICLE_PRELOAD, share_range
from swarmsim.rng import replicate_streams
from swarmsim.scenario.model import Scenario
from swarmsim.theory.design import Design, design
from swarmsim.vehicles.config import MAX_FLEET, VehicleConfig
from swarmsim.vehicles.replicate import STREAMS, ReplicateRun, run_replicate
from swarmsim.vehicles.result import VehicleResult
from swarmsim.vehicles.transit import TransitModel

__all__ = ["simulate_vehicles"]


def _run_chunk(
    scenario: Scenario,
    config: VehicleConfig,
    dsg: Design,
    seed: int,
    steps: int,
    first: int,
    count: int,
    detail: frozenset[int],
    delay_offset: int,
    progress: Callable[[int], None] | None = None,
) -> list[ReplicateRun]:
    streams = replicate_streams(seed, count, STREAMS, first=first)
    out = []
    for k, st in enumerate(streams):
        r = first + k
        out.append(run_replicate(scenario, config, dsg, steps, r, st, r in detail, delay_offset))
        if progress is not None:
            progress(steps)
    return out


def _check_auto_fleet(scenario: Scenario, config: VehicleConfig, delay_offset: int) -> None:
    """Refuse an automatic fleet (sum over routes of the longest transit + 1) above
    :data:`~swarmsim.vehicles.config.MAX_FLEET` before building it."""
    longest = TransitModel(scenario, config, np.random.default_rng(0), delay_offset).longest()
    # K vehicles per route and step of the longest trip (the swarm actuator's K candidates).
    per_step = scenario.transport.vehicles
    size = sum(per_step * (v + 1) for v in longest)
    if size > MAX_FLEET:
        raise ScenarioError(
            scenario.source,
            "vehicles.fleet",
            "auto",
            f"the automatic fleet would be {float(size):.3g} vehicles ({per_step} per step of "
            f"the longest trip, per route; longest {float(max(longest)):.3g} steps), above "
            f"{MAX_FLEET:,}: check "
            "vehicles.speed and the transit times, or give fleet (physical mode)",
        )


def simulate_vehicles(
    scenario: Scenario,
    replicates: int = 1,
    seed: int | None = None,
    steps: int | None = None,
    config: VehicleConfig | None = None,
    mode: str | None = None,
    fleet: int | None = None,
    detail: Sequence[int] = (0,),
    workers: int = 1,
    progress: Callable[[int], None] | None = None,
    *,
    first_replicate: int = 0,
    dispatch: str | None = None,
    _delay_offset: int = 0,
) -> VehicleResult:
    """Simulate ``replicates`` independent realizations of the vehicle level.

    Parameters
    ----------
    scenario:
        The scenario; its ``[vehicles]`` table is validated unless ``config`` is given.
    replicates, seed, steps:
        R, the root seed (default the scenario's) and T (default the scenario's). Replicate
        ``r`` uses child ``r`` of ``SeedSequence(seed)`` with the streams ``actuator``,
        ``transit``, ``fleet`` and ``breakdown``, so its result depends neither on R nor on
        ``workers``.
    config, mode, fleet, dispatch:
        The vehicle configuration, and overrides of its mode, fleet size and dispatch rule.
    detail:
        Replicates for which routes, positions and events are kept (ensemble indices).
    first_replicate:
        Ensemble index of the first replicate: the run computes replicates
        ``first_replicate .. first_replicate + replicates - 1``, the same ones, bit for bit,
        as a run of more replicates from 0 computes at those indices.
    workers:
        Processes computing replicates: this one and, for ``workers > 1``, a pool of
        ``workers - 1`` worker processes (started by a forkserver, never forked from this
        process: :mod:`swarmsim.processes`). This process runs replicates one at a time from
        the last one down, from the start (while the pool's workers start); the pool takes
        chunks from the front (:func:`swarmsim.processes.share_range`).
    progress:
        Called with the number of replicate-steps done since the last call.
    _delay_offset:
        Test hook, not for use: add this many steps to every transit, so that a test can
        show that the equivalence check notices a delay one step off.
    """
    seed, steps = scenario.run_parameters(seed, steps, replicates)
    if config is None:
        config = VehicleConfig.from_table(
            scenario.vehicles, source=scenario.source, factory=scenario.factory
        )
    config = config.with_overrides(mode=mode, fleet=fleet, dispatch=dispatch)
    requested = config.fleet
    if config.mode == "aggregate" or config.fleet is None:
        _check_auto_fleet(scenario, config, _delay_offset)
    dsg = design(
        scenario.factory, scenario.control, scenario.transport.delays, scenario.transport.vehicles
    )
    first = int(first_replicate)
    if first < 0:
        raise ValueError(f"first_replicate = {first_replicate!r} must be an integer >= 0")
    detail_set = frozenset(int(k) for k in detail if first <= int(k) < first + replicates)
    t0 = time.perf_counter()
    workers = max(1, min(int(workers), replicates))
    if workers == 1:
        runs = _run_chunk(
            scenario, config, dsg, seed, steps, first, replicates, detail_set, _delay_offset,
            progress,
        )  # fmt: skip
    else:
        slots: list[ReplicateRun | None] = [None] * replicates

        def keep(a: int, n: int, chunk: list[ReplicateRun]) -> None:
            slots[a - first : a - first + n] = chunk
            if progress is not None:
                progress(n * steps)

        task = partial(
            _run_chunk, scenario, config, dsg, seed, steps,
            detail=detail_set, delay_offset=_delay_offset,
        )  # fmt: skip
        share_range(task, first, replicates, workers, keep, preload=VEHICLE_PRELOAD)
        runs = slots  # every slot filled: share_range covers the range or raises
    wall = time.perf_counter() - t0
    return VehicleResult(
        scenario=scenario,
        config=config,
        design=dsg,
        seed=seed,
        steps=steps,
        levels=np.stack([r.levels for r in runs]),
        in_transit=np.stack([r.in_transit for r in runs]),
        external=np.stack([r.external for r in runs]),
        runs=runs,
        fleet_requested=requested if config.mode == "aggregate" else None,
        wall_s=wall,
    )
