"""NumPy's PCG64 uniforms, compiled: a batch's actuator draws without a Generator object.

The actuator stream of replicate ``r`` is ``Generator(PCG64(SeedSequence(seed, spawn_key=(r,
0))))`` (:mod:`swarmsim.rng`), read one ``random(dtype=np.float32)`` block after another. The
functions here give the same float32 numbers, bit for bit, from the ``(4,)`` uint64 seed
states that :class:`swarmsim.rng.ReplicateSeeds` hashes for every replicate at once. They
exist for speed: making a Generator per replicate and calling it per block is Python work
that holds the GIL (0.2-0.3 s of CPU at R = 10^4, which serialized the batch threads of
:mod:`swarmsim.aggregate.compiled`); these loops release it.

What is reproduced, from NumPy's C sources (``numpy/random/src/pcg64/pcg64.h``, ``pcg64.c``,
``_pcg64.pyx``, ``distributions.c``), with 128-bit numbers held as (high, low) uint64 pairs:

* seeding (``pcg64_set_seed``, the native 128-bit branch of ``pcg_setseq_128_srandom_r``):
  the seed words ``s = (w[0], w[1])`` and ``q = (w[2], w[3])`` (high word first);
  ``inc = (q << 1) | 1``, ``state = 0``; one step; ``state += s``; one step;
  ``has_uint32 = 0``, ``uinteger = 0``. (NumPy's emulated-128-bit branch, used only where the
  compiler has no 128-bit integer, carries bit 47 instead of bit 63 into ``inc``'s high word;
  x86-64 and aarch64 builds take the native branch, which is what the tests compare with.)
* a step: ``state = state * M + inc`` modulo 2**128, ``M`` PCG's default 128-bit multiplier;
  the output of the new state, XSL-RR: ``rotr64(high ^ low, high >> 58)``.
* ``next_uint32``: with a buffered half (``has_uint32``), return it (``uinteger``) and clear
  the flag; otherwise step, return the output's low 32 bits and buffer its high 32 bits. A
  block of an odd number of draws therefore leaves a half buffered for the next block.
* float32 uniform (``next_float``): ``(next_uint32 >> 8) * 2**-24``, exact in float32.

A batch's generator state is a ``(6, b)`` uint64 array, the batch's replicates innermost
(as in :mod:`swarmsim.aggregate.kernel`, so that the draw loop runs over them in vector
lanes: the steps of one stream depend on each other, those of different replicates do
not): rows ``state.high, state.low, inc.high, inc.low, has_uint32, uinteger``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["PAIRS", "STATE_ROWS", "fill_uniform_f32", "pcg64_seeded"]

#: Rows of a batch's generator state (see the module docstring).
STATE_ROWS = 6
_HI, _LO, _INC_HI, _INC_LO, _HAS, _HALF = range(STATE_ROWS)

# PCG's default 128-bit multiplier (NumPy's PCG_DEFAULT_MULTIPLIER_HIGH / _LOW), as 32-bit
# limbs of its low word for the high half of the 64 x 64 product. Module constants: numba
# freezes them into the compiled code (nothing is closed over, see swarmsim.aggregate.kernel).
_MUL_HI = np.uint64(2549297995355413924)
_MUL_LO = np.uint64(4865540595714422341)
_MASK32 = np.uint64(0xFFFFFFFF)
_MUL_LO_0 = np.uint64(4865540595714422341 & 0xFFFFFFFF)
_MUL_LO_1 = np.uint64(4865540595714422341 >> 32)
_ONE = np.uint64(1)
_ZERO = np.uint64(0)
_SH8 = np.uint64(8)
_SH32 = np.uint64(32)
_SH58 = np.uint64(58)
_SH63 = np.uint64(63)
_SH64_MASK = np.uint64(63)
_TO_UNIT = np.float32(1.0 / 16777216.0)


@njit(cache=True, nogil=True)
def _step(hi, lo, inc_hi, inc_lo):
    """``state * M + inc`` modulo 2**128, the state as (hi, lo): the new (hi, lo)."""
    # the high 64 bits of lo * M.low from 32-bit limbs (every partial product fits in 64 bits)
    x0, x1 = lo & _MASK32, lo >> _SH32
    w0 = x0 * _MUL_LO_0
    t = x1 * _MUL_LO_0 + (w0 >> _SH32)
    w1 = (t & _MASK32) + x0 * _MUL_LO_1
    carry_hi = x1 * _MUL_LO_1 + (t >> _SH32) + (w1 >> _SH32)
    new_lo = lo * _MUL_LO + inc_lo
    carry = _ONE if new_lo < inc_lo else _ZERO
    new_hi = carry_hi + hi * _MUL_LO + lo * _MUL_HI + inc_hi + carry
    return new_hi, new_lo


@njit(cache=True, nogil=True)
def _output(hi, lo):
    """XSL-RR: the 64-bit output of a 128-bit state."""
    x = hi ^ lo
    rot = hi >> _SH58
    return (x >> rot) | (x << ((_ZERO - rot) & _SH64_MASK))


@njit(cache=True, nogil=True)
def _unit(word):
    """``next_float`` of a 32-bit word (held in a uint64): its top 24 bits times 2**-24."""
    return np.float32(word >> _SH8) * _TO_UNIT


@njit(cache=True, nogil=True)
def pcg64_seeded(seeds):
    """The generator state of a batch: ``seeds`` (b, 4) uint64, row ``j`` the words
    ``generate_state(4, np.uint64)`` of replicate ``j``'s stream (what NumPy's PCG64 is seeded
    with); returns (6, b) uint64, rows as in the module docstring, as ``PCG64(seed_seq)``
    leaves them (nothing drawn yet)."""
    b = seeds.shape[0]
    gen = np.empty((STATE_ROWS, b), dtype=np.uint64)
    for j in range(b):
        s_hi, s_lo, q_hi, q_lo = seeds[j, 0], seeds[j, 1], seeds[j, 2], seeds[j, 3]
        inc_hi = (q_hi << _ONE) | (q_lo >> _SH63)
        inc_lo = (q_lo << _ONE) | _ONE
        hi, lo = _step(_ZERO, _ZERO, inc_hi, inc_lo)
        lo2 = lo + s_lo
        hi = hi + s_hi + (_ONE if lo2 < s_lo else _ZERO)
        hi, lo = _step(hi, lo2, inc_hi, inc_lo)
        gen[_HI, j], gen[_LO, j] = hi, lo
        gen[_INC_HI, j], gen[_INC_LO, j] = inc_hi, inc_lo
        gen[_HAS, j], gen[_HALF, j] = _ZERO, _ZERO
    return gen


#: Pairs of uniforms a batch's replicates draw together before they are copied out (a
#: (2 * PAIRS, b) float32 buffer, 32 KB at b = 64, within a core's L1 cache).
PAIRS = 64


@njit(cache=True, nogil=True)
def _fill_words(hi_, lo_, ih_, il_, flat, pos, count):
    """Step every replicate ``ceil(count / 2)`` times (state ``hi_, lo_``, increment
    ``ih_, il_``, (b,) each), writing each step's low then high half, as uniforms, to
    ``flat[j, pos : pos + count]`` (an odd count leaves the last high half unwritten). Its
    own compiled function: written out in its caller the loop ran about 15% slower. The
    step is :func:`_step` written out: through the call (a tuple returned) LLVM left the
    loop scalar."""
    b = flat.shape[0]
    buf = np.empty((2 * PAIRS, b), dtype=np.float32)
    for c0 in range(0, count, 2 * PAIRS):
        n = min(2 * PAIRS, count - c0)
        for p in range((n + 1) // 2):
            for j in range(b):
                # _step, written out (see the docstring): the lanes run in vector registers
                hi, lo, inc_lo = hi_[j], lo_[j], il_[j]
                x0, x1 = lo & _MASK32, lo >> _SH32
                w0 = x0 * _MUL_LO_0
                t = x1 * _MUL_LO_0 + (w0 >> _SH32)
                w1 = (t & _MASK32) + x0 * _MUL_LO_1
                carry_hi = x1 * _MUL_LO_1 + (t >> _SH32) + (w1 >> _SH32)
                new_lo = lo * _MUL_LO + inc_lo
                carry = np.uint64(new_lo < inc_lo)
                hi = carry_hi + hi * _MUL_LO + lo * _MUL_HI + ih_[j] + carry
                lo = new_lo
                hi_[j], lo_[j] = hi, lo
                v = _output(hi, lo)
                buf[2 * p, j] = _unit(v & _MASK32)
                buf[2 * p + 1, j] = _unit(v >> _SH32)
        start = pos + c0
        for j in range(b):
            for i in range(n):
                flat[j, start + i] = buf[i, j]


@njit(cache=True, nogil=True)
def fill_uniform_f32(gen, out, steps):
    """Draw every replicate's next ``steps * M`` float32 uniforms: ``out[j, :steps, :]`` (in C
    order; ``out`` (b, block, M) float32, C-contiguous, ``steps <= block``) gets what
    ``Generator.random(dtype=np.float32, out=out[j, :steps])`` would, and ``gen`` (6, b)
    advances as that generator's state would (the buffered half included).

    The replicates of a batch draw the same counts, so their buffered-half flags agree
    (ValueError if not): the loop steps all of them together, two uniforms per step,
    replicates innermost (vector lanes), into a small buffer then copied to each
    replicate's contiguous row. Measured side by side on one core (load 7.7 on 2 cores):
    7.2e8 uniforms/s against 2.2e8 for NumPy's Generator.random per replicate (the calls
    alone, no Generator made), and 2.5x the loop before its step was written out (scalar
    code); writing each replicate's row directly (64 scattered streams) or stepping one
    replicate after another (each step waits for the one before) was about half as fast."""
    b, m = out.shape[0], out.shape[2]
    if steps < 0 or steps > out.shape[1] or gen.shape[0] != STATE_ROWS or gen.shape[1] != b:
        # checked: the loops below do not check their indices
        raise ValueError(
            "fill_uniform_f32: need gen (6, b), out (b, block, M), 0 <= steps <= block"
        )
    total = steps * m
    if b == 0 or total == 0:
        return
    for j in range(1, b):
        if gen[_HAS, j] != gen[_HAS, 0]:
            raise ValueError(
                "fill_uniform_f32: the batch's replicates have drawn different counts (their "
                "buffered halves differ); draw them in separate batches"
            )
    flat = out.reshape(b, out.shape[1] * m)
    pos = 0
    if gen[_HAS, 0] != _ZERO:  # the half buffered by the last block comes first
        for j in range(b):
            flat[j, 0] = _unit(gen[_HALF, j])
            gen[_HAS, j] = _ZERO
        pos = 1
    count = total - pos
    if count == 0:
        return
    hi_, lo_ = gen[_HI].copy(), gen[_LO].copy()
    _fill_words(hi_, lo_, gen[_INC_HI].copy(), gen[_INC_LO].copy(), flat, pos, count)
    for j in range(b):
        gen[_HI, j], gen[_LO, j] = hi_[j], lo_[j]
        # NumPy's uinteger holds the last step's high half: buffered after an odd count,
        # consumed (the flag cleared) after an even one
        gen[_HALF, j] = _output(hi_[j], lo_[j]) >> _SH32
        gen[_HAS, j] = _ONE if count % 2 == 1 else _ZERO
