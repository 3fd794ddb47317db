"""Random-number convention: one seed determines a run.

A run's root is ``numpy.random.SeedSequence(seed)``. It is spawned into one child per
replicate, and each replicate's child into one child per named stream (e.g. ``actuator``,
``delay``, ``fleet``). Replicate ``r`` therefore draws the same numbers whatever the number
of replicates or the executor. The global NumPy RNG is never used.

Seeding ten thousand replicates one ``SeedSequence`` at a time took about 0.3 s, more than
their simulation: most of it is the per-object cost of NumPy's hashing of the entropy. The
children are therefore hashed all at once (:func:`child_states`, NumPy's published
``SeedSequence`` algorithm on arrays, held to NumPy's own in the tests) and each generator is
built on a :class:`ChildSeed` that hands PCG64 its precomputed state. The numbers are those of
``SeedSequence(seed, spawn_key=key)``, bit for bit.

The aggregate model's compiled backend makes no Generator for its actuator stream: it draws
the same float32 numbers (``Generator(PCG64(...)).random(dtype=np.float32)``, block after
block) with NumPy's PCG64 compiled (:mod:`swarmsim.aggregate.draws`), from the seed states
:meth:`ReplicateSeeds.stream_states` gives. The convention is unchanged: a stream's numbers
are still those of its ``SeedSequence`` child, whoever draws them.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.random.bit_generator import ISpawnableSeedSequence

__all__ = ["ChildSeed", "child_states", "replicate_seeds", "replicate_streams", "scenario_stream"]

# NumPy's SeedSequence constants (numpy/random/bit_generator.pyx; O'Neill's seed_seq design).
_POOL_SIZE = 4
_INIT_A, _MULT_A = 0x43B0D7E5, 0x931E8875
_INIT_B, _MULT_B = 0x8B51F9DD, 0x58F38DED
_MIX_MULT_L, _MIX_MULT_R = 0xCA01F9DD, 0x4973F715
_MASK32 = 0xFFFFFFFF


def _words(value: int) -> list[int]:
    """A non-negative integer as 32-bit words, least significant first (``[0]`` for 0), as
    SeedSequence reads its entropy and each spawn-key element."""
    if value < 0:
        raise ValueError(f"seed = {value!r}: a seed must be an integer >= 0")
    words = []
    while value:
        words.append(value & _MASK32)
        value >>= 32
    return words or [0]


def child_states(seed: int, keys: np.ndarray) -> np.ndarray:
    """``(K, 4)`` uint64: row ``j`` is ``SeedSequence(seed, spawn_key=tuple(keys[j]))
    .generate_state(4, np.uint64)``, the state PCG64 is seeded with.

    ``keys``: ``(K, L)`` spawn keys, each element below 2**32 (one word, as for every
    replicate index and stream number here). The hash is NumPy's, step for step, with each
    word an array over the K children: the mixing constants evolve the same way for every
    child, only the data differ. uint32 arithmetic wraps modulo 2**32 as the C code does.
    """
    keys = np.asarray(keys)
    if keys.ndim != 2 or (keys.size and (keys.min() < 0 or keys.max() > _MASK32)):
        raise ValueError("spawn keys must be a (K, L) array of integers in [0, 2**32)")
    count = keys.shape[0]
    entropy = _words(int(seed))
    # a spawned sequence pads its entropy with zeros to the pool size (NumPy >= 1.19)
    entropy += [0] * (_POOL_SIZE - len(entropy))
    columns = [np.full(count, w, dtype=np.uint32) for w in entropy]
    columns += [keys[:, j].astype(np.uint32) for j in range(keys.shape[1])]
    const = _INIT_A

    def hashmix(value: np.ndarray) -> np.ndarray:
        nonlocal const
        value = value ^ np.uint32(const)
        const = (const * _MULT_A) & _MASK32
        value = value * np.uint32(const)
        return value ^ (value >> np.uint32(16))

    def mix(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        out = np.uint32(_MIX_MULT_L) * x - np.uint32(_MIX_MULT_R) * y
        return out ^ (out >> np.uint32(16))

    pool = [hashmix(columns[i]) for i in range(_POOL_SIZE)]
    for src in range(_POOL_SIZE):
        for dst in range(_POOL_SIZE):
            if src != dst:
                pool[dst] = mix(pool[dst], hashmix(pool[src]))
    for src in range(_POOL_SIZE, len(columns)):
        for dst in range(_POOL_SIZE):
            pool[dst] = mix(pool[dst], hashmix(columns[src]))
    # generate_state(4, uint64): 8 words cycling over the pool, then pairs read little-endian
    const = _INIT_B
    out = np.empty((count, 8), dtype="<u4")
    for i in range(8):
        value = pool[i % _POOL_SIZE] ^ np.uint32(const)
        const = (const * _MULT_B) & _MASK32
        value = value * np.uint32(const)
        out[:, i] = value ^ (value >> np.uint32(16))
    return np.ascontiguousarray(out.view("<u8").astype(np.uint64))


class ChildSeed(ISpawnableSeedSequence):
    """``SeedSequence(entropy, spawn_key=spawn_key)`` with its PCG64 seed state computed
    beforehand (:func:`child_states`): ``generate_state(4, np.uint64)``, what PCG64 asks for,
    returns it; any other request, and :meth:`spawn`, go to the real ``SeedSequence``."""

    __slots__ = ("_state", "entropy", "spawn_key")

    def __init__(self, entropy: int, spawn_key: tuple[int, ...], state: np.ndarray) -> None:
        self.entropy = entropy
        self.spawn_key = spawn_key
        self._state = state

    def sequence(self) -> np.random.SeedSequence:
        """The NumPy ``SeedSequence`` this stands for."""
        return np.random.SeedSequence(self.entropy, spawn_key=self.spawn_key)

    def generate_state(self, n_words: int, dtype=np.uint32) -> np.ndarray:
        if n_words == 4 and (dtype is np.uint64 or np.dtype(dtype) == np.uint64):
            return self._state.copy()
        return self.sequence().generate_state(n_words, dtype)

    def spawn(self, n_children: int) -> list[np.random.SeedSequence]:
        return self.sequence().spawn(n_children)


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
    return ReplicateSeeds(seed, replicates, names, first=first).streams(0, replicates)


class ReplicateSeeds:
    """The PCG64 seed states of replicates ``first .. first+replicates-1`` (every stream of
    :func:`replicate_streams`), computed at once; :meth:`streams` makes the generators of a
    range of them. A run that steps its replicates batch by batch on several threads makes
    each batch's generators on that batch's thread, when it needs them: hashing the seeds of
    every replicate at once costs a few milliseconds at R = 10^4 where hashing them batch by
    batch cost 60 (NumPy's per-call overhead), while making every generator up front cost
    0.05-0.2 s on one thread (the cyclic garbage collector's passes over 10^4 new objects)."""

    def __init__(self, seed: int, replicates: int, names: Sequence[str], *, first: int = 0):
        first, replicates, seed = int(first), int(replicates), int(seed)
        if first + replicates > _MASK32:
            raise ValueError(
                f"replicates {first} .. {first + replicates - 1}: indices must be < 2**32"
            )
        k = len(names)
        reps = np.repeat(np.arange(first, first + replicates, dtype=np.int64), k)
        keys = np.stack([reps, np.tile(np.arange(k, dtype=np.int64), replicates)], axis=1)
        self.seed, self.first, self.names = seed, first, tuple(names)
        self.states = child_states(seed, keys)

    def _stream(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise ValueError(f"stream {name!r}: this run's streams are {self.names}") from None

    def stream_states(self, name: str, a: int, count: int) -> np.ndarray:
        """``(count, 4)`` uint64, C-contiguous: the PCG64 seed states of stream ``name`` of
        replicates ``first + a .. first + a + count - 1`` (what :meth:`streams` seeds each
        generator with; :mod:`swarmsim.aggregate.draws` draws from them without one)."""
        i, k = self._stream(name), len(self.names)
        return np.ascontiguousarray(self.states[a * k + i : (a + count) * k : k])

    def generators(self, name: str, a: int, count: int) -> list[np.random.Generator]:
        """The generators of stream ``name`` alone, for the replicates of
        :meth:`stream_states` (the same as those of :meth:`streams`)."""
        i, k = self._stream(name), len(self.names)
        pcg, gen = np.random.PCG64, np.random.Generator
        return [
            gen(pcg(ChildSeed(self.seed, (self.first + j, i), self.states[j * k + i])))
            for j in range(a, a + count)
        ]

    def streams(self, a: int, count: int) -> list[dict[str, np.random.Generator]]:
        """The generators of replicates ``first + a .. first + a + count - 1``."""
        per_stream = [self.generators(n, a, count) for n in self.names]
        return [dict(zip(self.names, gens, strict=True)) for gens in zip(*per_stream, strict=True)]


def scenario_stream(seed: int, purpose: str) -> np.random.Generator:
    """A generator for scenario-level draws (e.g. per-route delays), shared by all
    replicates and independent of the replicate streams (distinct spawn key)."""
    key = int.from_bytes(purpose.encode()[:8].ljust(8, b"\0"), "little")
    return np.random.default_rng(
        np.random.SeedSequence(int(seed), spawn_key=(2**32 - 1, key % 2**32))
    )
