"""Named factory topologies, as ``networkx.DiGraph`` builders.

Every builder returns a graph whose nodes are the PP ids ``1 .. n`` with a ``pos``
attribute (metres on the floor); :func:`build_topology` turns one into a
:class:`~swarmsim.factory.factory.Factory`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import networkx as nx
import numpy as np

from swarmsim.errors import FactoryError
from swarmsim.factory.factory import SPACING_M, Factory

__all__ = ["TOPOLOGIES", "build_topology", "cycle", "grid", "line", "random_factory", "star"]


def _check_size(kind: str, n: int, minimum: int) -> None:
    if not isinstance(n, int | np.integer) or isinstance(n, bool) or n < minimum:
        raise FactoryError(f"topology {kind!r}: size = {n!r} must be an integer >= {minimum}")


def cycle(n: int) -> nx.DiGraph:
    """The paper's cyclic factory: routes ``i -> i+1`` and ``n -> 1``, PPs on a circle."""
    _check_size("cycle", n, 2)
    g = nx.DiGraph(name=f"cycle-{n}")
    radius = SPACING_M * n / (2 * math.pi)
    for i in range(n):
        ang = math.pi / 2 - 2 * math.pi * i / n
        g.add_node(i + 1, pos=(radius * math.cos(ang), radius * math.sin(ang)))
    for i in range(n):
        g.add_edge(i + 1, (i + 1) % n + 1)
    return g


def line(n: int) -> nx.DiGraph:
    """A flow line ``1 -> 2 -> ... -> n`` (material must leave at ``n`` through a flow)."""
    _check_size("line", n, 2)
    g = nx.DiGraph(name=f"line-{n}")
    for i in range(n):
        g.add_node(i + 1, pos=(SPACING_M * i, 0.0))
    for i in range(n - 1):
        g.add_edge(i + 1, i + 2)
    return g


def star(n: int) -> nx.DiGraph:
    """Fork-join: PP 1 feeds PPs ``2 .. n-1``, which all feed PP ``n``.

    Routes that leave PP 1 share its output buffer and routes into PP ``n`` share its
    input buffer, so ``B^T B`` has off-diagonal entries (Delta != 0).
    """
    _check_size("star", n, 3)
    g = nx.DiGraph(name=f"star-{n}")
    middle = list(range(2, n))
    # Nodes are added in id order 1..n: Factory.from_graph takes graph.nodes order as the
    # PP order, so per-PP lists (h, levels) given for PPs 1..n must match it.
    g.add_node(1, pos=(0.0, 0.0))
    for k, v in enumerate(middle):
        y = SPACING_M * (k - (len(middle) - 1) / 2)
        g.add_node(v, pos=(SPACING_M, y))
    g.add_node(n, pos=(2 * SPACING_M, 0.0))
    for v in middle:
        g.add_edge(1, v)
        g.add_edge(v, n)
    return g


def grid(n: int) -> nx.DiGraph:
    """``n`` PPs on a near-square grid, routes to the right and downwards, and a
    return route from the last PP to the first so that material can circulate.

    When the last row is incomplete, a PP of the row above with neither a right nor a
    down neighbour sends to the first PP of the last row, so that every PP has an outlet.
    """
    _check_size("grid", n, 2)
    cols = math.ceil(math.sqrt(n))
    g = nx.DiGraph(name=f"grid-{n}")
    for i in range(n):
        r, c = divmod(i, cols)
        g.add_node(i + 1, pos=(SPACING_M * c, -SPACING_M * r))
    for i in range(n):
        r, c = divmod(i, cols)
        if c + 1 < cols and i + 1 < n:
            g.add_edge(i + 1, i + 2)
        if i + cols < n:
            g.add_edge(i + 1, i + 1 + cols)
        elif c + 1 == cols and i + 1 < n:  # right edge, nothing below: feed the last row
            g.add_edge(i + 1, (n - 1) // cols * cols + 1)
    if not g.has_edge(n, 1):
        g.add_edge(n, 1)
    return g


def random_factory(
    n: int, *, seed: int | np.random.SeedSequence = 0, extra_routes: float = 0.5
) -> nx.DiGraph:
    """A random connected factory: a random spanning cycle (so every PP sends and
    receives) plus about ``extra_routes * n`` random chords, seeded.
    """
    _check_size("random", n, 3)
    rng = np.random.default_rng(seed)
    order = rng.permutation(n) + 1
    g = nx.DiGraph(name=f"random-{n}")
    xy = rng.uniform(0.0, SPACING_M * math.sqrt(n), size=(n, 2))
    for i in range(n):
        g.add_node(i + 1, pos=(float(xy[i, 0]), float(xy[i, 1])))
    for k in range(n):
        g.add_edge(int(order[k]), int(order[(k + 1) % n]))
    n_extra = round(extra_routes * n)
    tries = 0
    while n_extra > 0 and tries < 50 * n:
        tries += 1
        u, v = (int(a) + 1 for a in rng.choice(n, size=2, replace=False))
        if not g.has_edge(u, v) and not g.has_edge(v, u):
            g.add_edge(u, v)
            n_extra -= 1
    return g


TOPOLOGIES = ("cycle", "line", "star", "grid", "random")


def build_topology(
    kind: str,
    size: int,
    *,
    h: float | Sequence[float],
    input_levels: float | Sequence[float],
    output_levels: float | Sequence[float],
    seed: int = 0,
) -> Factory:
    """Build a named topology as a :class:`Factory`."""
    builders = {"cycle": cycle, "line": line, "star": star, "grid": grid}
    if kind == "random":
        graph = random_factory(size, seed=seed)
    elif kind in builders:
        graph = builders[kind](size)
    else:
        raise FactoryError(f"topology = {kind!r}: allowed are {', '.join(TOPOLOGIES)}")
    return Factory.from_graph(graph, h=h, input_levels=input_levels, output_levels=output_levels)
