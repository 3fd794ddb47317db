"""The aggregate discrete-time stochastic model of the paper, vectorized over replicates.

One step of replicate ``r`` (NOTES.md, eqs. 3, 8, 12, 34):

1. the controllers read ``y_c = -B^T x(t)`` (or, under ``procedure2``, ``-B^T y`` with ``y`` the
   output of each PP's delay compensator, built from local data only);
2. each route's actuator draws once: ``u_a in {-1, 0, +1}`` with ``E[u_a] = u_c``;
3. ``x(t+1) = A x(t) + flows - (dispatches out of O^s) + (arrivals at I^d)``, where a unit
   dispatched at step ``t`` on a route with delay ``d`` arrives in the update of step ``t + d``;
4. disturbances of step ``t + 1`` are added to ``x(t+1)``.

Arrays are buffer-major, ``(N, R)``, so that the per-route gathers and the sparse
scatter ``S @ u_a`` move whole contiguous rows of replicates; nothing loops over replicates
or routes inside a step. Levels are stored as ``(T+1, 2N, R)`` and exposed as an
``(R, T+1, 2N)`` view. Memory is ``O(T N R + D N R + M)``: no dense ``2N x M`` matrix.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
import scipy.sparse as sp

from swarmsim.rng import replicate_streams
from swarmsim.scenario.model import Scenario
from swarmsim.theory.design import Design, design

__all__ = ["AggregateResult", "simulate_aggregate"]

#: Random numbers are drawn per replicate in blocks of steps; a block's uniforms take at
#: most this many bytes (float32), which bounds memory for large factories.
DRAW_BLOCK_BYTES = 128 * 2**20
#: Below this many replicates per thread, a second thread costs more than it saves.
MIN_REPLICATES_PER_THREAD = 512
#: A run with a progress callback reports about this many times (compiled backend).
PROGRESS_UPDATES = 50
STREAMS = ("actuator", "delay")


@dataclass(eq=False)
class AggregateResult:
    """Result of :func:`simulate_aggregate`.

    Attributes
    ----------
    scenario, design:
        What was run.
    seed:
        Root seed of the run.
    levels:
        ``(R, T+1, 2N)`` stock levels (units of material); may be a transposed view.
    in_transit:
        ``(R, T+1)`` units dispatched but not yet arrived (negative for virtual -1 units).
    detail:
        Replicate indices for which ``u_c`` and ``u_a`` are kept.
    u_c, u_a:
        ``(len(detail), T, M)`` controller outputs and actuator draws of the detailed replicates.
    wall_s:
        Wall time of the simulation, seconds.
    """

    scenario: Scenario
    design: Design
    seed: int
    levels: np.ndarray
    in_transit: np.ndarray
    detail: tuple[int, ...]
    u_c: np.ndarray
    u_a: np.ndarray
    route_delays: np.ndarray
    wall_s: float = 0.0
    backend: str = "compiled"
    model: str = field(default="aggregate")

    @property
    def replicates(self) -> int:
        return int(self.levels.shape[0])

    @property
    def steps(self) -> int:
        return int(self.levels.shape[1] - 1)

    def mass_balance_error(self) -> np.ndarray:
        """``(R, T+1)``: buffers + in transit - (initial + flows + disturbances)."""
        sc = self.scenario
        t = np.arange(self.steps + 1)
        expected = sc.factory.x0.sum() + sc.flow_vector().sum() * t
        for step, amounts in sc.disturbance_table().items():
            expected = expected + np.where(t >= step, amounts.sum(), 0.0)
        total = self.levels.sum(axis=2) + self.in_transit
        return total - expected[None, :]

    def trajectories(self) -> pd.DataFrame:
        """Tidy frame: ``replicate, step, pp, buffer, level``."""
        return levels_frame(self.levels)

    def routes_frame(self) -> pd.DataFrame:
        """Tidy frame of the detailed replicates: ``replicate, step, route, u_c, u_a``."""
        k, t, m = self.u_c.shape
        return pd.DataFrame(
            {
                "replicate": np.repeat(np.asarray(self.detail, dtype=np.int32), t * m),
                "step": np.tile(np.repeat(np.arange(t, dtype=np.int32), m), k),
                "route": np.tile(np.arange(1, m + 1, dtype=np.int32), k * t),
                "u_c": self.u_c.ravel(),
                "u_a": self.u_a.ravel(),
            }
        )

    def tables(self) -> dict[str, pd.DataFrame]:
        return {"trajectories": self.trajectories(), "routes": self.routes_frame()}

    def summary(self) -> dict:
        err = np.abs(self.mass_balance_error()).max()
        tr = self.scenario.transport
        # design.delays holds one delay per route; for per-trip draws that is the upper bound
        # the design was made for, so the range the simulator drew from is reported beside it.
        drawn = {} if tr.kind == "fixed" else {"delay_range": [int(tr.low), int(tr.high)]}
        return {
            "delay_kind": tr.kind,
            **drawn,
            "mass_balance_max_error": float(err),
            "in_transit_final_mean": float(self.in_transit[:, -1].mean()),
            "backend": self.backend,
        }


def levels_frame(levels: np.ndarray) -> pd.DataFrame:
    """``(R, T+1, 2N)`` levels as the tidy ``trajectories`` frame.

    Rows are ordered by replicate, step, PP, buffer (input first).
    """
    r, t1, nb = levels.shape
    n = nb // 2
    return pd.DataFrame(
        {
            "replicate": np.repeat(np.arange(r, dtype=np.int32), t1 * nb),
            "step": np.tile(np.repeat(np.arange(t1, dtype=np.int32), nb), r),
            "pp": np.tile(np.repeat(np.arange(1, n + 1, dtype=np.int32), 2), r * t1),
            "buffer": pd.Categorical.from_codes(
                np.tile(np.arange(nb) % 2, r * t1), ["input", "output"]
            ),
            "level": np.ascontiguousarray(levels).ravel(),
        }
    )


def _one_hot(rows: np.ndarray, n: int, cols: np.ndarray | None = None) -> sp.csr_matrix:
    """``(n, len(rows))`` CSR with a 1 at ``(rows[e], e)``: scatters route values onto PPs."""
    m = len(rows) if cols is None else int(cols.max(initial=-1)) + 1
    cols = np.arange(len(rows)) if cols is None else cols
    return sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, m))


class _Kernel:
    """Everything the step loop needs that does not depend on the replicates."""

    def __init__(self, scenario: Scenario, dsg: Design, steps: int) -> None:
        f = scenario.factory
        tr = scenario.transport
        self.n, self.m, self.steps = f.n_pp, f.n_routes, steps
        self.src, self.dst = f.route_source.copy(), f.route_dest.copy()
        self.h = f.h[:, None]
        self.scatter_out = _one_hot(self.src, self.n)
        self.scatter_in = _one_hot(self.dst, self.n)
        self.trip_delays = tr.kind == "trip"
        self.low, self.high = tr.low, tr.high
        self.delays = tr.delays.astype(np.int64)
        self.ring_len = tr.max_delay + 1
        # Fixed delays: one scatter matrix per distinct delay value.
        self.delay_groups: list[tuple[int, sp.csr_matrix]] = []
        if not self.trip_delays:
            for dv in np.unique(self.delays):
                mask = self.delays == dv
                mat = sp.csr_matrix(
                    (np.ones(mask.sum()), (self.dst[mask], np.flatnonzero(mask))),
                    shape=(self.n, self.m),
                )
                self.delay_groups.append((int(dv), mat))
        c = dsg.controllers
        self.gain = c.gain[:, None]
        self.delta = c.delta[:, None]
        self.dead_zone = c.has_dead_zone
        self.normalizer = c.normalizer
        self.f = c.f
        self.theta_max = c.theta_max
        fl = scenario.flow_vector()
        self.flow_in, self.flow_out = fl[0::2][:, None], fl[1::2][:, None]
        self.has_flow_in, self.has_flow_out = bool(fl[0::2].any()), bool(fl[1::2].any())
        self.disturbances = {
            s: (a[0::2][:, None], a[1::2][:, None]) for s, a in scenario.disturbance_table().items()
        }
        # Compensator: y_I = c1[0,0] x_I + c1[0,1] x_O + sum_k ck[0,0] uI(t-k) + ck[0,1] uO(t-k)
        self.compensators = dsg.compensators
        self.compensated = any(cp is not None for cp in dsg.compensators)
        self.hist_len = int(max((cp.d for cp in dsg.compensators if cp is not None), default=0))
        n, k = self.n, self.hist_len
        coef = np.zeros((k + 1, n, 2, 2))  # coef[0] multiplies x(t), coef[k] multiplies u(t-k)
        for i, cp in enumerate(dsg.compensators):
            if cp is None:
                coef[0, i] = np.eye(2)
                continue
            cb = cp.C_blocks  # C_1 .. C_{d+1}; C_{j+1} multiplies u(t-d+j-1), j = 1..d
            coef[0, i] = cb[0]
            for j in range(1, cp.d + 1):
                coef[cp.d - j + 1, i] = cb[j]
        # Keep only the (lag, a, b) terms that are non-zero somewhere.
        self.comp_terms = [
            (lag, a, b, coef[lag, :, a, b][:, None])
            for lag in range(k + 1)
            for a in range(2)
            for b in range(2)
            if np.any(coef[lag, :, a, b] != 0.0)
        ]


def _run_chunk(
    kern: _Kernel,
    x0: np.ndarray,
    streams: list[dict[str, np.random.Generator]],
    levels: np.ndarray,
    transit_out: np.ndarray,
    detail_local: list[int],
    uc_out: np.ndarray,
    ua_out: np.ndarray,
    progress: Callable[[int], None] | None,
) -> None:
    """Simulate the replicates of ``streams`` (a contiguous slice); write into the views given."""
    n, m, steps, r = kern.n, kern.m, kern.steps, len(streams)
    xi = np.repeat(x0[0::2, None], r, axis=1)
    xo = np.repeat(x0[1::2, None], r, axis=1)
    ring = np.zeros((kern.ring_len, n, r))
    transit = np.zeros(r)
    hist_i = np.zeros((max(kern.hist_len, 1), n, r))  # u^i_I(t-k) at slot (t-k) % hist_len
    hist_o = np.zeros_like(hist_i)
    y_c = np.empty((m, r))
    u_c = np.zeros((m, r))
    scratch = np.empty((m, r))
    mask = np.empty((m, r), dtype=bool)
    p = np.empty((n, r))
    block = max(1, min(steps, DRAW_BLOCK_BYTES // max(1, 4 * m * r)))
    uni = np.empty((r, block, m), dtype=np.float32)
    dly = np.empty((r, block, m), dtype=np.int64) if kern.trip_delays else None
    uni_t = None
    dly_t = None

    def record(t: int) -> None:
        dist = kern.disturbances.get(t)
        if dist is not None:
            np.add(xi, dist[0], out=xi)
            np.add(xo, dist[1], out=xo)
        levels[t, 0::2] = xi
        levels[t, 1::2] = xo
        transit_out[t] = transit

    record(0)
    for t in range(steps):
        b = t % block
        if b == 0:
            nb = min(block, steps - t)
            for j, st in enumerate(streams):
                uni[j, :nb] = st["actuator"].random((nb, m), dtype=np.float32)
                if dly is not None:
                    dly[j, :nb] = st["delay"].integers(kern.low, kern.high + 1, size=(nb, m))
            uni_t = np.ascontiguousarray(uni[:, :nb].transpose(1, 2, 0))  # (nb, m, r)
            if dly is not None:
                dly_t = np.ascontiguousarray(dly[:, :nb].transpose(1, 2, 0))
        # 1. imbalance signals read by the route controllers
        if kern.compensated:
            yi, yo = _compensator_output(kern, xi, xo, hist_i, hist_o, t)
            np.subtract(yo[kern.src], yi[kern.dst], out=y_c)
        else:
            np.subtract(xo[kern.src], xi[kern.dst], out=y_c)
        # 2. guidance u_c = f(L y_c), zero in the dead zone (f is evaluated only outside it)
        np.multiply(y_c, kern.gain, out=scratch)
        if kern.dead_zone:
            np.abs(y_c, out=u_c)
            np.greater_equal(u_c, kern.delta, out=mask)
            u_c.fill(0.0)
            _normalize(kern, scratch, u_c, mask)
        else:
            _normalize(kern, scratch, u_c, None)
        # 3. one actuator draw per route: +1 w.p. u_c (u_c > 0), -1 w.p. -u_c (u_c < 0)
        uu = uni_t[b]
        u_a = np.less(uu, u_c).astype(np.float64)
        np.negative(u_c, out=scratch)
        u_a -= np.less(uu, scratch)
        for j, k in enumerate(detail_local):
            uc_out[j, t] = u_c[:, k]
            ua_out[j, t] = u_a[:, k]
        # 4. production, exogenous flows, dispatches and arrivals -> x(t+1)
        np.subtract(xi, xo, out=p)
        p *= kern.h
        xi -= p
        xo += p
        if kern.has_flow_in:
            xi += kern.flow_in
        if kern.has_flow_out:
            xo += kern.flow_out
        out_o = kern.scatter_out @ u_a
        xo -= out_o
        transit += u_a.sum(axis=0)
        if kern.compensated:
            slot = t % kern.hist_len
            hist_i[slot] = kern.scatter_in @ u_a
            np.negative(out_o, out=hist_o[slot])
        if kern.trip_delays:
            _scatter_trips(kern, ring, u_a, dly_t[b], t)
        else:
            for dv, mat in kern.delay_groups:
                if dv == 0:
                    arr = mat @ u_a
                    xi += arr
                    transit -= arr.sum(axis=0)
                else:
                    ring[(t + dv) % kern.ring_len] += mat @ u_a
        if kern.trip_delays or kern.ring_len > 1:
            slot_now = ring[t % kern.ring_len]
            xi += slot_now
            transit -= slot_now.sum(axis=0)
            slot_now.fill(0.0)
        record(t + 1)
        if progress is not None and (t + 1) % 10 == 0:
            progress(10 * r)
    if progress is not None and steps % 10:
        progress((steps % 10) * r)


def _normalize(kern: _Kernel, theta: np.ndarray, out: np.ndarray, where: np.ndarray | None) -> None:
    """``out = f(theta)`` (only where ``where`` is true, when given)."""
    kw = {} if where is None else {"where": where}
    if kern.normalizer == "arctan":
        np.arctan(theta, out=out, **kw)
        np.multiply(out, 2.0 / np.pi, out=out, **kw)
    elif kern.normalizer == "tanh":
        np.tanh(theta, out=out, **kw)
    else:
        val = np.clip(theta / kern.theta_max, -1.0, 1.0)
        np.copyto(out, val, where=True if where is None else where)


def _compensator_output(
    kern: _Kernel, xi: np.ndarray, xo: np.ndarray, hist_i: np.ndarray, hist_o: np.ndarray, t: int
) -> tuple[np.ndarray, np.ndarray]:
    """Compensator outputs ``(y_I, y_O)`` of every PP, from ``x(t)`` and ``u(t-k)``, k = 1..d."""
    yi = np.zeros_like(xi)
    yo = np.zeros_like(xo)
    for lag, a, b, c in kern.comp_terms:
        if lag == 0:
            src = xi if b == 0 else xo
        else:
            if lag > t:  # before the run started nothing was dispatched
                continue
            slot = (t - lag) % kern.hist_len
            src = hist_i[slot] if b == 0 else hist_o[slot]
        tgt = yi if a == 0 else yo
        tgt += c * src
    return yi, yo


def _scatter_trips(
    kern: _Kernel, ring: np.ndarray, u_a: np.ndarray, delays: np.ndarray, t: int
) -> None:
    """Per-trip delays: add each dispatch to the ring slot of its own arrival step."""
    e, r = np.nonzero(u_a)
    if e.size == 0:
        return
    slot = (t + delays[e, r]) % kern.ring_len
    np.add.at(ring, (slot, kern.dst[e], r), u_a[e, r])


def simulate_aggregate(
    scenario: Scenario,
    replicates: int = 1,
    seed: int | None = None,
    steps: int | None = None,
    *,
    detail: Sequence[int] = (0,),
    design_override: Design | None = None,
    backend: str = "compiled",
    threads: int | None = None,
    progress: Callable[[int], None] | None = None,
) -> AggregateResult:
    """Simulate ``replicates`` independent realizations of the aggregate model.

    Parameters
    ----------
    scenario:
        The scenario (factory, control spec, delays, flows, disturbances).
    replicates:
        Number of replicates R.
    seed:
        Root seed (default: the scenario's). Replicate ``r`` uses child ``r`` of
        ``SeedSequence(seed)``, so its result does not depend on R, the backend or threads.
    steps:
        Number of control steps T (default: the scenario's).
    detail:
        Replicates whose ``u_c`` and ``u_a`` are kept.
    design_override:
        Use this design instead of running the scenario's design procedure.
    backend:
        ``"compiled"`` (numba kernel, parallel over replicates; the default) or ``"numpy"``
        (the reference implementation the tests hold the kernel to).
    threads:
        ``numpy`` backend only: worker threads over blocks of replicates.
    progress:
        Called with the number of replicate-steps done since the last call.
    """
    seed, steps = scenario.run_parameters(seed, steps, replicates)
    if backend not in ("compiled", "numpy"):
        raise ValueError(f"backend = {backend!r}: allowed are 'compiled', 'numpy'")
    detail = tuple(sorted({int(k) for k in detail if 0 <= int(k) < replicates}))
    dsg = design_override or design(scenario.factory, scenario.control, scenario.transport.delays)
    kern = _Kernel(scenario, dsg, steps)
    m = scenario.factory.n_routes
    u_c = np.zeros((len(detail), steps, m))
    u_a = np.zeros_like(u_c)
    streams = replicate_streams(seed, replicates, STREAMS if kern.trip_delays else STREAMS[:1])
    t0 = time.perf_counter()
    if backend == "numpy":
        levels, transit = _simulate_numpy(
            kern, scenario, streams, detail, u_c, u_a, threads, progress
        )
    else:
        levels, transit = _simulate_compiled(kern, scenario, streams, detail, u_c, u_a, progress)
    wall = time.perf_counter() - t0
    return AggregateResult(
        scenario=scenario,
        design=dsg,
        seed=seed,
        levels=levels,
        in_transit=transit,
        detail=detail,
        u_c=u_c,
        u_a=u_a,
        route_delays=scenario.transport.delays.copy(),
        wall_s=wall,
        backend=backend,
    )


def _simulate_numpy(kern, scenario, streams, detail, u_c, u_a, threads, progress):
    """Reference backend: whole-array NumPy steps over blocks of replicates (threads)."""
    f = scenario.factory
    replicates, steps = len(streams), kern.steps
    levels = np.empty((steps + 1, f.n_buffers, replicates))
    transit = np.empty((steps + 1, replicates))
    if threads is None:
        threads = 2 if replicates >= 2 * MIN_REPLICATES_PER_THREAD else 1
    threads = max(1, min(int(threads), replicates))
    bounds = np.linspace(0, replicates, threads + 1).astype(int)

    def work(c: int) -> None:
        a, b = int(bounds[c]), int(bounds[c + 1])
        local = [k - a for k in detail if a <= k < b]
        rows = [detail.index(k) for k in detail if a <= k < b]
        uc_v = np.zeros((len(local), steps, f.n_routes))
        ua_v = np.zeros_like(uc_v)
        _run_chunk(
            kern,
            f.x0,
            streams[a:b],
            levels[:, :, a:b],
            transit[:, a:b],
            local,
            uc_v,
            ua_v,
            progress,
        )
        for j, row in enumerate(rows):
            u_c[row] = uc_v[j]
            u_a[row] = ua_v[j]

    if threads == 1:
        work(0)
    else:
        with ThreadPoolExecutor(threads) as pool:
            list(pool.map(work, range(threads)))
    return levels.transpose(2, 0, 1), transit.T


def _simulate_compiled(kern, scenario, streams, detail, u_c, u_a, progress):
    """Compiled backend: :func:`swarmsim.aggregate.kernel.run_block` over blocks of steps."""
    from swarmsim.aggregate import kernel as kmod

    f = scenario.factory
    n, m, steps, r = kern.n, kern.m, kern.steps, len(streams)
    x0 = f.x0
    xi = np.repeat(x0[None, 0::2], r, axis=0)
    xo = np.repeat(x0[None, 1::2], r, axis=0)
    d0 = kern.disturbances.get(0)
    if d0 is not None:
        xi += d0[0][:, 0]
        xo += d0[1][:, 0]
    levels = np.empty((r, steps + 1, 2 * n))
    levels[:, 0, 0::2] = xi
    levels[:, 0, 1::2] = xo
    transit_out = np.zeros((r, steps + 1))
    ring = np.zeros((r, kern.ring_len, n))
    transit = np.zeros(r)
    hist_len = max(kern.hist_len, 1)
    hist_i = np.zeros((r, hist_len, n))
    hist_o = np.zeros_like(hist_i)
    coef = np.zeros((hist_len + 1, n, 2, 2))
    dn = np.zeros(n, dtype=np.int64)
    for lag, a, b, c in kern.comp_terms:
        coef[lag, :, a, b] = c[:, 0]
    for i, cp in enumerate(kern.compensators):
        dn[i] = 0 if cp is None else cp.d
    dist_steps = sorted(kern.disturbances)
    dist_row = np.full(steps + 2, -1, dtype=np.int64)
    dist_i = np.zeros((max(1, len(dist_steps)), n))
    dist_o = np.zeros_like(dist_i)
    for k, st in enumerate(dist_steps):
        if st <= steps:
            dist_row[st] = k
        dist_i[k] = kern.disturbances[st][0][:, 0]
        dist_o[k] = kern.disturbances[st][1][:, 0]
    detail_row = np.full(r, -1, dtype=np.int64)
    for j, k in enumerate(detail):
        detail_row[k] = j
    norm_kind = {"arctan": kmod.NORM_ARCTAN, "tanh": kmod.NORM_TANH, "linear": kmod.NORM_LINEAR}[
        kern.normalizer
    ]
    theta_max = float(kern.theta_max or 1.0)
    block = max(1, min(steps, DRAW_BLOCK_BYTES // max(1, 4 * m * r)))
    uni = np.empty((r, block, m), dtype=np.float32)
    dly = (
        np.empty((r, block, m), dtype=np.int64)
        if kern.trip_delays
        else np.zeros((1, 1, 1), dtype=np.int64)
    )
    for t in range(0, steps, block):
        nb = min(block, steps - t)
        for j, st in enumerate(streams):
            st["actuator"].random(dtype=np.float32, out=uni[j, :nb])
            if kern.trip_delays:
                dly[j, :nb] = st["delay"].integers(kern.low, kern.high + 1, size=(nb, m))
        # With a progress bar, the block of draws is stepped through in slices so that the
        # bar moves during a run that fits one block (the common case).
        step = nb if progress is None else max(1, -(-steps // PROGRESS_UPDATES))
        for b0 in range(0, nb, step):
            b1 = min(nb, b0 + step)
            kmod.run_block(
                t, b0, b1, xi, xo, ring, transit, hist_i, hist_o, uni, dly,
                kern.src, kern.dst, kern.delays, kern.trip_delays, f.h, kern.gain[:, 0],
                kern.delta[:, 0], kern.dead_zone, norm_kind, theta_max, kern.flow_in[:, 0],
                kern.flow_out[:, 0], dist_row, dist_i, dist_o, kern.compensated, coef, dn,
                levels, transit_out, detail_row, u_c, u_a,
            )  # fmt: skip
            if progress is not None:
                progress((b1 - b0) * r)
    return levels, transit_out
