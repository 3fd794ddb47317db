"""The compensator output over a batch's replicates (``compensator_output_lanes``, what the
aggregate kernel's vector loop compiles) equals the one definition, ``compensator_output``
called per replicate, bit for bit: on generated PPs (the coefficients of Proposition 8 for
several h and d, PPs without a compensator, and arbitrary coefficients), histories and steps,
in Python and compiled. A reassociated sum is shown to differ on the same cases, so the
comparison can fail where it should."""

from __future__ import annotations

import numba
import numpy as np
import pytest

from swarmsim.aggregate.kernel import _signals
from swarmsim.control import jit
from swarmsim.theory.compensator import (
    DelayCompensator,
    compensator_output,
    compensator_output_lanes,
)

LANES = 37  # not a multiple of a vector's width: the loops' remainders are covered too


@numba.njit
def _scalar_compiled(coef, dn, xi, xo, hist_i, hist_o, t, yi, yo):
    """The scalar definition compiled, per PP and replicate (the kernel's former form)."""
    for i in range(xi.shape[0]):
        for r in range(xi.shape[1]):
            yi[i, r], yo[i, r] = jit.compensator_output(
                coef[i], xi[i, r], xo[i, r], hist_i[i, :, r], hist_o[i, :, r], t, dn[i]
            )


def generated_case(seed: int):
    """PPs with a compensator of (h, d) drawn at random, one without (identity, d = 0), one
    with arbitrary coefficients; levels and a history of reals (whose sums depend on their
    order), a step ``t`` before or after the ring first wraps."""
    rng = np.random.default_rng(seed)
    n = 5
    ds = [int(v) for v in rng.integers(1, 8, size=n)]
    ds[1] = 0
    hist_len = max(ds)
    coef = np.zeros((n, hist_len + 1, 4))
    coef[:, 0] = (1.0, 0.0, 0.0, 1.0)
    for i, d in enumerate(ds):
        if d:
            coef[i, : d + 1] = DelayCompensator(float(rng.uniform(0.02, 0.48)), d).lag_coefficients
    coef[n - 1, : ds[n - 1] + 1] = rng.normal(size=(ds[n - 1] + 1, 4))
    xi = rng.uniform(-30, 60, size=(n, LANES))
    xo = rng.uniform(-30, 60, size=(n, LANES))
    hist_i = rng.normal(scale=3.0, size=(n, hist_len, LANES))
    hist_o = rng.normal(scale=3.0, size=(n, hist_len, LANES))
    t = int(rng.integers(0, 3 * hist_len))
    return coef, np.array(ds, dtype=np.int64), xi, xo, hist_i, hist_o, t


def per_replicate(coef, dn, xi, xo, hist_i, hist_o, t):
    """The one definition in Python, element by element (floats)."""
    n, lanes = xi.shape
    yi, yo = np.empty((n, lanes)), np.empty((n, lanes))
    for i in range(n):
        for r in range(lanes):
            yi[i, r], yo[i, r] = compensator_output(
                coef[i], xi[i, r], xo[i, r], hist_i[i, :, r], hist_o[i, :, r], t, int(dn[i])
            )
    return yi, yo


@pytest.mark.parametrize("seed", range(12))
def test_lanes_equal_the_definition_bit_for_bit(seed):
    case = generated_case(seed)
    coef, dn, xi, xo, hist_i, hist_o, t = case
    want_i, want_o = per_replicate(*case)
    n = xi.shape[0]

    kernel_i, kernel_o = np.empty((n, LANES)), np.empty((n, LANES))
    _signals(coef, dn, xi, xo, hist_i, hist_o, t, kernel_i, kernel_o)  # the kernel's routine
    python_i, python_o = np.empty((n, LANES)), np.empty((n, LANES))
    for i in range(n):
        compensator_output_lanes(
            coef[i], xi[i], xo[i], hist_i[i], hist_o[i], t, int(dn[i]), python_i[i], python_o[i]
        )
    scalar_i, scalar_o = np.empty((n, LANES)), np.empty((n, LANES))
    _scalar_compiled(coef, dn, xi, xo, hist_i, hist_o, t, scalar_i, scalar_o)

    for got_i, got_o in ((kernel_i, kernel_o), (python_i, python_o), (scalar_i, scalar_o)):
        # bits, not values: -0.0 and 0.0 would compare equal as floats
        assert got_i.tobytes() == want_i.tobytes()
        assert got_o.tobytes() == want_o.tobytes()
    assert np.array_equal(want_i[1], xi[1]) and np.array_equal(want_o[1], xo[1])  # identity


def test_a_reassociated_sum_is_caught():
    """The same sums with each lag's two terms added first (``y + (a + b)``, what fastmath
    may do) differ in the last bits on these cases: the comparison above can fail."""
    differing = 0
    for seed in range(12):
        coef, dn, xi, xo, hist_i, hist_o, t = generated_case(seed)
        want_i, _ = per_replicate(coef, dn, xi, xo, hist_i, hist_o, t)
        size = hist_i.shape[1]
        for i in range(xi.shape[0]):
            c = coef[i]
            y = c[0, 0] * xi[i] + c[0, 1] * xo[i]
            for lag in range(1, int(dn[i]) + 1):
                s = (t - lag) % size
                y = y + (c[lag, 0] * hist_i[i, s] + c[lag, 1] * hist_o[i, s])
            differing += int(np.count_nonzero(y != want_i[i]))
    assert differing > 0
