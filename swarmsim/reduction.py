"""Streaming statistics of stock levels over replicates: exact mean and standard deviation,
quantiles within a stated relative error, computed block by block in bounded memory.

Replicates are reduced in blocks of :data:`BLOCK` consecutive replicates (the batches of the
step loop). Each block gives, per (step, buffer) cell, its count, mean and sum of squared
deviations ``M2`` (two passes over the block), and adds its values to a quantile sketch.

Means and ``M2`` of the blocks are merged in one fixed tree over the blocks' order (a binary
counter, as in mergesort), never in the order they happen to be computed, with the pairwise
update of Chan, Golub and LeVeque (1979): ``d = mean_b - mean_a``, ``mean = mean_a + d n_b /
n``, ``M2 = M2_a + M2_b + d^2 n_a n_b / n``, stable where the textbook sum of squares is not.
The tree depends only on the number of blocks, so the figures are the same bits on any
executor, thread count, order of completion, and for any chunking of the replicates into
multiples of :data:`BLOCK` (other chunkings cut blocks short: a rounding-level difference).

Quantiles come from a log-bucket histogram per cell (:class:`QuantileSketch`, in the manner
of DDSketch and HDR histograms): a value's bucket is its float64 sign, exponent and top
:data:`MANTISSA_BITS` mantissa bits, so each bucket spans at most ``2^-7`` of its values'
magnitude (the values below the smallest normal float, 2^-1022, share one bucket around 0).
Counts are integers and merging two sketches adds them, so any order and any chunking gives
the same bits. The exact minimum and maximum are kept too. A quantile is ``numpy.quantile``'s
linear rule applied to the buckets' midpoints (clipped to the minimum and maximum) instead of
the values, which bounds the error (:data:`RELATIVE_ERROR`): with ``x_k <= x_(k+1)`` the two
order statistics that ``numpy.quantile`` interpolates,
``|reported - numpy| <= 2^-8 max(|x_k|, |x_(k+1)|) + 2^-1022`` (and a few ulps of rounding).
The smallest and largest value are reported exactly, so are cells where every value is equal.

How the buckets are counted (it changes no count, so no bit of the results): each cell has a
window of :data:`WINDOW` consecutive buckets, centred on its values in the sketch's first
block, counted directly in int16 while blocks are added (a level of the paper's cycle falls
in its window 99.99% of the time); the few values outside are counted by octave, one lookup
each. The windows are moved into the int32 octave rows before any of their counts could pass
32,767, and before the sketch is read, merged or sent.
"""

from __future__ import annotations

import threading
from collections.abc import Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numba
import numpy as np
import pandas as pd
from numba import njit

__all__ = [
    "ABSOLUTE_FLOOR",
    "BLOCK",
    "MANTISSA_BITS",
    "QUANTILES",
    "RELATIVE_ERROR",
    "BlockReducer",
    "ChunkStats",
    "LevelStats",
    "QuantileSketch",
    "StatsAccumulator",
    "merge_stats",
    "reduce_levels",
    "stats_frame",
    "stream_reduce",
]

#: Quantiles written to stats.parquet (columns q05, q50, q95).
QUANTILES = (0.05, 0.5, 0.95)
#: Replicates per block: the step loop's batch. Mean and M2 are computed per block and merged
#: in a tree over blocks; chunkings into multiples of BLOCK give the same tree.
BLOCK = 64
#: Mantissa bits kept in a quantile bucket: 2^7 buckets per octave of magnitude.
MANTISSA_BITS = 7
#: Bound on a reported quantile's error relative to the larger magnitude of the two order
#: statistics numpy.quantile interpolates: half a bucket's relative width, 2^-8 (0.39%).
RELATIVE_ERROR = 2.0 ** -(MANTISSA_BITS + 1)
#: Absolute part of the bound: values of magnitude below the smallest normal float64 share
#: one bucket (beside the relative error, this is unobservable in levels of material).
ABSOLUTE_FLOOR = 2.0**-1022

_SHIFT = 52 - MANTISSA_BITS  # float bits dropped to get a bucket key
_SUB = 1 << MANTISSA_BITS  # buckets per octave (one row of the count pool)
_MASK = _SUB - 1
_ABS = np.int64(0x7FFFFFFFFFFFFFFF)
#: Consecutive buckets per cell counted directly while blocks are added (its window, placed
#: on the cell's first block; one more count for the values outside it, counted afterwards
#: by octave, one lookup each). 63 buckets span about 60% of a level's magnitude: of the
#: paper's cycle 99.99% of the values fall in their window.
WINDOW = 63
#: The windows count in int16: they are moved into the octave rows (int32) before a count
#: could pass this.
_WINDOW_MAX = 2**15 - 1


def error_statement() -> dict:
    """The quantiles' error bound as written to summary.json (``quantile_error``)."""
    return {
        "relative": RELATIVE_ERROR,
        "absolute": ABSOLUTE_FLOOR,
        "bound": "|q - numpy.quantile| <= relative * max(|x_k|, |x_k+1|) + absolute, where "
        "x_k, x_k+1 are the order statistics numpy.quantile's linear rule interpolates; "
        "minimum, maximum and constant cells exact; mean and std exact",
    }


# ---------------------------------------------------------------------------------------------
# compiled kernels (nogil: called from several threads at once, each on its own arrays)


@njit(cache=True, nogil=True)
def _bucket_key(u):  # pragma: no cover - compiled
    """Bucket key of the float64 whose bits are ``u``: monotone in the value (-0.0 just
    below +0.0; ``u`` if ``u >= 0``, else ``-|u| - 1``) without its low mantissa bits. A NaN
    lands above +inf's octave (its cell's quantiles are NaN anyway)."""
    return (u ^ ((u >> 63) & 0x7FFFFFFFFFFFFFFF)) >> _SHIFT


@njit(cache=True, nogil=True)
def _place_windows(x, base):  # pragma: no cover - compiled
    """Centre each cell's window on the bucket keys of its values in the block ``x``
    ``(b, cells)`` (the sketch's first block)."""
    b, cells = x.shape
    bits = x.view(np.int64)
    kmin = np.full(cells, np.int64(1) << 62)
    kmax = np.full(cells, -(np.int64(1) << 62))
    for r in range(b):
        for c in range(cells):
            key = _bucket_key(bits[r, c])
            kmin[c] = min(kmin[c], key)
            kmax[c] = max(kmax[c], key)
    for c in range(cells):
        base[c] = (kmin[c] + kmax[c]) // 2 - WINDOW // 2


@njit(cache=True, nogil=True)
def _block_pass(x, mean, m2, lo, hi, nans, base, slot, outside):  # pragma: no cover
    """One block ``x`` ``(b, cells)`` float64: per cell its mean and sum of squared
    deviations (two passes), into ``lo``, ``hi``, ``nans`` the running minimum, maximum and
    count of NaNs, and into ``slot`` (int8, same shape) the place of each value's bucket in
    its cell's window: ``k`` for bucket key ``base[c] + k`` (``0 <= k < WINDOW``), WINDOW
    outside it; ``outside[r]``: how many values of row ``r`` fell outside. Returns their
    total.

    Row by row: the inner loops run over contiguous memory and vectorize (nothing in them
    is a scattered write), and a block of the paper's cycle (1.8 MB) stays in cache between
    the passes."""
    b, cells = x.shape
    bits = x.view(np.int64)
    total = 0
    for c in range(cells):
        mean[c] = 0.0
        m2[c] = 0.0
    for r in range(b):
        n = 0
        for c in range(cells):
            v = x[r, c]
            mean[c] += v
            lo[c] = min(lo[c], v)
            hi[c] = max(hi[c], v)
            u = bits[r, c]
            d = _bucket_key(u) - base[c]
            inside = np.uint64(d) < np.uint64(WINDOW)
            slot[r, c] = np.int8(d if inside else WINDOW)
            n += not inside
            nans[c] += (u & 0x7FFFFFFFFFFFFFFF) > 0x7FF0000000000000
        outside[r] = n
        total += n
    for c in range(cells):
        mean[c] /= b
    for r in range(b):
        for c in range(cells):
            d = x[r, c] - mean[c]
            m2[c] += d * d
    return total


@njit(cache=True, nogil=True)
def _count_slots(slot, win):  # pragma: no cover - compiled
    """``win[c, slot[r, c]] += 1`` for every value of the block: row by row, so that
    consecutive counts go to different cells and an increment never waits for the one
    before it (a cell's values fall into a handful of buckets: counted one after another,
    each increment of a bucket would wait for the last), two rows side by side (two
    independent increments per cell). A window (WINDOW + 1 counts) takes 128 bytes: the
    windows of all cells of the cycle stay in the core's cache. The offsets are unsigned
    (``0 <= slot <= WINDOW``): numba's check for a negative index (a select per count)
    is left out."""
    b, cells = slot.shape
    flat = win.reshape(-1)
    for r in range(0, b - 1, 2):
        p = slot[r]
        q = slot[r + 1]
        for c in range(cells):
            at = np.uint64(c * (WINDOW + 1))
            flat[at + np.uint64(np.uint8(p[c]))] += 1
            flat[at + np.uint64(np.uint8(q[c]))] += 1
    if b % 2:
        p = slot[b - 1]
        for c in range(cells):
            flat[np.uint64(c * (WINDOW + 1)) + np.uint64(np.uint8(p[c]))] += 1


@njit(cache=True, nogil=True)
def _find_or_add(c, octave, keys, slots, used, state, rows):  # pragma: no cover - compiled
    """Pool row of cell ``c``'s ``octave`` (a new one if absent); -1 when out of room."""
    for i in range(used[c]):
        if keys[c, i] == octave:
            return np.int64(slots[c, i])
    i = used[c]
    if i == keys.shape[1] or state[0] == rows:
        return np.int64(-1)
    row = state[0]
    state[0] += 1
    keys[c, i] = octave
    slots[c, i] = row
    used[c] = i + 1
    return row


@njit(cache=True, nogil=True)
def _count_outside(x, slot, outside, at, keys, slots, used, pool, state):  # pragma: no cover
    """Count the values of the block ``x`` ``(b, cells)`` that fell outside their window
    (``slot == WINDOW``; ``outside[r]`` of them in row ``r``) into their octave rows, one
    lookup per value, from flat index ``at`` (row major) on. Returns -1 when done, or the
    flat index of the value whose cell found no room for a new octave (not counted: grow,
    call again from it)."""
    b, cells = x.shape
    bits = x.view(np.int64)
    rows = pool.shape[0]
    for r in range(at // cells, b):
        left = outside[r]
        c = at - r * cells if r == at // cells else 0
        while left > 0 and c < cells:  # scan the row only until its last one is found
            if slot[r, c] == WINDOW:
                key = _bucket_key(bits[r, c])
                row = _find_or_add(c, key >> MANTISSA_BITS, keys, slots, used, state, rows)
                if row < 0:
                    return r * cells + c
                pool[row, key & _MASK] += 1
                left -= 1
            c += 1
    return -1


@njit(cache=True, nogil=True)
def _fold_windows(base, win, c0, keys, slots, used, pool, state):  # pragma: no cover
    """Move the counts of the windows of cells ``c >= c0`` into their octave rows (and
    clear them). Returns -1 when done, or the cell that found no room for a new octave
    (nothing of it moved yet: grow, call again from it).

    A window (WINDOW < 2^MANTISSA_BITS buckets) spans at most two octaves: each is looked
    up (added) once, the lower first, and only if one of its buckets holds a count, the
    order and the octaves in which counting bucket by bucket would add them; then the
    window's part in each octave is added to its row as one run of counts."""
    cells = base.shape[0]
    rows = pool.shape[0]
    for c in range(c0, cells):
        at = base[c]
        low = at >> MANTISSA_BITS
        split = min(((low + 1) << MANTISSA_BITS) - at, WINDOW)  # buckets in the lower octave
        # (slices, indices from 0: numba's negative-index check would keep the loops scalar)
        lower = win[c, :split]
        upper = win[c, split:WINDOW]
        any_low = False
        for k in range(lower.size):
            any_low |= lower[k] > 0
        any_high = False
        for k in range(upper.size):
            any_high |= upper[k] > 0
        if any_low and _find_or_add(c, low, keys, slots, used, state, rows) < 0:
            return c
        if any_high and _find_or_add(c, low + 1, keys, slots, used, state, rows) < 0:
            return c
        if any_low:
            row = _find_or_add(c, low, keys, slots, used, state, rows)
            dst = pool[row, at & _MASK :]
            for k in range(lower.size):
                dst[k] += lower[k]
        if any_high:
            dst = pool[_find_or_add(c, low + 1, keys, slots, used, state, rows)]
            for k in range(upper.size):
                dst[k] += upper[k]
        clear = win[c]
        for k in range(clear.size):  # (clear[WINDOW], the values outside: in the rows)
            clear[k] = 0
    return -1


@njit(cache=True, nogil=True)
def _sketch_merge(keys, slots, used, pool, state, okeys, oslots, oused, opool):  # pragma: no cover
    """Add the other sketch's counts into this one (capacity made sufficient beforehand)."""
    cells = keys.shape[0]
    for c in range(cells):
        for j in range(oused[c]):
            octave = okeys[c, j]
            row = -1
            for i in range(used[c]):
                if keys[c, i] == octave:
                    row = slots[c, i]
                    break
            if row < 0:
                row = state[0]
                state[0] += 1
                keys[c, used[c]] = octave
                slots[c, used[c]] = row
                used[c] += 1
            src = oslots[c, j]
            for s in range(pool.shape[1]):
                pool[row, s] += opool[src, s]


@njit(cache=True, nogil=True)
def _sketch_ranks(keys, slots, used, pool, ranks, out):  # pragma: no cover - compiled
    """``out[c, j]``: the bucket key holding the value of 0-based rank ``ranks[c, j]`` (ranks
    sorted ascending per cell) among cell ``c``'s counted values."""
    cells = keys.shape[0]
    nr = ranks.shape[1]
    order = np.empty(keys.shape[1], np.int64)
    for c in range(cells):
        k = used[c]
        for i in range(k):  # insertion sort of the cell's octaves
            order[i] = i
            j = i
            while j > 0 and keys[c, order[j - 1]] > keys[c, order[j]]:
                order[j - 1], order[j] = order[j], order[j - 1]
                j -= 1
        j = 0
        cum = 0
        for i in range(k):
            row = slots[c, order[i]]
            base = keys[c, order[i]] << MANTISSA_BITS
            for s in range(pool.shape[1]):
                cum += pool[row, s]
                while j < nr and ranks[c, j] < cum:
                    out[c, j] = base + s
                    j += 1
            if j == nr:
                break


# ---------------------------------------------------------------------------------------------


def _to_float(full: np.ndarray) -> np.ndarray:
    """Inverse of the monotone key: float64 values of full keys."""
    full = np.asarray(full, dtype=np.int64)
    return (full ^ ((full >> 63) & _ABS)).view(np.float64)


def _to_key(values: np.ndarray) -> np.ndarray:
    """Monotone int64 keys of float64 values (``-0.0`` just below ``+0.0``)."""
    u = np.ascontiguousarray(values, dtype=np.float64).view(np.int64)
    return u ^ ((u >> 63) & _ABS)


@dataclass
class QuantileSketch:
    """Log-bucket histogram of the values of each of ``cells`` cells (see the module doc).

    Per cell a short list of octaves (``keys``: bucket key >> MANTISSA_BITS, each with a
    ``slots`` row of ``pool``, 2^MANTISSA_BITS integer counts), the exact minimum and maximum
    (``lo``, ``hi``) and the count of NaNs (``nans``). Not thread-safe: one sketch per thread,
    merged afterwards (integer adds, minimum, maximum: so in any order, the same content).
    """

    cells: int
    keys: np.ndarray = field(repr=False, default=None)
    slots: np.ndarray = field(repr=False, default=None)
    used: np.ndarray = field(repr=False, default=None)
    pool: np.ndarray = field(repr=False, default=None)
    state: np.ndarray = field(repr=False, default=None)
    lo: np.ndarray = field(repr=False, default=None)
    hi: np.ndarray = field(repr=False, default=None)
    nans: np.ndarray = field(repr=False, default=None)
    base: np.ndarray = field(repr=False, default=None)
    win: np.ndarray = field(repr=False, default=None)
    slot: np.ndarray = field(repr=False, default=None)
    outside: np.ndarray = field(repr=False, default=None)
    since: int = field(repr=False, default=0)

    def __post_init__(self) -> None:
        if self.keys is None:
            c = self.cells
            self.keys = np.zeros((c, 4), np.int64)
            self.slots = np.zeros((c, 4), np.int32)
            self.used = np.zeros(c, np.int32)
            self.pool = np.zeros((2 * c, _SUB), np.int32)
            self.state = np.zeros(1, np.int64)
            self.lo = np.full(c, np.inf)
            self.hi = np.full(c, -np.inf)
            self.nans = np.zeros(c, np.int64)

    def _reserve(self, octaves: int, rows: int) -> None:
        """Room for ``octaves`` octaves per cell and ``rows`` pool rows in all."""
        if octaves > self.keys.shape[1]:
            k = max(octaves, 2 * self.keys.shape[1])
            keys = np.zeros((self.cells, k), np.int64)
            slots = np.zeros((self.cells, k), np.int32)
            keys[:, : self.keys.shape[1]] = self.keys
            slots[:, : self.slots.shape[1]] = self.slots
            self.keys, self.slots = keys, slots
        if rows > self.pool.shape[0]:
            pool = np.zeros((max(rows, 2 * self.pool.shape[0]), _SUB), np.int32)
            pool[: self.pool.shape[0]] = self.pool
            self.pool = pool

    def _grow(self, c: int) -> None:
        """Room for one more octave of cell ``c``."""
        if self.used[c] == self.keys.shape[1]:
            self._reserve(self.keys.shape[1] + 1, 0)
        else:
            self._reserve(0, self.pool.shape[0] + 1)

    def add_block(self, x: np.ndarray, mean: np.ndarray, m2: np.ndarray) -> None:
        """Count the values of the block ``x`` ``(b, cells)`` C-contiguous float64, with
        their minimum, maximum and NaNs, and write the block's mean and sum of squared
        deviations per cell into ``mean`` and ``m2`` ``(cells,)``."""
        if self.win is None:  # the windows are placed on the first block
            self.base = np.empty(self.cells, np.int64)
            _place_windows(x, self.base)
            self.win = np.zeros((self.cells, WINDOW + 1), np.int16)
        if self.since + x.shape[0] > _WINDOW_MAX:
            self._fold()
        self.since += x.shape[0]
        b = x.shape[0]
        if self.slot is None or self.slot.shape[0] < b:
            self.slot = np.empty((b, self.cells), np.int8)
            self.outside = np.empty(b, np.int64)
        slot, outside = self.slot[:b], self.outside[:b]
        total = _block_pass(x, mean, m2, self.lo, self.hi, self.nans, self.base, slot, outside)
        _count_slots(slot, self.win)
        at = 0
        while total:
            at = _count_outside(
                x, slot, outside, at, self.keys, self.slots, self.used, self.pool, self.state
            )
            if at < 0:
                return
            self._grow(at % self.cells)

    def _fold(self) -> None:
        """Move the windows' counts into the octave rows (before the rows are read)."""
        if self.win is None:
            return
        self.since = 0
        c = 0
        while True:
            c = _fold_windows(
                self.base, self.win, c, self.keys, self.slots, self.used, self.pool, self.state
            )
            if c < 0:
                return
            self._grow(c)

    def add(self, block: np.ndarray) -> None:
        """Count the values of ``block`` (any float array of ``b x cells`` values), with
        their minimum, maximum and NaNs."""
        x = np.ascontiguousarray(block, dtype=np.float64).reshape(-1, self.cells)
        mean, m2 = np.empty(self.cells), np.empty(self.cells)
        for a in range(0, x.shape[0], BLOCK):
            self.add_block(x[a : a + BLOCK], mean, m2)

    def merge(self, other: QuantileSketch) -> QuantileSketch:
        """Add ``other``'s counts into this sketch (in place; returns self)."""
        if other.cells != self.cells:
            raise ValueError(f"sketches of {self.cells} and {other.cells} cells cannot merge")
        self._fold()
        other._fold()
        self._reserve(
            int((self.used + other.used).max(initial=0)),
            int(self.state[0] + other.state[0]),
        )
        _sketch_merge(
            self.keys, self.slots, self.used, self.pool, self.state,
            other.keys, other.slots, other.used, other.pool,
        )  # fmt: skip
        np.minimum(self.lo, other.lo, out=self.lo)
        np.maximum(self.hi, other.hi, out=self.hi)
        self.nans += other.nans
        return self

    def __getstate__(self) -> dict:
        """What pickling sends (a sweep's task result, to another process): the windows
        folded into the octave rows first (no count changes), then the rows in use as their
        nonzero counts with their places, not the whole pool (of a chunk of 2,500 replicates
        of the paper's cycle: 46,000 nonzero counts in 4,464 rows of 128, 0.37 MB instead of
        2.3 MB). The windows and scratch arrays stay behind: a sketch that receives more
        values places its windows again on its next block, which changes no count."""
        self._fold()
        state = dict(self.__dict__)
        rows = max(1, int(self.state[0]))
        counts = self.pool[:rows].ravel()
        places = np.flatnonzero(counts)
        places = places.astype(np.int32 if counts.size < 2**31 else np.int64)
        state["pool"] = (rows, places, counts[places])
        for name in ("base", "win", "slot", "outside"):
            state[name] = None
        state["since"] = 0
        return state

    def __setstate__(self, state: dict) -> None:
        rows, places, values = state["pool"]
        pool = np.zeros((rows, _SUB), np.int32)
        pool.ravel()[places] = values
        self.__dict__.update({**state, "pool": pool})

    def compact(self) -> QuantileSketch:
        """A copy without the spare capacity (to send to another process)."""
        self._fold()
        k = max(1, int(self.used.max(initial=0)))
        return QuantileSketch(
            self.cells,
            self.keys[:, :k].copy(),
            self.slots[:, :k].copy(),
            self.used.copy(),
            self.pool[: max(1, int(self.state[0]))].copy(),
            self.state.copy(),
            self.lo.copy(),
            self.hi.copy(),
            self.nans.copy(),
        )

    def counts(self) -> np.ndarray:
        """Values counted per cell (NaN excluded)."""
        self._fold()
        per_row = self.pool[: int(self.state[0])].sum(axis=1, dtype=np.int64)
        mask = np.arange(self.keys.shape[1])[None, :] < self.used[:, None]
        out = np.zeros(self.cells, np.int64)
        np.add.at(out, np.nonzero(mask)[0], per_row[self.slots[mask]])
        return out

    def canonical(self) -> dict[str, np.ndarray]:
        """The sketch's content independent of its layout: per cell, sorted bucket keys and
        their counts (flattened, with the cell of each), minimum, maximum (``-0.0`` as
        ``+0.0``) and NaN counts. Sketches of the same values give equal arrays, whatever
        order and chunking filled them."""
        self._fold()
        mask = np.arange(self.keys.shape[1])[None, :] < self.used[:, None]
        cell = np.repeat(np.nonzero(mask)[0], _SUB)
        bucket = ((self.keys[mask][:, None] << MANTISSA_BITS) + np.arange(_SUB)).ravel()
        count = self.pool[self.slots[mask]].ravel()
        keep = count > 0
        cell, bucket, count = cell[keep], bucket[keep], count[keep]
        order = np.lexsort((bucket, cell))
        return {
            "cell": cell[order],
            "bucket": bucket[order],
            "count": count[order].astype(np.int64),
            "lo": self.lo + 0.0,
            "hi": self.hi + 0.0,
            "nans": self.nans.copy(),
        }

    def quantiles(self, qs: Iterable[float] = QUANTILES) -> np.ndarray:
        """``(len(qs), cells)``: per cell the ``q`` quantiles (numpy.quantile's linear rule
        on bucket midpoints clipped to the minimum and maximum; bound in the module doc).
        NaN where a cell holds a NaN or no value, as numpy.quantile."""
        qs = np.asarray(list(qs), dtype=np.float64)
        nq = qs.size
        n = self.counts()  # (folds the windows)
        nn = np.maximum(n, 1).astype(np.float64)[None, :]
        h = nn * qs[:, None] + (1.0 - qs[:, None]) - 1.0  # numpy's virtual index
        below = np.floor(h)
        top = h >= nn - 1
        k0 = np.where(top, nn - 1, np.maximum(below, 0)).astype(np.int64)
        k1 = np.where(top, nn - 1, np.where(h < 0, 0, below + 1)).astype(np.int64)
        t = h - below
        ranks = np.concatenate([k0, k1]).T  # (cells, 2 nq)
        order = np.argsort(ranks, axis=1, kind="stable")
        found = np.zeros_like(ranks)
        sorted_ranks = np.ascontiguousarray(np.take_along_axis(ranks, order, axis=1))
        _sketch_ranks(self.keys, self.slots, self.used, self.pool, sorted_ranks, found)
        buckets = np.empty_like(found)
        np.put_along_axis(buckets, order, found, axis=1)
        buckets, ranks = buckets.T, ranks.T  # (2 nq, cells)
        lo_val, hi_val = self.lo + 0.0, self.hi + 0.0  # -0.0 as +0.0: the same bits always
        with np.errstate(invalid="ignore", over="ignore"):
            start = _to_float(np.maximum(buckets << _SHIFT, _to_key(lo_val)[None, :]))
            end = _to_float(np.minimum(((buckets + 1) << _SHIFT) - 1, _to_key(hi_val)[None, :]))
            mid = np.where(start == end, start, 0.5 * start + 0.5 * end)
            mid = np.where(ranks == 0, lo_val[None, :], mid)
            mid = np.where(ranks == n[None, :] - 1, hi_val[None, :], mid)
            a, b = mid[:nq], mid[nq:]
            diff = b - a
            out = np.where(t >= 0.5, b - diff * (1 - t), a + diff * t)  # numpy's _lerp
            out = np.where(a == b, a, out)
        out[:, (n == 0) | (self.nans > 0)] = np.nan
        return out


@dataclass
class ChunkStats:
    """What a chunk of consecutive replicates contributes: the count, mean and M2 per cell of
    its blocks (in replicate order) or of subtrees of them, and the chunk's quantile sketch.

    Item ``i`` is made of ``sizes[i]`` consecutive blocks (all 1 as a chunk is reduced;
    ``None`` means so): ``counts[i]`` replicates, ``means[i]`` and ``m2s[i]`` ``(cells,)``.
    ``shape`` is the cell grid ``(T+1, 2N)``. :meth:`premerged` merges the blocks into the
    subtrees of the merge tree that lie within the chunk, which depend on where its blocks
    stand among all blocks: ``offset``, the number of blocks of the chunks before it (None
    while every item is one block, which fits anywhere).
    """

    shape: tuple[int, int]
    counts: np.ndarray
    means: np.ndarray
    m2s: np.ndarray
    sketch: QuantileSketch
    sizes: np.ndarray | None = None
    offset: int | None = None

    def block_sizes(self) -> np.ndarray:
        """Blocks per item (int64)."""
        if self.sizes is None:
            return np.ones(self.counts.size, np.int64)
        return np.asarray(self.sizes, np.int64)

    def premerged(self, offset: int) -> ChunkStats:
        """The same statistics with the chunk's blocks merged into the largest subtrees of the
        merge tree (:class:`StatsAccumulator`) that lie within it, for a chunk whose first
        block is block ``offset`` of all (the blocks of the chunks before it).

        The tree is a binary counter: a subtree covers ``2^k`` blocks from a multiple of
        ``2^k``. Items cut that way and built as the counter builds them enter the counter as
        its own merges would (an item of ``2^k`` blocks at such a place meets only items of
        at least its size below it), so the merged figures are the same bits as those of the
        blocks one by one. A chunk of ``B`` blocks then sends at most about ``2 log2(B)``
        items instead of ``B`` (a sweep's task result crosses between processes)."""
        offset = int(offset)
        if offset < 0:
            raise ValueError(f"offset = {offset}: must be >= 0")
        if self.sizes is not None and (self.block_sizes() != 1).any():
            raise ValueError("the chunk's statistics are merged already")
        blocks = self.counts.size
        sizes, counts, means, m2s = [], [], [], []
        at, end = offset, offset + blocks
        while at < end:
            size = 1
            while at % (2 * size) == 0 and at + 2 * size <= end:
                size *= 2
            stack: list[tuple[int, tuple]] = []
            for j in range(at - offset, at - offset + size):
                _push(stack, (1, (int(self.counts[j]), self.means[j], self.m2s[j])))
            ((_, (n, mean, m2)),) = stack  # 2^k blocks: one complete subtree
            sizes.append(size)
            counts.append(n)
            means.append(mean)
            m2s.append(m2)
            at += size
        cells = self.means.shape[1]
        return ChunkStats(
            self.shape,
            np.asarray(counts, np.int64),
            np.array(means).reshape(len(means), cells),
            np.array(m2s).reshape(len(m2s), cells),
            self.sketch,
            np.asarray(sizes, np.int64),
            offset,
        )


class BlockReducer:
    """Reduces the blocks ``0 .. blocks-1`` of a chunk, given in any order and from several
    threads at once (the step loop's ``on_batch`` callbacks): each block's mean and M2 go to
    its own slot, its values to the calling thread's sketch."""

    def __init__(self, shape: tuple[int, int], blocks: int) -> None:
        self.shape = (int(shape[0]), int(shape[1]))
        self.cells = self.shape[0] * self.shape[1]
        self.counts = np.zeros(blocks, np.int64)
        self.means = np.empty((blocks, self.cells))
        self.m2s = np.empty((blocks, self.cells))
        self._local = threading.local()
        self._sketches: list[QuantileSketch] = []
        self._lock = threading.Lock()

    def _sketch(self) -> QuantileSketch:
        """The calling thread's sketch."""
        sk = getattr(self._local, "sketch", None)
        if sk is None:
            sk = QuantileSketch(self.cells)
            self._local.sketch = sk
            with self._lock:
                self._sketches.append(sk)
        return sk

    def add(self, index: int, levels: np.ndarray) -> None:
        """Blocks ``index, index + 1, ...``: ``levels`` ``(b, T+1, 2N)`` float64 of their
        replicates, :data:`BLOCK` per block (the last one may be shorter)."""
        x = np.ascontiguousarray(levels, dtype=np.float64).reshape(levels.shape[0], -1)
        if x.shape[1] != self.cells:
            raise ValueError(f"block of shape {levels.shape}: cells must be {self.shape}")
        sk = self._sketch()
        for k, a in enumerate(range(0, x.shape[0], BLOCK)):
            i = index + k
            part = x[a : a + BLOCK]
            sk.add_block(part, self.means[i], self.m2s[i])
            self.counts[i] = part.shape[0]

    def result(self) -> ChunkStats:
        """The chunk's statistics (once every block was added and its threads are done)."""
        if not self.counts.all():
            raise ValueError(f"blocks {np.flatnonzero(self.counts == 0)[:5].tolist()} missing")
        sketches = self._sketches or [QuantileSketch(self.cells)]
        total = sketches[0]
        for sk in sketches[1:]:
            total.merge(sk)
        # not compacted: what receives it copies it (StatsAccumulator) or pickles it (without
        # its zeros and windows, QuantileSketch.__getstate__)
        return ChunkStats(self.shape, self.counts, self.means, self.m2s, total)


#: Replicates per call when a chunk already in memory is reduced (several blocks at once).
SLAB = 4 * BLOCK


def stream_reduce(
    scenario, first: int, count: int, seed: int | None, steps: int | None, progress=None,
    threads: int | None = None, design=None,
):  # fmt: skip
    """``(ChunkStats, per-replicate metrics, design)`` of replicates ``first ..
    first + count - 1`` of the aggregate model, streamed
    (:func:`swarmsim.aggregate.stream_aggregate`): each batch of the step loop is reduced on
    the thread that stepped it, its statistics into its block's slot and its thread's sketch,
    its metrics (:class:`swarmsim.metrics.MetricSpec`, mass balance included) into its rows;
    then it is dropped. The same figures, bit for bit, as :func:`reduce_levels` and
    ``swarmsim.sweep.metrics.replicate_metrics`` of ``simulate_aggregate``'s levels, on any
    number of ``threads`` (default numba's). ``design``: the scenario's design when already
    known (the one a previous chunk returned), else it is computed."""
    from swarmsim.aggregate import stream_aggregate
    from swarmsim.metrics import MetricSpec

    steps = scenario.steps if steps is None else int(steps)
    spec = MetricSpec.for_scenario(scenario, steps)
    values = spec.empty(count)
    reducer = BlockReducer((steps + 1, scenario.factory.n_buffers), -(-count // BLOCK))

    def on_batch(at: int, levels: np.ndarray, transit: np.ndarray) -> None:
        i = at - first
        reducer.add(i // BLOCK, levels)
        spec.compute(levels, transit, values[i : i + levels.shape[0]])

    run = stream_aggregate(
        scenario, count, seed, steps, first_replicate=first, on_batch=on_batch,
        progress=progress, threads=threads, design_override=design,
    )  # fmt: skip
    return reducer.result(), spec.frame(values, first), run.design


def reduce_levels(levels: np.ndarray, threads: int | None = None) -> ChunkStats:
    """:class:`ChunkStats` of ``levels`` ``(R, T+1, 2N)``, blocks of :data:`BLOCK` replicates
    from the first, on ``threads`` threads (default numba's thread count)."""
    x = np.asarray(levels, dtype=np.float64)
    if x.ndim != 3 or x.shape[0] < 1:
        raise ValueError(f"levels of shape {x.shape}: (R >= 1, T+1, 2N) expected")
    red = BlockReducer(x.shape[1:], -(-x.shape[0] // BLOCK))
    slabs = range(0, x.shape[0], SLAB)
    threads = max(1, min(threads or numba.get_num_threads(), len(slabs)))

    def work(k: int) -> None:
        for a in slabs[k::threads]:
            red.add(a // BLOCK, x[a : a + SLAB])

    if threads == 1:
        work(0)
    else:
        with ThreadPoolExecutor(threads) as pool:
            list(pool.map(work, range(threads)))
    return red.result()


@dataclass
class LevelStats:
    """Statistics of ``n`` replicates per cell of ``shape`` ``(T+1, 2N)``: ``mean``, ``m2``
    (sum of squared deviations) and the quantile ``sketch``."""

    n: int
    mean: np.ndarray
    m2: np.ndarray
    sketch: QuantileSketch

    @classmethod
    def from_levels(cls, levels: np.ndarray) -> LevelStats:
        """Statistics of the replicates of ``levels`` ``(R, T+1, 2N)``."""
        return merge_stats([reduce_levels(levels)])

    @property
    def std(self) -> np.ndarray:
        """Sample standard deviation (``ddof = 1``; NaN for one replicate)."""
        if self.n < 2:
            return np.full_like(self.mean, np.nan)
        return np.sqrt(self.m2 / (self.n - 1))

    def quantiles(self, qs: Iterable[float] = QUANTILES) -> np.ndarray:
        """``(len(qs), T+1, 2N)`` quantiles (within :data:`RELATIVE_ERROR`, module doc)."""
        return self.sketch.quantiles(qs).reshape(-1, *self.mean.shape)

    def quantile(self, q: float) -> np.ndarray:
        """The ``q`` quantile per cell."""
        return self.quantiles([q])[0]

    def error_statement(self) -> dict:
        """The quantiles' error bound, as summary.json's ``quantile_error``."""
        return error_statement()


def _chan(a: tuple, b: tuple) -> tuple:
    """Pairwise merge of (n, mean, M2), ``a`` first."""
    na, ma, sa = a
    nb, mb, sb = b
    n = na + nb
    d = mb - ma
    return n, ma + d * (nb / n), sa + sb + d * d * (na * nb / n)


def _push(stack: list[tuple[int, tuple]], item: tuple[int, tuple]) -> None:
    """Push ``item`` ``(blocks, (n, mean, M2))`` onto the binary counter ``stack``: merged
    (:func:`_chan`, the one below first) with the item on top while that one has as many
    blocks, as a carry ripples through a binary number."""
    while stack and stack[-1][0] == item[0]:
        width, left = stack.pop()
        item = (width + item[0], _chan(left, item[1]))
    stack.append(item)


class StatsAccumulator:
    """Merges the :class:`ChunkStats` of chunks ``0, 1, 2, ...`` as they arrive, in any order.

    Block moments enter one tree over all blocks in replicate order (a binary counter):
    memory holds one mean/M2 pair per tree level plus the chunks that arrived ahead of their
    turn. A chunk's items may be single blocks or the subtrees :meth:`ChunkStats.premerged`
    made of them (for the place the chunk holds: checked). Sketches are added as they arrive
    (exact integer counts, any order)."""

    def __init__(self) -> None:
        self._next = 0
        self._ahead: dict[int, ChunkStats] = {}
        self._stack: list[tuple[int, tuple]] = []  # (blocks, (n, mean, M2))
        self._blocks = 0  # blocks merged so far
        self._sketch: QuantileSketch | None = None
        self._shape: tuple[int, int] | None = None

    def add(self, index: int, stats: ChunkStats) -> None:
        if self._shape is None:
            self._shape = stats.shape
        elif stats.shape != self._shape:
            raise ValueError(f"chunk {index} has cells {stats.shape}, others {self._shape}")
        if self._sketch is None:  # a copy (the chunk's own stays as it is): its counts
            self._sketch = stats.sketch.compact()
        else:
            self._sketch.merge(stats.sketch)
        self._ahead[index] = stats
        while self._next in self._ahead:
            chunk = self._ahead.pop(self._next)
            if chunk.offset is not None and chunk.offset != self._blocks:
                raise ValueError(
                    f"chunk {self._next} was merged for a place after {chunk.offset} blocks, "
                    f"but {self._blocks} blocks come before it"
                )
            self._next += 1
            sizes = chunk.block_sizes()
            for i in range(sizes.size):
                item = (int(sizes[i]), (int(chunk.counts[i]), chunk.means[i], chunk.m2s[i]))
                if self._stack and self._stack[-1][0] < item[0]:  # (offset checked above)
                    raise ValueError(
                        f"chunk {self._next - 1}: item of {item[0]} blocks out of place"
                    )
                _push(self._stack, item)
                self._blocks += int(sizes[i])

    def result(self) -> LevelStats:
        if self._ahead or not self._stack:
            missing = sorted(self._ahead) or ["all"]
            raise ValueError(f"chunks missing before {missing[0]}: cannot merge yet")
        items = [s for _, s in self._stack]
        out = items[-1]
        for left in reversed(items[:-1]):
            out = _chan(left, out)
        n, mean, m2 = out
        shape = self._shape
        return LevelStats(n, mean.reshape(shape), m2.reshape(shape), self._sketch)


def merge_stats(chunks: Iterable[ChunkStats]) -> LevelStats:
    """The statistics of chunks given in replicate order (the tree of :class:`StatsAccumulator`)."""
    acc = StatsAccumulator()
    for k, s in enumerate(chunks):
        acc.add(k, s)
    return acc.result()


def stats_frame(stats: LevelStats) -> pd.DataFrame:
    """``stats.parquet``: ``step, pp, buffer, mean, std, q05, q50, q95``, one row per step, PP
    and buffer (input first), in that order; units of material."""
    t1, nb = stats.mean.shape
    n = nb // 2
    frame = pd.DataFrame(
        {
            "step": np.repeat(np.arange(t1, dtype=np.int32), nb),
            "pp": np.tile(np.repeat(np.arange(1, n + 1, dtype=np.int32), 2), t1),
            "buffer": pd.Categorical.from_codes(
                np.tile(np.arange(nb) % 2, t1), ["input", "output"]
            ),
            "mean": stats.mean.ravel(),
            "std": stats.std.ravel(),
        }
    )
    qs = stats.quantiles(QUANTILES)
    for q, values in zip(QUANTILES, qs, strict=True):
        frame[f"q{round(q * 100):02d}"] = values.ravel()
    return frame
