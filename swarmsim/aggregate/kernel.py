"""Compiled step loop of the aggregate model (numba), parallel over replicates.

The kernel performs exactly the operations of the NumPy step in
:mod:`swarmsim.aggregate.reference`, in the same order per element, so the two agree to the
last bit for the same uniforms (tests check this). It exists for speed: one pass over each
replicate's state per step instead of some forty array passes, and both cores at once.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

__all__ = ["NORM_ARCTAN", "NORM_LINEAR", "NORM_TANH", "fast_atan", "run_block"]

NORM_ARCTAN, NORM_TANH, NORM_LINEAR = 0, 1, 2
_TWO_OVER_PI = 2.0 / np.pi


# Minimax rational approximation of atan on [0, 0.66] after the classical range reduction
# (Cephes coefficients; relative error below 2e-16 over the reals). libm's atan costs about
# three times as much here and dominates the step when every route is outside its dead zone.
_ATAN_P = (
    -8.750608600031904122785e-1,
    -1.615753718733365076637e1,
    -7.500855792314704667340e1,
    -1.228866684490136173410e2,
    -6.485021904942025371773e1,
)
_ATAN_Q = (
    2.485846490142306297962e1,
    1.650270098316988542046e2,
    4.328810604912902668951e2,
    4.853903996359136964868e2,
    1.945506571482613964425e2,
)
_TAN_3PI_8 = 2.41421356237309504880
_MOREBITS = 6.123233995736765886130e-17


@njit(cache=True, inline="always")
def fast_atan(x: float) -> float:
    """atan(x) to within 2 ulp, for the normalizer (33-b)."""
    if x != x:
        return x
    sign = 1.0
    if x < 0.0:
        x = -x
        sign = -1.0
    if x > _TAN_3PI_8:
        base = math.pi / 2
        extra = _MOREBITS
        x = -1.0 / x
    elif x > 0.66:
        base = math.pi / 4
        extra = 0.5 * _MOREBITS
        x = (x - 1.0) / (x + 1.0)
    else:
        base = 0.0
        extra = 0.0
    z = x * x
    p = (((_ATAN_P[0] * z + _ATAN_P[1]) * z + _ATAN_P[2]) * z + _ATAN_P[3]) * z + _ATAN_P[4]
    q = ((((z + _ATAN_Q[0]) * z + _ATAN_Q[1]) * z + _ATAN_Q[2]) * z + _ATAN_Q[3]) * z + _ATAN_Q[4]
    z = x * z * p / q + x
    return sign * (base + (z + extra))


@njit(cache=True, inline="always")
def _normalize(theta: float, kind: int, theta_max: float) -> float:
    if kind == NORM_ARCTAN:
        return fast_atan(theta) * _TWO_OVER_PI
    if kind == NORM_TANH:
        return math.tanh(theta)
    v = theta / theta_max
    return min(1.0, max(-1.0, v))


@njit(cache=True, parallel=True)
def run_block(
    t0,
    b0,
    b1,
    xi,
    xo,
    ring,
    transit,
    hist_i,
    hist_o,
    uni,
    dly,
    src,
    dst,
    delays,
    trip,
    h,
    gain,
    delta,
    dead_zone,
    norm_kind,
    theta_max,
    flow_i,
    flow_o,
    dist_row,
    dist_i,
    dist_o,
    compensated,
    coef,
    dn,
    levels,
    transit_out,
    detail_row,
    uc_out,
    ua_out,
    chunks,
):
    """Advance every replicate through steps ``t0 + b0 .. t0 + b1 - 1`` of a block of draws
    that starts at step ``t0``, recording ``x(t0+b0+1 .. t0+b1)``.

    Shapes: ``xi, xo`` (R, N); ``ring`` (R, L, N); ``transit`` (R,); ``hist_i, hist_o``
    (R, H, N); ``uni`` (R, nb, M) float32 (row ``b`` holds the draws of step ``t0 + b``);
    ``dly`` (R, nb, M) int64 (trip delays) or empty;
    ``coef`` (H+1, N, 2, 2); ``levels`` (R, T+1, 2N); ``transit_out`` (R, T+1);
    ``dist_row`` (T+1,) index into ``dist_i/dist_o`` (K, N) or -1; ``detail_row`` (R,) row of
    ``uc_out/ua_out`` (K, T, M) or -1. ``chunks``: blocks of replicates run in parallel
    (a few per thread).
    """
    r_count, n = xi.shape
    m = src.shape[0]
    ring_len = ring.shape[1]
    hist_len = hist_i.shape[1]
    # Scratch arrays once per chunk of replicates, not once per replicate: a call over a
    # slice of a few steps (the progress bar) would otherwise spend most of its time in
    # allocation (about 7 ms per call at R = 3,000).
    # (``chunks`` is an argument: numba.get_num_threads() in here would stop the caching)
    chunks = max(1, min(r_count, chunks))
    for c in prange(chunks):
        yi = np.empty(n)
        yo = np.empty(n)
        uc = np.empty(m)
        ua = np.empty(m)
        out_o = np.empty(n)
        arr0 = np.empty(n)
        for r in range(c * r_count // chunks, (c + 1) * r_count // chunks):
            for b in range(b0, b1):
                t = t0 + b
                # 1. imbalance signals
                if compensated:
                    for i in range(n):
                        a_i = 0.0
                        a_o = 0.0
                        for lag in range(dn[i] + 1):
                            if lag == 0:
                                s_i = xi[r, i]
                                s_o = xo[r, i]
                            else:
                                slot = (t - lag) % hist_len
                                s_i = hist_i[r, slot, i]
                                s_o = hist_o[r, slot, i]
                            a_i += coef[lag, i, 0, 0] * s_i
                            a_i += coef[lag, i, 0, 1] * s_o
                            a_o += coef[lag, i, 1, 0] * s_i
                            a_o += coef[lag, i, 1, 1] * s_o
                        yi[i] = a_i
                        yo[i] = a_o
                else:
                    for i in range(n):
                        yi[i] = xi[r, i]
                        yo[i] = xo[r, i]
                # 2.-3. guidance with dead zone, one actuator draw per route
                drow = detail_row[r]
                for e in range(m):
                    y = yo[src[e]] - yi[dst[e]]
                    if dead_zone and abs(y) < delta[e]:
                        u = 0.0
                    else:
                        u = _normalize(y * gain[e], norm_kind, theta_max)
                    uc[e] = u
                    w = np.float64(uni[r, b, e])
                    ua[e] = (1.0 if w < u else 0.0) - (1.0 if w < -u else 0.0)
                    if drow >= 0:
                        uc_out[drow, t, e] = u
                        ua_out[drow, t, e] = ua[e]
                # 4. production and flows
                for i in range(n):
                    p = (xi[r, i] - xo[r, i]) * h[i]
                    xi[r, i] = xi[r, i] - p + flow_i[i]
                    xo[r, i] = xo[r, i] + p + flow_o[i]
                    out_o[i] = 0.0
                    arr0[i] = 0.0
                # dispatches leave O^s now; arrivals land in I^d after their delay
                if compensated:
                    hs = t % hist_len
                    for i in range(n):
                        hist_i[r, hs, i] = 0.0
                        hist_o[r, hs, i] = 0.0
                tr = transit[r]
                for e in range(m):
                    v = ua[e]
                    if v == 0.0:
                        continue
                    out_o[src[e]] += v
                    tr += v
                    if compensated:
                        hist_i[r, hs, dst[e]] += v
                        hist_o[r, hs, src[e]] -= v
                    d = dly[r, b, e] if trip else delays[e]
                    if d == 0:
                        arr0[dst[e]] += v
                        tr -= v
                    else:
                        ring[r, (t + d) % ring_len, dst[e]] += v
                for i in range(n):
                    xo[r, i] -= out_o[i]
                    xi[r, i] += arr0[i]
                if ring_len > 1:
                    slot = t % ring_len
                    for i in range(n):
                        v = ring[r, slot, i]
                        if v != 0.0:
                            xi[r, i] += v
                            tr -= v
                            ring[r, slot, i] = 0.0
                transit[r] = tr
                # disturbances of step t+1, then record x(t+1)
                k = dist_row[t + 1]
                for i in range(n):
                    if k >= 0:
                        xi[r, i] += dist_i[k, i]
                        xo[r, i] += dist_o[k, i]
                    levels[r, t + 1, 2 * i] = xi[r, i]
                    levels[r, t + 1, 2 * i + 1] = xo[r, i]
                transit_out[r, t + 1] = tr
