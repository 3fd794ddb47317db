"""The fold of the quantile sketch's windows into its octave rows (``_fold_windows``) looks
each window's (at most two) octaves up once instead of bucket by bucket. It must leave the
sketch exactly as moving the counts one bucket at a time does: the same octaves added in the
same order (the layout of ``keys``, ``slots``, ``used``, ``state``), the same counts in the
pool, the windows cleared, and the same resumption when the sketch runs out of room.
Checked against that bucket-by-bucket fold written out here in Python."""

from __future__ import annotations

import numpy as np
import pytest

from swarmsim.reduction import MANTISSA_BITS, WINDOW, QuantileSketch

_SUB = 1 << MANTISSA_BITS


def _fold_by_bucket(sk: QuantileSketch, descending: bool = False) -> None:
    """The fold, one bucket at a time in ascending key order per cell (as the sketch did
    before), in plain Python, growing the sketch as it needs (in place)."""
    for c in range(sk.cells):
        for k in range(WINDOW)[:: -1 if descending else 1]:
            n = int(sk.win[c, k])
            if n == 0:
                continue
            key = int(sk.base[c]) + k
            octave = key >> MANTISSA_BITS
            used = int(sk.used[c])
            found = [i for i in range(used) if sk.keys[c, i] == octave]
            if found:
                row = int(sk.slots[c, found[0]])
            else:
                if used == sk.keys.shape[1]:
                    sk._reserve(used + 1, 0)
                if sk.state[0] == sk.pool.shape[0]:
                    sk._reserve(0, sk.pool.shape[0] + 1)
                row = int(sk.state[0])
                sk.state[0] += 1
                sk.keys[c, used] = octave
                sk.slots[c, used] = row
                sk.used[c] = used + 1
            sk.pool[row, key & (_SUB - 1)] += n
        sk.win[c, :] = 0


def _layout(sk: QuantileSketch) -> dict[str, np.ndarray]:
    k = int(sk.used.max(initial=0))
    rows = int(sk.state[0])
    return {
        "keys": sk.keys[:, :k].copy(),
        "slots": sk.slots[:, :k].copy(),
        "used": sk.used.copy(),
        "state": sk.state.copy(),
        "pool": sk.pool[:rows].copy(),
        "win": sk.win.copy(),
    }


def _sketch_with_windows(
    rng: np.random.Generator, cells: int, bases: np.ndarray, fill
) -> QuantileSketch:
    """A sketch of ``cells`` cells whose windows start at the keys ``bases`` (any offset in
    an octave: some windows straddle two octaves, some not) and hold the counts ``fill``
    returns, with a few octave rows already in use (from values outside windows)."""
    sk = QuantileSketch(cells)
    sk.base = bases.astype(np.int64)
    sk.win = np.zeros((cells, WINDOW + 1), np.int16)
    sk.win[:, :WINDOW] = fill(rng, (cells, WINDOW))
    sk.win[:, WINDOW] = rng.integers(0, 3, cells)  # values outside: already in the rows
    for c in range(0, cells, 3):  # octaves already present, below, in and above the window
        for octave in rng.choice(
            [
                (bases[c] >> MANTISSA_BITS) - 1,
                bases[c] >> MANTISSA_BITS,
                (bases[c] >> MANTISSA_BITS) + 1,
            ],
            size=rng.integers(1, 3),
            replace=False,
        ):
            used = int(sk.used[c])
            if used == sk.keys.shape[1]:
                break
            sk.keys[c, used] = octave
            sk.slots[c, used] = sk.state[0]
            sk.pool[sk.state[0]] = rng.integers(0, 5, _SUB)
            sk.used[c] = used + 1
            sk.state[0] += 1
    return sk


def _fills():
    return {
        "dense": lambda rng, shape: rng.integers(0, 20, shape),
        "sparse": lambda rng, shape: rng.integers(0, 20, shape) * (rng.random(shape) < 0.1),
        "lower only": lambda rng, shape: np.where(
            np.arange(WINDOW) < 8, rng.integers(1, 9, shape), 0
        ),
        "upper only": lambda rng, shape: np.where(
            np.arange(WINDOW) > 55, rng.integers(1, 9, shape), 0
        ),
        "empty": lambda rng, shape: np.zeros(shape, np.int64),
    }


@pytest.mark.parametrize("name", list(_fills()))
def test_fold_leaves_the_layout_of_the_bucket_by_bucket_fold(name):
    rng = np.random.default_rng(21)
    cells = 300
    # keys of positive and negative values; offsets 0 .. 127 in the octave (WINDOW = 63:
    # from offset 66 on a window straddles two octaves)
    bases = np.concatenate(
        [
            (rng.integers(-5000, 5000, cells // 2) << MANTISSA_BITS)
            + rng.integers(0, _SUB, cells // 2),
            (rng.integers(-5000, 5000, cells - cells // 2) << MANTISSA_BITS)
            + np.arange(cells - cells // 2) % _SUB,
        ]
    )
    fill = _fills()[name]
    want = _sketch_with_windows(np.random.default_rng(22), cells, bases, fill)
    got = _sketch_with_windows(np.random.default_rng(22), cells, bases, fill)
    _fold_by_bucket(want)
    got._fold()
    a, b = _layout(want), _layout(got)
    for field in a:
        np.testing.assert_array_equal(b[field], a[field], err_msg=field)
    assert not got.win.any()


def test_fold_resumes_where_the_sketch_ran_out_of_room():
    """A sketch with no spare octave slots nor pool rows: the fold stops at the first cell
    that needs a new octave, the sketch grows, the fold goes on from that cell; the end is
    the bucket-by-bucket fold's."""
    rng = np.random.default_rng(23)
    cells = 50
    bases = (rng.integers(-100, 100, cells) << MANTISSA_BITS) + 100  # straddling two octaves
    fill = _fills()["dense"]
    want = _sketch_with_windows(np.random.default_rng(24), cells, bases, fill)
    got = _sketch_with_windows(np.random.default_rng(24), cells, bases, fill)
    for sk in (want, got):  # no room left anywhere
        sk.pool = sk.pool[: int(sk.state[0])].copy()
    grown = []
    real = got._grow
    got._grow = lambda c: (grown.append(c), real(c))[-1]
    _fold_by_bucket(want)
    got._fold()
    assert len(grown) > 0  # the resumption was taken
    a, b = _layout(want), _layout(got)
    for field in a:
        np.testing.assert_array_equal(b[field], a[field], err_msg=field)


def test_the_check_sees_a_fold_that_adds_octaves_in_another_order():
    """The layout comparison can fail: folding each window's buckets in descending order
    (the upper octave of a straddling window added first) gives the same counts but
    another layout, and the comparison catches it."""
    cells = 40
    bases = (np.random.default_rng(25).integers(-100, 100, cells) << MANTISSA_BITS) + 100
    fill = _fills()["dense"]
    want = _sketch_with_windows(np.random.default_rng(26), cells, bases, fill)
    bad = _sketch_with_windows(np.random.default_rng(26), cells, bases, fill)
    _fold_by_bucket(want)
    _fold_by_bucket(bad, descending=True)
    a, b = _layout(want), _layout(bad)
    assert np.array_equal(np.sort(a["pool"].sum(axis=1)), np.sort(b["pool"].sum(axis=1)))
    assert not np.array_equal(a["keys"], b["keys"])
