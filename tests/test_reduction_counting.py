"""The windows' direct count (``_count_slots``: two rows of a block side by side, unsigned
offsets): every slot of every row counted once, for blocks of any number of rows (odd ones:
the last row alone), checked against numpy's ``add.at`` of the same slots."""

from __future__ import annotations

import numpy as np
import pytest

from swarmsim.reduction import WINDOW, _count_slots


def _numpy_count(slot: np.ndarray, win: np.ndarray) -> np.ndarray:
    out = win.astype(np.int64)
    cells = np.broadcast_to(np.arange(slot.shape[1]), slot.shape)
    np.add.at(out, (cells.ravel(), slot.ravel().astype(np.int64)), 1)
    return out


@pytest.mark.parametrize("rows", [1, 2, 3, 17, 63, 64])
def test_every_slot_of_every_row_is_counted_once(rows):
    rng = np.random.default_rng(31 + rows)
    cells = 257
    slot = rng.integers(0, WINDOW + 1, (rows, cells)).astype(np.int8)  # WINDOW: outside
    slot[:, :5] = WINDOW  # whole columns outside,
    slot[:, 5:9] = 0  # and in the first bucket (one bucket: counts in a chain)
    win = rng.integers(0, 100, (cells, WINDOW + 1)).astype(np.int16)  # counts already there
    want = _numpy_count(slot, win)
    _count_slots(slot, win)
    np.testing.assert_array_equal(win, want)


def test_the_check_sees_a_row_left_out():
    """The comparison can fail: counting a block of 3 rows as if it had 2 (the odd row
    dropped) differs from numpy's count."""
    rng = np.random.default_rng(39)
    slot = rng.integers(0, WINDOW + 1, (3, 50)).astype(np.int8)
    win = np.zeros((50, WINDOW + 1), np.int16)
    _count_slots(slot[:2], win)
    assert not np.array_equal(win, _numpy_count(slot, np.zeros_like(win)))
    _count_slots(slot[2:], win)
    np.testing.assert_array_equal(win, _numpy_count(slot, np.zeros_like(win)))
