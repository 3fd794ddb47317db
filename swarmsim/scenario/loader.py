"""Read a scenario from a TOML file (stdlib ``tomllib``) into a validated :class:`Scenario`.

The schema is the public contract of issue 2, item 6; see ``scenarios/paper/case-2-3.toml``
for a commented example. In short::

    name, description, steps, seed           top level
    [factory]    topology, size, routes, positions, production_gain, input_levels, output_levels
    [control]    law, normalizer, gain, delta, nominal_delay, theta_max
    [control]    ... dead_zone (optional override of the derived dead zone)
    [transport]  delay = 5 | [5, 6, ...] | {min = 8, max = 12, per = "route" | "trip"}
                 | {per = ..., distribution = "geometric", min = 2, mean = 10, max = 60},
                 actuator = "single" | {model = "swarm", vehicles = K}
    [[flows]]    pp, buffer, rate
    [[disturbances]]  step, pp, buffer, amount
    [vehicles]   any table; kept raw for the vehicle-level simulator, which validates it

Rules:

* Unknown keys are rejected at every level. Every error is a
  :class:`~swarmsim.errors.ScenarioError` naming the file, the dotted key (``control.gain``,
  ``flows[2].buffer``), the value and what is allowed.
* Indices in keys are 1-based, like PP ids and route numbers: ``flows[1]`` is the first flow,
  ``factory.routes[3]`` the third route.
* Booleans are not numbers. Delays and steps are integers (``5``, not ``5.0``).
* Lists "per PP" have one entry per PP in id order 1..N; lists "per route" one entry per
  route in the factory's route order (the order of ``factory.routes`` for
  ``topology = "graph"``; for named topologies the order ``swarmsim design`` lists).
* Delays drawn ``per = "route"`` come from ``swarmsim.rng.scenario_stream(seed,
  "route-delays")`` with the file's ``seed`` key, once per scenario: every replicate of every
  run of the same file sees the same factory, even when a run overrides the seed of its
  replicates. The same holds for the graph of ``topology = "random"``.
"""

from __future__ import annotations

import copy
import dataclasses
import re
import tomllib
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import networkx as nx
import numpy as np

from swarmsim.control.controller import LAWS
from swarmsim.control.normalizers import NORMALIZERS
from swarmsim.control.spec import ControlSpec
from swarmsim.errors import FactoryError, ScenarioError
from swarmsim.factory import Factory, cycle, grid, line, random_factory, star
from swarmsim.rng import scenario_stream
from swarmsim.scenario.builtin import resolve_scenario
from swarmsim.scenario.checks import MISSING, Checker
from swarmsim.scenario.delay_law import (
    DEFAULT_TAIL_MASS,
    DISTRIBUTIONS,
    DelayLaw,
    default_geometric_max,
)
from swarmsim.scenario.limits import (
    MAX_DELAY,
    MAX_MATERIAL,
    MAX_NOMINAL_DELAY,
    MAX_PPS,
    MAX_ROUTES,
    MAX_SCENARIO_BYTES,
    MAX_SWARM_VEHICLES,
)
from swarmsim.scenario.model import (
    ACTUATOR_MODELS,
    BUFFERS,
    Disturbance,
    Flow,
    Scenario,
    TransportSpec,
)

__all__ = ["DEFAULT_SEED", "TOPOLOGY_NAMES", "load_scenario", "parse_scenario"]

#: Seed used when a file has no ``seed`` key.
DEFAULT_SEED = 0
#: Values of ``factory.topology``: the named topologies and ``graph`` (explicit routes).
TOPOLOGY_NAMES = ("cycle", "line", "star", "grid", "random", "graph")
#: Purpose string of the scenario-level stream for per-route delay draws.
ROUTE_DELAY_STREAM = "route-delays"

_NAMED_BUILDERS: dict[str, Callable[..., nx.DiGraph]] = {
    "cycle": cycle,
    "line": line,
    "star": star,
    "grid": grid,
}
_NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")
_DELAY_PER = ("route", "trip")

_TOP_KEYS = (
    "name",
    "description",
    "steps",
    "seed",
    "factory",
    "control",
    "transport",
    "flows",
    "disturbances",
    "vehicles",
)
_FACTORY_KEYS = (
    "topology",
    "size",
    "routes",
    "positions",
    "production_gain",
    "input_levels",
    "output_levels",
)
_CONTROL_KEYS = (
    "law",
    "normalizer",
    "gain",
    "delta",
    "dead_zone",
    "nominal_delay",
    "theta_max",
)
_TRANSPORT_KEYS = ("delay", "actuator")
_ACTUATOR_KEYS = ("model", "vehicles")
_DELAY_RANGE_KEYS = ("per", "distribution", "min", "max", "mean")
_FLOW_KEYS = ("pp", "buffer", "rate")
_DISTURBANCE_KEYS = ("step", "pp", "buffer", "amount")


# ---------------------------------------------------------------------- public API
def load_scenario(path: str | Path) -> Scenario:
    """Load and validate the scenario file ``path`` (a file path or a built-in name such as
    ``paper/case-2-3``, see :func:`swarmsim.scenario.builtin.resolve_scenario`).

    Per-route delay draws and random topologies use the file's ``seed`` key (not a seed a
    run may override), so the same file always gives the same factory.
    """
    file = resolve_scenario(path)
    source = str(file)
    try:
        with file.open("rb") as fh:  # no more than the limit is read, whatever the file holds
            text = fh.read(MAX_SCENARIO_BYTES + 1)
    except OSError as exc:
        raise ScenarioError(source, "<file>", source, f"a readable file ({exc.strerror})") from exc
    if len(text) > MAX_SCENARIO_BYTES:
        raise ScenarioError(
            source, "<file>", source, f"a scenario file of at most {MAX_SCENARIO_BYTES:,} bytes"
        )
    try:
        table = tomllib.loads(text.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise ScenarioError(source, "<file>", source, "UTF-8 encoded TOML") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(source, "<syntax>", str(exc), "valid TOML 1.0") from exc
    return parse_scenario(table, source, path=file)


def parse_scenario(table: Mapping[str, Any], source: str, path: Path | None = None) -> Scenario:
    """Validate a parsed TOML table (as :func:`tomllib.loads` returns it) into a Scenario.

    ``source`` names the table's origin in error messages (a file path or e.g.
    ``<memory>``); ``path`` is stored in :attr:`Scenario.path`.
    """
    ctx = Checker(source)
    ctx.check_keys("", table, _TOP_KEYS, required=("name", "steps", "factory", "control"))
    name = ctx.string("name", table["name"])
    if not _NAME_RE.fullmatch(name):
        ctx.fail("name", name, "letters, digits, '.', '_' and '-' (it names output files)")
    description = ctx.string("description", table.get("description", ""))
    steps = ctx.integer("steps", table["steps"], minimum=1)
    seed = ctx.integer("seed", table.get("seed", DEFAULT_SEED), minimum=0)

    factory = _parse_factory(ctx, ctx.table("factory", table["factory"]), seed, name)
    transport = _parse_transport(
        ctx, ctx.table("transport", table.get("transport", {})), factory, seed
    )
    control = _parse_control(ctx, ctx.table("control", table["control"]), factory, transport)
    factory = dataclasses.replace(factory, route_delays=transport.delays.copy())

    flows = tuple(
        _parse_flow(ctx, f"flows[{k}]", item, factory)
        for k, item in enumerate(ctx.array_of_tables("flows", table.get("flows", [])), start=1)
    )
    disturbances = tuple(
        _parse_disturbance(ctx, f"disturbances[{k}]", item, factory, steps)
        for k, item in enumerate(
            ctx.array_of_tables("disturbances", table.get("disturbances", [])), start=1
        )
    )
    vehicles = copy.deepcopy(ctx.table("vehicles", table.get("vehicles", {})))
    return Scenario(
        name=name,
        steps=steps,
        seed=seed,
        factory=factory,
        control=control,
        transport=transport,
        flows=flows,
        disturbances=disturbances,
        description=description,
        vehicles=vehicles,
        source=source,
        path=None if path is None else Path(path),
        raw=copy.deepcopy(dict(table)),  # the one source of truth with_overrides edits
    )


# ---------------------------------------------------------------------- [factory]
def _parse_factory(ctx: Checker, table: dict[str, Any], seed: int, scenario_name: str) -> Factory:
    ctx.check_keys("factory", table, _FACTORY_KEYS, required=("topology", "production_gain"))
    topology = ctx.choice("factory.topology", table["topology"], TOPOLOGY_NAMES)
    if topology == "graph":
        graph = _explicit_graph(ctx, table, scenario_name)
    else:
        for key in ("routes", "positions"):
            if key in table:
                ctx.fail(f"factory.{key}", table[key], 'only allowed with topology = "graph"')
        if "size" not in table:
            ctx.fail("factory.size", MISSING, f'required for topology = "{topology}"')
        size = ctx.integer("factory.size", table["size"], minimum=1, maximum=MAX_PPS)
        try:
            if topology == "random":
                # Seeded from the file's seed so that the scenario always has the same graph.
                graph = random_factory(size, seed=seed)
            else:
                graph = _NAMED_BUILDERS[topology](size)
        except FactoryError as exc:
            raise ScenarioError(ctx.source, "factory.size", size, str(exc)) from exc
    graph = _in_id_order(graph)
    n = graph.number_of_nodes()

    def gain(key: str, v: Any) -> float:
        return ctx.number(
            key, v, low=0.0, high=1.0, open_low=True, open_high=True, what=" (production gain h)"
        )

    def level(key: str, v: Any) -> float:
        return _material(ctx, key, v)

    h = ctx.per_item("factory.production_gain", table["production_gain"], n, "PP", gain)
    levels = {
        key: ctx.per_item(f"factory.{key}", table.get(key, 0.0), n, "PP", level)
        for key in ("input_levels", "output_levels")
    }
    try:
        factory = Factory.from_graph(
            graph,
            h=h,
            input_levels=levels["input_levels"],
            output_levels=levels["output_levels"],
            name=scenario_name if topology == "graph" else None,
        )
        if topology == "graph":
            # networkx iterates edges grouped by source; the file's route order is the
            # contract for per-route lists (delays, gains), so restore it.
            file_order = np.asarray(table["routes"], dtype=np.int64) - 1
            factory = dataclasses.replace(factory, routes=file_order)
        return factory
    except FactoryError as exc:
        raise ScenarioError(ctx.source, "factory", topology, str(exc)) from exc


def _in_id_order(graph: nx.DiGraph) -> nx.DiGraph:
    """``graph`` with its nodes in id order ``1..N``: per-PP lists in a file are in id order,
    and :meth:`Factory.from_graph` takes ``graph.nodes`` order as the PP order."""
    ids = list(graph.nodes)
    if ids == list(range(1, len(ids) + 1)):
        return graph
    ordered = nx.DiGraph(**graph.graph)
    ordered.add_nodes_from(sorted(graph.nodes(data=True)))
    ordered.add_edges_from(graph.edges(data=True))
    return ordered


def _explicit_graph(ctx: Checker, table: dict[str, Any], scenario_name: str) -> nx.DiGraph:
    """The graph of ``topology = "graph"``: PPs ``1..N`` and the listed routes, in order."""
    if "routes" not in table:
        ctx.fail(
            "factory.routes",
            MISSING,
            'required for topology = "graph": a list of [source, destination] PP ids',
        )
    routes = table["routes"]
    if not isinstance(routes, list) or not routes or len(routes) > MAX_ROUTES:
        ctx.fail(
            "factory.routes",
            routes
            if not isinstance(routes, list) or len(routes) < 10
            else f"<{len(routes)} routes>",
            f"a non-empty list of at most {MAX_ROUTES:,} [source, destination] PP ids",
        )
    for k, r in enumerate(routes, start=1):
        if not (
            isinstance(r, list)
            and len(r) == 2
            and all(isinstance(v, int) and not isinstance(v, bool) for v in r)
        ):
            ctx.fail(f"factory.routes[{k}]", r, "a pair [source, destination] of integer PP ids")
    if "size" in table:
        n = ctx.integer("factory.size", table["size"], minimum=2, maximum=MAX_PPS)
    else:
        n = max(max(r) for r in routes)
        if n > MAX_PPS:
            ctx.fail("factory.routes", f"<PP id {n}>", f"PP ids in 1..{MAX_PPS:,} (N = largest id)")
    seen: dict[tuple[int, int], int] = {}
    for k, (s, d) in enumerate(routes, start=1):
        key = f"factory.routes[{k}]"
        if not (1 <= s <= n and 1 <= d <= n):
            ctx.fail(
                key, [s, d], f"PP ids in 1..{n}" + ("" if "size" in table else " (N = largest id)")
            )
        if s == d:
            ctx.fail(key, [s, d], "a route joins two different PPs (this is a self-loop)")
        if (s, d) in seen:
            ctx.fail(key, [s, d], f"each route once; it is already factory.routes[{seen[(s, d)]}]")
        seen[(s, d)] = k
    on_route = {v for r in routes for v in r}
    if n < 2 or len(on_route) < n:
        lonely = [i for i in range(1, n + 1) if i not in on_route]
        ctx.fail(
            "factory.routes",
            routes,
            f"every PP 1..{n} on at least one route; PP {lonely[0] if lonely else 1} is on none",
        )
    graph = nx.DiGraph(name=scenario_name)
    positions = None
    if "positions" in table:
        positions = ctx.per_item(
            "factory.positions", table["positions"], n, "PP", lambda k, v: _point(ctx, k, v)
        )
    for i in range(1, n + 1):
        if positions is None:
            graph.add_node(i)
        else:
            graph.add_node(i, pos=positions[i - 1])
    graph.add_edges_from((s, d) for s, d in routes)
    return graph


def _point(ctx: Checker, key: str, value: Any) -> tuple[float, float]:
    if not (isinstance(value, list) and len(value) == 2):
        ctx.fail(key, value, "a pair [x, y] of finite numbers (metres)")
    return (
        ctx.number(f"{key}[1]", value[0], what=" (metres)"),
        ctx.number(f"{key}[2]", value[1], what=" (metres)"),
    )


# ---------------------------------------------------------------------- [transport]
def _material(ctx: Checker, key: str, value: Any) -> float:
    """An amount of material (level, rate, disturbance) within +-MAX_MATERIAL units."""
    return ctx.number(key, value, low=-MAX_MATERIAL, high=MAX_MATERIAL, what=" (units of material)")


def _delay_int(ctx: Checker, key: str, value: Any, maximum: int = MAX_DELAY, why: str = "") -> int:
    if isinstance(value, int) and not isinstance(value, bool) and 0 <= value <= maximum:
        return int(value)
    ctx.fail(
        key,
        value,
        f"an integer number of control steps >= 0 (0 = no delay), at most {maximum:,}{why}",
    )


def _parse_actuator(ctx: Checker, value: Any) -> tuple[str, int]:
    """``(model, K)`` of ``transport.actuator``: ``"single"`` (K = 1), ``{model = "single"}``
    or ``{model = "swarm", vehicles = K}``."""
    key = "transport.actuator"
    allowed = f'"single", or a table {{model = "swarm", vehicles = K}} with K in 1..{MAX_SWARM_VEHICLES:,}'
    if isinstance(value, str):
        if value != "single":
            ctx.fail(key, value, allowed)
        return "single", 1
    if not isinstance(value, dict):
        ctx.fail(key, value, allowed)
    ctx.check_keys(key, value, _ACTUATOR_KEYS, required=("model",))
    model = ctx.choice(f"{key}.model", value["model"], ACTUATOR_MODELS)
    if model == "single":
        if "vehicles" in value:
            ctx.fail(f"{key}.vehicles", value["vehicles"], 'only allowed with model = "swarm"')
        return "single", 1
    if "vehicles" not in value:
        ctx.fail(f"{key}.vehicles", MISSING, 'required with model = "swarm": an integer K >= 1')
    k = ctx.integer(f"{key}.vehicles", value["vehicles"], minimum=1, maximum=MAX_SWARM_VEHICLES)
    return "swarm", k


def _parse_transport(
    ctx: Checker, table: dict[str, Any], factory: Factory, seed: int
) -> TransportSpec:
    ctx.check_keys("transport", table, _TRANSPORT_KEYS)
    actuator, vehicles = _parse_actuator(ctx, table.get("actuator", "single"))
    spec = _parse_delays(ctx, table, factory, seed)
    return dataclasses.replace(spec, actuator=actuator, vehicles=vehicles)


def _parse_delays(
    ctx: Checker, table: dict[str, Any], factory: Factory, seed: int
) -> TransportSpec:
    m = factory.n_routes
    delay = table.get("delay", 0)
    key = "transport.delay"
    if isinstance(delay, dict):
        law = _parse_delay_law(ctx, key, delay)
        per = ctx.choice(f"{key}.per", delay["per"], _DELAY_PER)
        low, high = law.low, law.high
        if per == "route":
            # Once per scenario, inclusive of both ends, shared by every replicate.
            rng = scenario_stream(seed, ROUTE_DELAY_STREAM)
            drawn = law.draw(rng, m).astype(np.int64)
            return TransportSpec(kind="route", delays=drawn, low=low, high=high, law=law)
        # Drawn anew for each dispatch by the simulator; the nominal upper bound stands in.
        return TransportSpec(
            kind="trip", delays=np.full(m, high, dtype=np.int64), low=low, high=high, law=law
        )
    if isinstance(delay, list):
        if len(delay) != m:
            ctx.fail(
                key, delay, f"a list of {m} delays, one per route in route order (got {len(delay)})"
            )
        values = [_delay_int(ctx, f"{key}[{k}]", v) for k, v in enumerate(delay, start=1)]
        return TransportSpec(kind="fixed", delays=np.array(values, dtype=np.int64))
    if isinstance(delay, int) and not isinstance(delay, bool):
        value = _delay_int(ctx, key, delay)
        return TransportSpec(kind="fixed", delays=np.full(m, value, dtype=np.int64))
    ctx.fail(
        key,
        delay,
        "an integer number of steps >= 0, a list of them (one per route), or a table "
        '{min = ..., max = ..., per = "route" | "trip"} (optionally distribution = "geometric" '
        "with mean = ...)",
    )


def _parse_delay_law(ctx: Checker, key: str, delay: dict[str, Any]) -> DelayLaw:
    """The law of ``transport.delay = {per = ..., distribution = ..., min, max, mean}``
    (:func:`parse_delay_law` once its keys are checked)."""
    ctx.check_keys(key, delay, _DELAY_RANGE_KEYS, required=("min", "per"))
    return parse_delay_law(ctx, key, delay)


def parse_delay_law(ctx: Checker, key: str, delay: Mapping[str, Any]) -> DelayLaw:
    """The law of a table ``{distribution = ..., min, max, mean}`` at ``key`` (steps):
    ``uniform`` (the default) needs ``min`` and ``max``; ``geometric`` needs ``min`` and
    ``mean`` and takes ``max`` (default: where the untruncated tail is below
    DEFAULT_TAIL_MASS), see :mod:`swarmsim.scenario.delay_law`. Errors name ``key``'s
    fields; the caller checks which other keys the table may hold (``transport.delay``:
    ``per``; ``vehicles.transit``: ``model``)."""
    if "min" not in delay:
        ctx.fail(f"{key}.min", MISSING, f"required key in [{key}]")
    distribution = ctx.choice(
        f"{key}.distribution", delay.get("distribution", "uniform"), DISTRIBUTIONS
    )
    low = _delay_int(ctx, f"{key}.min", delay["min"])
    if distribution == "uniform":
        if "mean" in delay:
            ctx.fail(
                f"{key}.mean",
                delay["mean"],
                'only allowed with distribution = "geometric" (a uniform delay\'s mean is '
                "(min + max) / 2)",
            )
        if "max" not in delay:
            ctx.fail(f"{key}.max", MISSING, 'required with distribution = "uniform"')
        high = _delay_int(ctx, f"{key}.max", delay["max"])
        if low > high:
            ctx.fail(f"{key}.max", high, f"an integer >= {key}.min = {low}")
        return DelayLaw.uniform(low, high)
    if "mean" not in delay:
        ctx.fail(
            f"{key}.mean",
            MISSING,
            'required with distribution = "geometric": the mean delay, steps, >= min',
        )
    mean = ctx.number(f"{key}.mean", delay["mean"], low=float(low), what=" (steps; >= min)")
    if "max" in delay:
        high = _delay_int(ctx, f"{key}.max", delay["max"])
        if high < low:
            ctx.fail(f"{key}.max", high, f"an integer >= {key}.min = {low}")
        if mean > low and not high > 2 * mean - low:
            # the geometric's mean lies below the midpoint of min..max (uniform at q = 1)
            ctx.fail(
                f"{key}.max",
                high,
                f"an integer above 2 mean - min = {2 * mean - low:g} (a geometric on min..max "
                'has its mean below the midpoint; at the midpoint use distribution = "uniform")',
            )
    else:
        high = default_geometric_max(low, mean)
        if high > MAX_DELAY:
            ctx.fail(
                f"{key}.mean",
                delay["mean"],
                f"a mean whose default max (tail above it <= {DEFAULT_TAIL_MASS:g}) is at most "
                f"{MAX_DELAY:,} steps (it would be {high:,}); give {key}.max",
            )
    return DelayLaw.geometric(low, mean, high)


# ---------------------------------------------------------------------- [control]
def _parse_control(
    ctx: Checker, table: dict[str, Any], factory: Factory, transport: TransportSpec
) -> ControlSpec:
    ctx.check_keys("control", table, _CONTROL_KEYS, required=("law", "gain"))
    n, m = factory.n_pp, factory.n_routes
    law = ctx.choice("control.law", table["law"], LAWS)
    normalizer = ctx.choice("control.normalizer", table.get("normalizer", "arctan"), NORMALIZERS)

    theta_max = None
    if normalizer == "linear":
        if "theta_max" not in table:
            ctx.fail(
                "control.theta_max", MISSING, 'required with normalizer = "linear": a number > 0'
            )
        theta_max = ctx.number("control.theta_max", table["theta_max"], low=0.0, open_low=True)
    elif "theta_max" in table:
        ctx.fail("control.theta_max", table["theta_max"], 'only allowed with normalizer = "linear"')

    def positive(key: str, v: Any) -> float:
        return ctx.number(key, v, low=0.0, open_low=True, what=" (1 / units of material)")

    gain = ctx.per_item("control.gain", table["gain"], m, "route", positive)

    def dead_zone(key: str, v: Any) -> float:
        return ctx.number(key, v, low=0.0, what=' (units of material), or "min"')

    delta: str | float | tuple[float, ...]
    raw_delta = table.get("delta", "min")
    if law == "consensus":
        # The consensus algorithm has no dead zone: "min" (= 0 for this law) or 0 are
        # accepted, anything else would be silently dropped, so it is rejected.
        no_dead_zone = raw_delta == "min" or (
            isinstance(raw_delta, int | float)
            and not isinstance(raw_delta, bool)
            and raw_delta == 0
        )
        if not no_dead_zone:
            ctx.fail(
                "control.delta",
                raw_delta,
                'law = "consensus" has no dead zone: remove it, or set "min" or 0',
            )
        delta = 0.0
    elif isinstance(raw_delta, str):
        if raw_delta != "min":
            ctx.fail(
                "control.delta", raw_delta, '"min" (the smallest the law admits) or a number >= 0'
            )
        delta = "min"
    else:
        delta = ctx.per_item("control.delta", raw_delta, m, "route", dead_zone)

    dead_zone_override: float | tuple[float, ...] | None = None
    if "dead_zone" in table:
        if law == "consensus":
            ctx.fail("control.dead_zone", table["dead_zone"], 'law = "consensus" has no dead zone')

        def width(key: str, v: Any) -> float:
            return ctx.number(key, v, low=0.0, what=" (units of material)")

        dead_zone_override = ctx.per_item(
            "control.dead_zone", table["dead_zone"], m, "route", width
        )

    nominal: int | tuple[int, ...] | None = None
    if "nominal_delay" in table:
        if law != "procedure2":
            ctx.fail(
                "control.nominal_delay",
                table["nominal_delay"],
                f'only allowed with law = "procedure2" (law = "{law}" has no delay compensator)',
            )

        def steps(key: str, v: Any) -> int:
            # the certificate's cost grows as d^3 (scenario/limits.py)
            return _delay_int(
                ctx, key, v, MAX_NOMINAL_DELAY, "; the certificate's cost grows as d^3"
            )

        nominal = ctx.per_item("control.nominal_delay", table["nominal_delay"], n, "PP", steps)
    elif (
        law == "procedure2"
        and transport.kind != "trip"
        and int(transport.delays.max(initial=0)) > MAX_NOMINAL_DELAY
    ):
        ctx.fail(
            "transport.delay",
            int(transport.delays.max(initial=0)),
            f'law = "procedure2" takes the delays as the compensator\'s nominal delays, at most '
            f"{MAX_NOMINAL_DELAY} steps (its certificate's cost grows as d^3); give "
            "control.nominal_delay",
        )
    elif law == "procedure2" and transport.kind == "trip":
        ctx.fail(
            "control.nominal_delay",
            MISSING,
            'required for law = "procedure2" when transport.delay is drawn per = "trip" '
            "(the true delay varies; the paper uses its upper bound)",
        )
    return ControlSpec(
        law=law,
        normalizer=normalizer,
        gain=gain,
        delta=delta,
        theta_max=theta_max,
        nominal_delay=nominal,
        dead_zone=dead_zone_override,
    )


# ---------------------------------------------------------------------- [[flows]], [[disturbances]]
def _pp_index(ctx: Checker, key: str, value: Any, factory: Factory) -> int:
    """0-based index of the PP with user id ``value`` (ids are ``1..N``)."""
    pp = ctx.integer(key, value, minimum=1, maximum=factory.n_pp)
    return factory.pp_ids.index(pp)


def _parse_flow(ctx: Checker, key: str, table: dict[str, Any], factory: Factory) -> Flow:
    ctx.check_keys(key, table, _FLOW_KEYS, required=_FLOW_KEYS)
    return Flow(
        pp=_pp_index(ctx, f"{key}.pp", table["pp"], factory),
        buffer=ctx.choice(f"{key}.buffer", table["buffer"], BUFFERS),
        rate=_material(ctx, f"{key}.rate", table["rate"]),
    )


def _parse_disturbance(
    ctx: Checker, key: str, table: dict[str, Any], factory: Factory, steps: int
) -> Disturbance:
    ctx.check_keys(key, table, _DISTURBANCE_KEYS, required=_DISTURBANCE_KEYS)
    return Disturbance(
        step=ctx.integer(f"{key}.step", table["step"], minimum=0, maximum=steps),
        pp=_pp_index(ctx, f"{key}.pp", table["pp"], factory),
        buffer=ctx.choice(f"{key}.buffer", table["buffer"], BUFFERS),
        amount=_material(ctx, f"{key}.amount", table["amount"]),
    )
