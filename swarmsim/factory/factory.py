"""The factory: production processes (PPs) joined by transport routes.

A factory is a directed graph. Each node is a PP with an input buffer and an output
buffer; each edge ``s -> d`` is a route that carries one unit of material at a time
from the output buffer of PP ``s`` to the input buffer of PP ``d``.

Conventions (see ``docs/theory.md``, section 1):

* PPs are indexed ``0 .. N-1`` internally and shown ``1 .. N`` to users.
* The stacked state is ``x = [x_I^1, x_O^1, x_I^2, x_O^2, ...]`` (length ``2N``),
  so the input buffer of PP ``i`` (0-based) is row ``2i`` and its output buffer row ``2i + 1``.
* The incidence matrix ``B`` (``2N x M``) has, in the column of route ``s -> d``,
  ``+1`` at the row of ``x_I^d`` and ``-1`` at the row of ``x_O^s``; then
  ``y_c = -B^T x`` has the entry ``x_O^s - x_I^d`` (paper eq. 13).
* Local production (3) gives ``A^i = [[1-h, h], [h, 1-h]]`` (eq. 6); ``A = diag(A^i)``.

Matrices are returned as ``scipy.sparse`` CSR so that memory stays ``O(N + M)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING

import networkx as nx
import numpy as np

from swarmsim.errors import FactoryError

if TYPE_CHECKING:  # scipy is imported where a matrix is built
    import scipy.sparse as sp

__all__ = ["SPACING_M", "Factory", "input_row", "output_row"]

#: Typical distance between neighbouring PPs on a floor layout, metres (named topologies
#: place PPs this far apart; a graph without positions is laid out at the same density).
SPACING_M = 10.0


def input_row(pp: int | np.ndarray) -> int | np.ndarray:
    """Row of the input buffer of PP ``pp`` (0-based) in the stacked state."""
    return 2 * pp


def output_row(pp: int | np.ndarray) -> int | np.ndarray:
    """Row of the output buffer of PP ``pp`` (0-based) in the stacked state."""
    return 2 * pp + 1


def _per_pp(name: str, value: float | Sequence[float] | np.ndarray, n: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise FactoryError(
            f"{name} must be a number or a list of {n} values (one per PP), got shape {arr.shape}"
        )
    return arr


@dataclass(frozen=True, eq=False)
class Factory:
    """A validated factory.

    Build it with :meth:`Factory.from_graph` or one of the named topologies in
    :mod:`swarmsim.factory.topologies`; the constructor validates its arguments.

    Attributes
    ----------
    pp_ids:
        User-facing label of each PP, in internal order (length ``N``).
    routes:
        ``(M, 2)`` int array of 0-based ``[source, destination]`` PP indices, in route order.
    h:
        ``(N,)`` production gains, each in the open interval (0, 1).
    input_levels, output_levels:
        ``(N,)`` initial stock levels, in units of material.
    positions:
        ``(N, 2)`` layout coordinates of the PPs on the floor, in metres.
    route_delays:
        ``(M,)`` nominal transport delay of each route in control steps (0 = none), as
        read from the graph's ``delay`` edge attribute; scenarios may override it.
    """

    pp_ids: tuple
    routes: np.ndarray
    h: np.ndarray
    input_levels: np.ndarray
    output_levels: np.ndarray
    positions: np.ndarray
    route_delays: np.ndarray = field(default=None)  # type: ignore[assignment]
    name: str = "factory"

    def __post_init__(self) -> None:
        n = len(self.pp_ids)
        if n < 2:
            raise FactoryError(f"a factory needs at least 2 PPs, got {n}")
        if len(set(self.pp_ids)) != n:
            raise FactoryError(f"PP ids must be unique, got {list(self.pp_ids)}")
        routes = np.asarray(self.routes, dtype=np.int64).reshape(-1, 2)
        object.__setattr__(self, "routes", routes)
        label = self.pp_label
        seen: set[tuple[int, int]] = set()
        for s, d in routes.tolist():
            if not (0 <= s < n and 0 <= d < n):
                raise FactoryError(f"route {s + 1} -> {d + 1} names a PP outside 1..{n}")
            if s == d:
                raise FactoryError(f"route {label(s)} -> {label(d)} is a self-loop")
            if (s, d) in seen:
                raise FactoryError(f"route {label(s)} -> {label(d)} is listed twice")
            seen.add((s, d))
        on_route = np.zeros(n, dtype=bool)
        on_route[routes.ravel()] = True
        if not on_route.all():
            lonely = [label(i) for i in np.flatnonzero(~on_route)]
            raise FactoryError(f"PP {lonely[0]} is on no route (PPs on no route: {lonely})")
        h = _per_pp("production gain h", self.h, n)
        bad = np.flatnonzero(~((h > 0) & (h < 1)))
        if bad.size:
            i = int(bad[0])
            raise FactoryError(
                f"PP {label(i)}: production gain h = {h[i]!r} must lie in the open interval (0, 1)"
            )
        object.__setattr__(self, "h", h)
        for name in ("input_levels", "output_levels"):
            arr = _per_pp(name, getattr(self, name), n)
            bad = np.flatnonzero(~np.isfinite(arr))
            if bad.size:
                i = int(bad[0])
                raise FactoryError(
                    f"PP {label(i)}: {name[:-1].replace('_', ' ')} = {arr[i]!r} is not finite"
                )
            object.__setattr__(self, name, arr)
        pos = np.asarray(self.positions, dtype=float)
        if pos.shape != (n, 2):
            raise FactoryError(f"positions must be a finite ({n}, 2) array, got shape {pos.shape}")
        bad = np.flatnonzero(~np.isfinite(pos).all(axis=1))
        if bad.size:
            i = int(bad[0])
            raise FactoryError(f"PP {label(i)}: position {pos[i].tolist()} is not finite (metres)")
        object.__setattr__(self, "positions", pos)
        m = routes.shape[0]
        delays = (
            np.zeros(m, dtype=np.int64)
            if self.route_delays is None
            else np.asarray(self.route_delays)
        )
        if delays.shape != (m,):
            raise FactoryError(
                f"route delays must be {m} non-negative integers (steps), got {delays!r}"
            )
        # Non-finite delays must be rejected before the integer cast (inf == round(inf)).
        bad = np.flatnonzero(~np.isfinite(delays) | (delays < 0) | (delays != np.round(delays)))
        if bad.size:
            e = int(bad[0])
            s, d = routes[e].tolist()
            raise FactoryError(
                f"route {label(s)} -> {label(d)}: delay = {delays[e]!r} must be a non-negative "
                "integer (steps)"
            )
        object.__setattr__(self, "route_delays", delays.astype(np.int64))

    # ------------------------------------------------------------------ building
    @classmethod
    def from_graph(
        cls,
        graph: nx.DiGraph,
        *,
        h: float | Sequence[float] | None = None,
        input_levels: float | Sequence[float] | None = None,
        output_levels: float | Sequence[float] | None = None,
        name: str | None = None,
    ) -> Factory:
        """Build a factory from a ``networkx.DiGraph``.

        Nodes are PPs (in ``graph.nodes`` order); node attributes ``h``, ``input_level``,
        ``output_level`` and ``pos`` (2-tuple, metres) are used where the keyword
        arguments do not give them. Edges are routes (in ``graph.edges`` order); the edge
        attribute ``delay`` (steps, default 0) is the route's nominal transport delay.
        A ``spring_layout`` seeded with 0 is used for PPs without ``pos``, scaled so that
        neighbouring PPs are about :data:`SPACING_M` metres apart, as on the named topologies
        (the vehicle level's transit times follow these distances).
        """
        if not isinstance(graph, nx.DiGraph) or isinstance(graph, nx.MultiDiGraph):
            raise FactoryError(
                f"a factory is built from a networkx.DiGraph, got {type(graph).__name__}"
            )
        nodes = list(graph.nodes)
        index = {v: i for i, v in enumerate(nodes)}
        n = len(nodes)
        for u, v in graph.edges:
            if u == v:
                raise FactoryError(f"route {u} -> {v} is a self-loop")

        def node_attr(key: str, given, default):
            if given is not None:
                return given
            vals = [graph.nodes[v].get(key, default) for v in nodes]
            missing = [v for v, val in zip(nodes, vals, strict=True) if val is None]
            if missing:
                raise FactoryError(f"PP {missing[0]}: node attribute {key!r} is missing")
            return vals

        routes = np.array([[index[u], index[v]] for u, v in graph.edges], dtype=np.int64).reshape(
            -1, 2
        )
        delays = np.array([graph.edges[e].get("delay", 0) for e in graph.edges], dtype=float)
        positions = [graph.nodes[v].get("pos") for v in nodes]
        if any(p is None for p in positions):
            # spring_layout fills [-scale, scale]^2: n PPs at SPACING_M apart need a square
            # of side about SPACING_M * sqrt(n).
            scale = SPACING_M * max(1.0, np.sqrt(n)) / 2
            layout = nx.spring_layout(graph, seed=0, scale=scale) if n else {}
            positions = [
                p if p is not None else layout[v] for v, p in zip(nodes, positions, strict=True)
            ]
        return cls(
            pp_ids=tuple(nodes),
            routes=routes,
            h=node_attr("h", h, None),
            input_levels=node_attr("input_level", input_levels, 0.0),
            output_levels=node_attr("output_level", output_levels, 0.0),
            positions=np.asarray(positions, dtype=float).reshape(n, 2),
            route_delays=delays,
            name=name or str(graph.graph.get("name", "factory")),
        )

    def to_graph(self) -> nx.DiGraph:
        """The factory as a ``networkx.DiGraph`` with the attributes :meth:`from_graph` reads."""
        g = nx.DiGraph(name=self.name)
        for i, pp in enumerate(self.pp_ids):
            g.add_node(
                pp,
                h=float(self.h[i]),
                input_level=float(self.input_levels[i]),
                output_level=float(self.output_levels[i]),
                pos=tuple(self.positions[i]),
            )
        for (s, d), delay in zip(self.routes.tolist(), self.route_delays.tolist(), strict=True):
            g.add_edge(self.pp_ids[s], self.pp_ids[d], delay=int(delay))
        return g

    def with_levels(self, input_levels, output_levels) -> Factory:
        """A copy with other initial levels."""
        return Factory(
            pp_ids=self.pp_ids,
            routes=self.routes,
            h=self.h,
            input_levels=input_levels,
            output_levels=output_levels,
            positions=self.positions,
            route_delays=self.route_delays,
            name=self.name,
        )

    # ------------------------------------------------------------------ sizes
    def pp_label(self, i: int) -> str:
        """User-facing label of PP ``i`` (0-based)."""
        return str(self.pp_ids[i]) if i < len(self.pp_ids) else str(i + 1)

    @property
    def n_pp(self) -> int:
        """Number of PPs, N."""
        return len(self.pp_ids)

    @property
    def n_routes(self) -> int:
        """Number of routes, M."""
        return int(self.routes.shape[0])

    @property
    def n_buffers(self) -> int:
        """Number of buffers, 2N."""
        return 2 * self.n_pp

    @property
    def route_source(self) -> np.ndarray:
        """``(M,)`` 0-based source PP of each route."""
        return self.routes[:, 0]

    @property
    def route_dest(self) -> np.ndarray:
        """``(M,)`` 0-based destination PP of each route."""
        return self.routes[:, 1]

    @property
    def x0(self) -> np.ndarray:
        """``(2N,)`` initial stacked state ``[x_I^1, x_O^1, ...]``, units of material."""
        x = np.empty(self.n_buffers)
        x[0::2] = self.input_levels
        x[1::2] = self.output_levels
        return x

    def route_labels(self) -> list[list]:
        """Routes as ``[source_label, dest_label]`` pairs (user-facing)."""
        return [[self.pp_ids[s], self.pp_ids[d]] for s, d in self.routes.tolist()]

    # ------------------------------------------------------------------ matrices
    @cached_property
    def A_blocks(self) -> np.ndarray:
        """``(N, 2, 2)`` local production matrices ``A^i`` of eq. (6)."""
        h = self.h
        blocks = np.empty((self.n_pp, 2, 2))
        blocks[:, 0, 0] = blocks[:, 1, 1] = 1.0 - h
        blocks[:, 0, 1] = blocks[:, 1, 0] = h
        return blocks

    @cached_property
    def A(self) -> sp.csr_matrix:
        """``(2N, 2N)`` block-diagonal ``A = diag(A^i)`` (sparse)."""
        import scipy.sparse as sp

        # Assembled from COO triplets: sp.block_diag over N dense 2 x 2 blocks costs about
        # 1 s per 100,000 PPs in Python overhead; this is O(N) in numpy.
        base = 2 * np.arange(self.n_pp)
        rows = np.stack([base, base, base + 1, base + 1], axis=1).ravel()
        cols = np.stack([base, base + 1, base, base + 1], axis=1).ravel()
        vals = self.A_blocks.reshape(-1)
        return sp.csr_matrix((vals, (rows, cols)), shape=(self.n_buffers, self.n_buffers))

    @cached_property
    def B(self) -> sp.csr_matrix:
        """``(2N, M)`` incidence matrix of the docs/theory.md convention (sparse)."""
        import scipy.sparse as sp

        m = self.n_routes
        rows = np.concatenate([input_row(self.route_dest), output_row(self.route_source)])
        cols = np.concatenate([np.arange(m), np.arange(m)])
        vals = np.concatenate([np.ones(m), -np.ones(m)])
        return sp.csr_matrix((vals, (rows, cols)), shape=(self.n_buffers, m))

    @cached_property
    def BtB(self) -> sp.csr_matrix:
        """``(M, M)`` ``B^T B = 2 I + Delta`` (Delta: signed adjacency of routes sharing a buffer)."""
        return (self.B.T @ self.B).tocsr()

    def shares_buffers(self) -> bool:
        """True when two routes share a buffer (``Delta != 0``), i.e. the factory is not a plain cycle-like graph."""
        import scipy.sparse as sp

        off = self.BtB - sp.diags(self.BtB.diagonal())
        return off.count_nonzero() > 0

    def __getstate__(self) -> dict:
        """The fields, without the matrices cached from them (:data:`_DERIVED`), which an
        unpickled factory builds again when it needs them: a pool worker handed a scenario
        would otherwise load scipy.sparse to unpickle them (0.2 s of its start) and receive
        ``O(N + M)`` arrays more per task."""
        return {k: v for k, v in self.__dict__.items() if k not in _DERIVED}

    def __repr__(self) -> str:
        return f"Factory(name={self.name!r}, N={self.n_pp}, M={self.n_routes})"


#: Factory's cached properties (matrices derived from its fields), left out of its pickle.
_DERIVED = frozenset(k for k, v in vars(Factory).items() if isinstance(v, cached_property))
