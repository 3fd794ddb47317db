"""Compiled step loop of the aggregate model (numba), over a batch of replicates.

The kernel performs exactly the operations of the NumPy step in
:mod:`swarmsim.aggregate.reference`, in the same order per element, so the two agree to the
last bit for the same uniforms (tests check this). It exists for speed: one pass over a
batch's state per step instead of some forty array passes. It releases the GIL (``nogil``):
:mod:`swarmsim.aggregate.compiled` runs batches of replicates on several threads at once,
each drawing its batch's uniforms and stepping it. Plain threads, not numba's
``parallel=True``: the draws run in parallel too, and no OpenMP runtime is loaded (a process
that has run an OpenMP parallel region cannot safely fork a child that runs one).

Layout: the batch's replicates are the innermost axis of its state (``xi[i, r]``, ``ring[slot,
i, r]``), and every loop over them is innermost, so that LLVM vectorizes them: each PP's or
route's operations run over the batch's replicates several at a time, element by element the
same operations in the same order (no fastmath, nothing reassociated: the bits stay those of
the reference). The branches of a law that differ between replicates (the dead zone, the
range reduction of atan, the actuator's draw) become selects; the ones that do not (the
normalizer, K = 1) are taken outside those loops, by calling the law with its code as a
constant. The compensator output of Procedure 2 runs over a PP's (H, b) history lag by lag,
the replicates inside (:func:`~swarmsim.theory.compensator.compensator_output_lanes`; called
per replicate on strided history slices it kept the compensated loop scalar). Division
follows IEEE (``error_model="numpy"``): a zero-divisor check would keep the loops scalar, and
no division of the laws sees a zero divisor on a path it takes.

The laws it applies (the guidance with its normalizer and dead zone, the compensator output,
the actuator's draw) are not written here: it calls their one definition, compiled
(:mod:`swarmsim.control.jit`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from swarmsim.control.jit import (
    LAWS_DIGEST,
    compensator_output,
    compensator_output_lanes,
    guidance,
    swarm_draw,
)
from swarmsim.control.laws import ARCTAN, LINEAR, TANH

__all__ = [
    "CHUNK_VALUES",
    "ROW_LANES",
    "StepRecords",
    "StepState",
    "StepTables",
    "run_block",
    "run_rows",
]


class StepTables(NamedTuple):
    """What the step loops read and never write, the same for every batch of a run: routes
    ``e = 0..M-1`` between PPs ``i = 0..N-1``, the laws' parameters, the flows, the
    disturbances and the compensator (a tuple, so that numba passes it as one argument)."""

    src: np.ndarray  #: (M,) int64, the PP route ``e`` takes material from
    dst: np.ndarray  #: (M,) int64, the PP it brings the material to
    delays: np.ndarray  #: (M,) int64, its fixed transit delay (control steps)
    trip: bool  #: delays drawn per trip (the loops' ``dly``) instead of ``delays``
    h: np.ndarray  #: (N,) production gain of each PP
    gain: np.ndarray  #: (M,) guidance gain of each route
    delta: np.ndarray  #: (M,) its dead zone (units of material)
    norm_kind: int  #: the normalizer's code (swarmsim.control.laws)
    theta_max: float  #: the normalizer's parameter
    vehicles: int  #: the actuator's K per route (1: the actuator (8))
    flow_i: np.ndarray  #: (N,) exogenous inflow into each input buffer per step (units)
    flow_o: np.ndarray  #: (N,) exogenous flow into each output buffer per step (units)
    dist_row: np.ndarray  #: (T+2,) int64, the row of ``dist_i, dist_o`` at each step, or -1
    dist_i: np.ndarray  #: (K, N) disturbances of the input buffers (units)
    dist_o: np.ndarray  #: (K, N) disturbances of the output buffers (units)
    compensated: bool  #: whether any PP has a delay compensator (Procedure 2)
    #: (N, H+1, 4): PP ``i``'s compensator ``coef`` of
    #: :func:`~swarmsim.theory.compensator.compensator_output`, identity at lag 0 without one
    coef: np.ndarray
    dn: np.ndarray  #: (N,) int64, each PP's nominal delay (0: no compensator)


class StepState(NamedTuple):
    """A batch's state, advanced in place by the step loops. Shapes for ``b`` replicates,
    innermost (:func:`run_block`); :func:`run_rows` takes the replicates outermost, the
    same axes otherwise in the same order (``xi`` (b, N), ``ring`` (b, L, N), ``hist_i``
    (b, N, H))."""

    xi: np.ndarray  #: (N, b) input buffers (units)
    xo: np.ndarray  #: (N, b) output buffers (units)
    ring: np.ndarray  #: (L, N, b) material in transit, by the step slot it arrives in
    transit: np.ndarray  #: (b,) material in transit, in all
    hist_i: np.ndarray  #: (N, H, b) the compensator's history of input-buffer flows
    hist_o: np.ndarray  #: (N, H, b) the same for the output buffers


class StepRecords(NamedTuple):
    """What the step loops write for a batch of ``b`` replicates."""

    levels: np.ndarray  #: (b, T+1, 2N) x(t), buffers ``2i`` (input) and ``2i+1`` (output)
    transit_out: np.ndarray  #: (b, T+1) material in transit at each step
    detail_row: np.ndarray  #: (b,) int64, the row of ``uc_out, ua_out`` of each, or -1
    uc_out: np.ndarray  #: (K, T, M) guidance probabilities of the detailed replicates
    ua_out: np.ndarray  #: (K, T, M) actuator moves of the detailed replicates


#: Batches of fewer replicates than this run in :func:`run_rows` (replicates outermost).
ROW_LANES = 8
#: Values (float64) a chunk of steps keeps in the step loop's buffers (the uniforms and the
#: levels of its steps, over the batch's replicates): 128 KB, well inside a core's L2 cache.
CHUNK_VALUES = 16_384


# A compiled function's cache entry is keyed on its closure's values, pickled. Only values
# that pickle the same in every process may be closed over: a numba dispatcher pickles with
# an id drawn afresh in each process, so a function closing over one missed the cache in
# every new process and was compiled again (about 6 s for the compensated loop), adding a
# new entry each time. The compiled functions below close over the laws' digest and
# constants only, and call each other through module globals.


def _route_loop(kind: int, single: bool, laws_digest: str):
    """One route's guidance and actuator draw for every replicate of the batch, with the
    normalizer's code ``kind`` (-1: the one passed at run time) and K = 1 (``single``) as
    constants of the compiled loop; cached, keyed on ``laws_digest`` (so an edit of a law
    recompiles it). One law call per compiled function: numba's inlining of a function with
    a loop at several call sites of one function breaks its variables' scopes (the swarm
    draw came out wrong)."""

    @njit(cache=True, nogil=True, error_model="numpy")
    def loop(sy_i, sy_o, w, uc, ua, e, s, d, g, dz, norm_kind, theta_max, vehicles):
        if len(laws_digest) == 0:  # never: the digest keys this function's cache too
            return
        code = norm_kind if kind < 0 else kind
        count = 1 if single else vehicles
        for r in range(w.shape[1]):
            u = guidance(sy_o[s, r] - sy_i[d, r], g, dz, code, theta_max)
            uc[e, r] = u
            ua[e, r] = swarm_draw(u, w[e, r], count)

    return loop


_arctan_k1 = _route_loop(ARCTAN, True, LAWS_DIGEST)
_linear_k1 = _route_loop(LINEAR, True, LAWS_DIGEST)
_tanh_k1 = _route_loop(TANH, True, LAWS_DIGEST)
_any_law = _route_loop(-1, False, LAWS_DIGEST)


def _compile_routes(laws_digest: str):
    """:func:`_routes`, cached and keyed on ``laws_digest`` (it links the route loops' code,
    so an edit of a law must recompile it as well)."""

    @njit(cache=True, nogil=True, error_model="numpy")
    def routes(sy_i, sy_o, w, uc, ua, src, dst, gain, delta, norm_kind, theta_max, vehicles):
        """Guidance and actuator draw of every route for every replicate of the batch:
        ``uc[e, r]``, ``ua[e, r]`` from the signals ``sy_i, sy_o`` (N, b) and the uniforms
        ``w`` (M, b). Each loop over replicates is one law's straight-line code."""
        if len(laws_digest) == 0:  # never: the digest keys this function's cache too
            return
        single = vehicles == 1
        for e in range(src.shape[0]):
            s, d, g, dz = src[e], dst[e], gain[e], delta[e]
            if single and norm_kind == ARCTAN:
                _arctan_k1(sy_i, sy_o, w, uc, ua, e, s, d, g, dz, norm_kind, theta_max, vehicles)
            elif single and norm_kind == LINEAR:
                _linear_k1(sy_i, sy_o, w, uc, ua, e, s, d, g, dz, norm_kind, theta_max, vehicles)
            elif single and norm_kind == TANH:
                _tanh_k1(sy_i, sy_o, w, uc, ua, e, s, d, g, dz, norm_kind, theta_max, vehicles)
            else:
                _any_law(sy_i, sy_o, w, uc, ua, e, s, d, g, dz, norm_kind, theta_max, vehicles)

    return routes


_routes = _compile_routes(LAWS_DIGEST)


def _compile_signals(laws_digest: str):
    """:func:`_signals`, cached and keyed on ``laws_digest`` (an edit of the compensator's
    law recompiles it)."""

    @njit(cache=True, nogil=True, error_model="numpy")
    def signals(coef, dn, xi, xo, hist_i, hist_o, t, yi, yo):
        """The imbalance signals of Procedure 2, every PP for every replicate of the batch:
        ``yi[i], yo[i]`` (b,) the compensator output of PP ``i`` at step ``t`` from its levels
        ``xi[i], xo[i]`` and its inputs' history ``hist_i[i], hist_o[i]`` (H, b), by
        :func:`~swarmsim.theory.compensator.compensator_output_lanes` (lags outside,
        replicates inside: the loops over replicates vectorize)."""
        if len(laws_digest) == 0:  # never: the digest keys this function's cache too
            return
        for i in range(xi.shape[0]):
            compensator_output_lanes(
                coef[i], xi[i], xo[i], hist_i[i], hist_o[i], t, dn[i], yi[i], yo[i]
            )

    return signals


_signals = _compile_signals(LAWS_DIGEST)


def _compile(laws_digest: str):
    """The step loops, compiled and cached; their cache entries are keyed on ``laws_digest``
    (a closure variable), so an edit of a law recompiles them."""

    @njit(cache=True, nogil=True)
    def run_rows(t0, b0, b1, state, uni, dly, tables, out):
        """The step loop for batches of a few replicates (replicates outermost, state
        ``xi[r, i]``): where a batch has too few replicates to fill the vector loops of
        :func:`run_block` (the large factories of few replicates), their per-loop costs
        would dominate. Same operations, same order, same bits; the arguments are those of
        :func:`run_block`, the state's arrays in the replicate-outermost layout of
        :class:`StepState`.
        """
        xi, xo, ring, transit, hist_i, hist_o = state
        levels, transit_out, detail_row, uc_out, ua_out = out
        (src, dst, delays, trip, h, gain, delta, norm_kind, theta_max, vehicles,
         flow_i, flow_o, dist_row, dist_i, dist_o, compensated, coef, dn) = tables  # fmt: skip
        r_count, n = xi.shape
        m = src.shape[0]
        ring_len = ring.shape[1]
        if len(laws_digest) == 0:  # never: the digest only keys the cache (see _compile)
            return
        hist_len = hist_i.shape[2]
        yi = np.empty(n)
        yo = np.empty(n)
        uc = np.empty(m)
        ua = np.empty(m)
        out_o = np.empty(n)
        arr0 = np.empty(n)
        for r in range(r_count):
            if t0 + b0 == 0:
                for i in range(n):
                    levels[r, 0, 2 * i] = xi[r, i]
                    levels[r, 0, 2 * i + 1] = xo[r, i]
                transit_out[r, 0] = transit[r]
            for b in range(b0, b1):
                t = t0 + b
                # 1. imbalance signals
                if compensated:
                    for i in range(n):
                        yi[i], yo[i] = compensator_output(
                            coef[i], xi[r, i], xo[r, i], hist_i[r, i], hist_o[r, i], t, dn[i]
                        )
                else:
                    for i in range(n):
                        yi[i] = xi[r, i]
                        yo[i] = xo[r, i]
                # 2.-3. guidance with dead zone, one actuator draw per route (one uniform)
                drow = detail_row[r]
                for e in range(m):
                    y = yo[src[e]] - yi[dst[e]]
                    u = guidance(y, gain[e], delta[e], norm_kind, theta_max)
                    uc[e] = u
                    # the actuator: (8) for K = 1, the swarm's binomial count otherwise
                    ua[e] = swarm_draw(u, np.float64(uni[r, b, e]), vehicles)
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
                        hist_i[r, i, hs] = 0.0
                        hist_o[r, i, hs] = 0.0
                tr = transit[r]
                for e in range(m):
                    v = ua[e]
                    if v == 0.0:
                        continue
                    out_o[src[e]] += v
                    tr += v
                    if compensated:
                        hist_i[r, dst[e], hs] += v
                        hist_o[r, src[e], hs] -= v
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

    @njit(cache=True, nogil=True, error_model="numpy")
    def run_block(t0, b0, b1, state, uni, dly, tables, out):
        """Advance every replicate of the batch through steps ``t0 + b0 .. t0 + b1 - 1`` of a
        block of draws that starts at step ``t0``, recording ``x(t0+b0+1 .. t0+b1)`` (and
        ``x(0)``, the state given, when ``t0 + b0 == 0``: the worker threads, not the caller,
        first touch the output's memory).

        ``state``: the batch's :class:`StepState`, replicates innermost, advanced in place;
        ``uni`` (b, nb, M) float32: row ``k`` of a replicate holds its draws of step
        ``t0 + k``, as its generator made them; ``dly`` (b, nb, M) int64: the trip delays of
        those steps (read only when ``tables.trip``); ``tables``: the run's
        :class:`StepTables`; ``out``: the batch's :class:`StepRecords`, written.
        """
        xi, xo, ring, transit, hist_i, hist_o = state
        levels, transit_out, detail_row, uc_out, ua_out = out
        (src, dst, delays, trip, h, gain, delta, norm_kind, theta_max, vehicles,
         flow_i, flow_o, dist_row, dist_i, dist_o, compensated, coef, dn) = tables  # fmt: skip
        n, lanes = xi.shape
        m = src.shape[0]
        ring_len = ring.shape[0]
        if len(laws_digest) == 0:  # never: the digest only keys the cache (see _compile)
            return
        hist_len = hist_i.shape[1]
        yi = np.empty((n, lanes))
        yo = np.empty((n, lanes))
        uc = np.empty((m, lanes))
        ua = np.empty((m, lanes))
        out_o = np.empty((n, lanes))
        arr0 = np.zeros((n, lanes))
        zero_delay = trip
        for e in range(m):
            if delays[e] == 0:
                zero_delay = True
        detailed = False
        for r in range(lanes):
            if detail_row[r] >= 0:
                detailed = True
        if t0 + b0 == 0:
            for r in range(lanes):
                for i in range(n):
                    levels[r, 0, 2 * i] = xi[i, r]
                    levels[r, 0, 2 * i + 1] = xo[i, r]
                transit_out[r, 0] = transit[r]
        # Steps run in chunks: a chunk's uniforms are read per replicate (each replicate's
        # row of draws is contiguous) into w, replicates innermost, and its levels gathered
        # in rec the same way, then written out replicate by replicate, each a contiguous
        # run of the replicate's (T+1, 2N) rows. Reading and writing a batch's 64 replicates
        # a step at a time instead took most of the time: 64 streams at once defeat the
        # hardware's prefetchers.
        chunk = max(1, min(b1 - b0, CHUNK_VALUES // max(1, (2 * n + m + 1) * lanes)))
        w = np.empty((chunk, m, lanes))
        rec = np.empty((chunk, 2 * n, lanes))
        rec_t = np.empty((chunk, lanes))
        for c0 in range(b0, b1, chunk):
            c1 = min(b1, c0 + chunk)
            for r in range(lanes):
                for k in range(c1 - c0):
                    for e in range(m):
                        w[k, e, r] = np.float64(uni[r, c0 + k, e])
            for b in range(c0, c1):
                t = t0 + b
                wk = w[b - c0]
                # 1. imbalance signals
                if compensated:
                    _signals(coef, dn, xi, xo, hist_i, hist_o, t, yi, yo)
                    # 2.-3. guidance with dead zone, one actuator draw per route (one uniform)
                    _routes(
                        yi, yo, wk, uc, ua, src, dst, gain, delta, norm_kind, theta_max, vehicles
                    )
                else:
                    _routes(
                        xi, xo, wk, uc, ua, src, dst, gain, delta, norm_kind, theta_max, vehicles
                    )
                if detailed:
                    for r in range(lanes):
                        drow = detail_row[r]
                        if drow >= 0:
                            for e in range(m):
                                uc_out[drow, t, e] = uc[e, r]
                                ua_out[drow, t, e] = ua[e, r]
                # 4. production and flows
                for i in range(n):
                    hh, fi, fo = h[i], flow_i[i], flow_o[i]
                    for r in range(lanes):
                        p = (xi[i, r] - xo[i, r]) * hh
                        xi[i, r] = xi[i, r] - p + fi
                        xo[i, r] = xo[i, r] + p + fo
                        out_o[i, r] = 0.0
                # dispatches leave O^s now; arrivals land in I^d after their delay. Every
                # sum below adds unit counts (small integers, exact in any order), and adding
                # a route's 0 changes no sum, so the order of routes is free here.
                t_ring = t % ring_len
                if compensated:
                    hs = t % hist_len
                    for i in range(n):
                        for r in range(lanes):
                            hist_i[i, hs, r] = 0.0
                            hist_o[i, hs, r] = 0.0
                for e in range(m):
                    s, d = src[e], dst[e]
                    for r in range(lanes):
                        out_o[s, r] += ua[e, r]
                    if compensated:
                        for r in range(lanes):
                            hist_i[d, hs, r] += ua[e, r]
                            hist_o[s, hs, r] -= ua[e, r]
                    if trip:
                        # as the reference: every trip, a zero-delay one too, through the ring
                        # (slot (t + delay) % L without a division per trip: delays are >= 0)
                        for r in range(lanes):
                            v = ua[e, r]
                            if v != 0.0:
                                transit[r] += v
                                slot = t_ring + dly[r, b, e]
                                while slot >= ring_len:
                                    slot -= ring_len
                                ring[slot, d, r] += v
                    elif delays[e] == 0:
                        for r in range(lanes):
                            arr0[d, r] += ua[e, r]
                    else:
                        slot = (t + delays[e]) % ring_len
                        for r in range(lanes):
                            transit[r] += ua[e, r]
                            ring[slot, d, r] += ua[e, r]
                for i in range(n):
                    for r in range(lanes):
                        xo[i, r] -= out_o[i, r]
                if zero_delay and not trip:
                    for i in range(n):
                        for r in range(lanes):
                            xi[i, r] += arr0[i, r]
                            arr0[i, r] = 0.0
                if trip or ring_len > 1:
                    slot = t % ring_len
                    for i in range(n):
                        for r in range(lanes):
                            v = ring[slot, i, r]
                            xi[i, r] += v
                            transit[r] -= v
                            ring[slot, i, r] = 0.0
                # disturbances of step t+1, then record x(t+1)
                k = dist_row[t + 1]
                if k >= 0:
                    for i in range(n):
                        di_, do_ = dist_i[k, i], dist_o[k, i]
                        for r in range(lanes):
                            xi[i, r] += di_
                            xo[i, r] += do_
                rk = rec[b - c0]
                for i in range(n):
                    for r in range(lanes):
                        rk[2 * i, r] = xi[i, r]
                        rk[2 * i + 1, r] = xo[i, r]
                for r in range(lanes):
                    rec_t[b - c0, r] = transit[r]
            for r in range(lanes):
                for k in range(c1 - c0):
                    row = t0 + c0 + k + 1
                    for j in range(2 * n):
                        levels[r, row, j] = rec[k, j, r]
                    transit_out[r, row] = rec_t[k, r]

    return run_block, run_rows


#: ``run_block(...)``, ``run_rows(...)``: see :func:`_compile` (the compiled functions'
#: docstrings).
run_block, run_rows = _compile(LAWS_DIGEST)
