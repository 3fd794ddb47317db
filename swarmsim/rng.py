"""Random-number convention: one seed determines a run.

A run's root is ``numpy.random.SeedSequence(seed)``. It is spawned into one child per
replicate, and each replicate's child into one child per named stream (e.g. ``actuator``,
``delay``, ``fleet``). Replicate ``r`` therefore draws the same numbers whatever the number
of replicates or the executor. The global NumPy RNG is never used.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["replicate_seeds", "replicate_streams", "scenario_stream"]


def _child(seed: int, key: tuple[int, ...]) -> np.random.SeedSequence:
    """The ``SeedSequence`` that ``SeedSequence(seed).spawn`` (repeated) gives at ``key``.

    ``SeedSequence(seed).spawn(n)[r]`` is ``SeedSequence(seed, spawn_key=(r,))`` and its
    ``spawn(k)[j]`` is ``SeedSequence(seed, spawn_key=(r, j))`` (NumPy's documented spawn
    rule), so building the leaf directly gives the same numbers without making the
    intermediate per-replicate sequences: about a third of the seeding time at R = 10,000.
    """
    return np.random.SeedSequence(int(seed), spawn_key=key)


def replicate_seeds(seed: int, replicates: int) -> list[np.random.SeedSequence]:
    """One ``SeedSequence`` child per replicate (child ``r`` of ``SeedSequence(seed)``)."""
    if replicates < 1:
        raise ValueError(f"replicates = {replicates!r} must be >= 1")
    return [_child(seed, (r,)) for r in range(int(replicates))]


def replicate_streams(
    seed: int, replicates: int, names: Sequence[str], *, first: int = 0
) -> list[dict[str, np.random.Generator]]:
    """For replicates ``first .. first+replicates-1``, a dict of named generators.

    Stream ``names[k]`` of replicate ``r`` comes from child ``k`` of replicate ``r``'s child
    of ``SeedSequence(seed)``, so adding a stream name at the end never changes the others.
    """
    first, replicates = int(first), int(replicates)
    return [
        {n: np.random.default_rng(_child(seed, (r, k))) for k, n in enumerate(names)}
        for r in range(first, first + replicates)
    ]


def scenario_stream(seed: int, purpose: str) -> np.random.Generator:
    """A generator for scenario-level draws (e.g. per-route delays), shared by all
    replicates and independent of the replicate streams (distinct spawn key)."""
    key = int.from_bytes(purpose.encode()[:8].ljust(8, b"\0"), "little")
    return np.random.default_rng(
        np.random.SeedSequence(int(seed), spawn_key=(2**32 - 1, key % 2**32))
    )
