"""Design and check a new factory drawn as a networkx graph: a fork-join of five PPs.

    python examples/new_factory_from_networkx.py [--replicates 100]

The graph's nodes are the PPs (ids 1..N, an optional "pos" in metres for the floor layout),
its edges the transport routes, with a "delay" in control steps. The scenario is the same
table a TOML file holds, built in Python.
"""

import argparse

import networkx as nx

import swarmsim as ss

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--replicates", "-R", type=int, default=100)
args = parser.parse_args()

# PP 1 feeds two parallel lines (2 and 3, 4), which join at PP 5; PP 5 sends material back.
graph = nx.DiGraph()
for pp, pos in {1: (0, 0), 2: (10, 10), 3: (10, -10), 4: (20, -10), 5: (30, 0)}.items():
    graph.add_node(pp, pos=pos)
graph.add_edge(1, 2, delay=2)
graph.add_edge(1, 3, delay=2)
graph.add_edge(3, 4, delay=1)
graph.add_edge(2, 5, delay=3)
graph.add_edge(4, 5, delay=3)
graph.add_edge(5, 1, delay=4)

routes = list(graph.edges)
table = {
    "name": "fork-join-5",
    "description": "A fork-join of five PPs drawn with networkx",
    "steps": 200,
    "seed": 7,
    "factory": {
        "topology": "graph",
        "routes": [list(edge) for edge in routes],
        "positions": [list(graph.nodes[pp]["pos"]) for pp in sorted(graph.nodes)],
        "production_gain": 0.1,
        "input_levels": [20, 5, 5, 5, 5],
        "output_levels": [30, 10, 0, 10, 0],
    },
    "control": {
        "law": "procedure2",
        "gain": 0.5,
        "delta": "min",
        # the compensator of each PP assumes the delay of the routes into it
        "nominal_delay": [
            max(graph.edges[e]["delay"] for e in graph.in_edges(pp)) for pp in sorted(graph.nodes)
        ],
    },
    "transport": {"delay": [graph.edges[e]["delay"] for e in routes]},
    "disturbances": [{"step": 100, "pp": 5, "buffer": "output", "amount": -10.0}],
}
sc = ss.load_scenario(table)

design = ss.design(sc)
d = design.to_dict()
print(f"{sc.name}: delta_min {d['delta_min']:.4f}, margin {d['margin']:+.4f} ({d['verdict']})")

report = ss.check(sc, montecarlo=False, random_states=200)
print(report.to_pandas()[["name", "verdict"]].to_string(index=False))
print("no applicable check violated:", report.ok)

# A dead zone at half the smallest admissible one breaks the network condition (47).
half = sc.with_overrides({"control.delta": d["delta_min"] / 2})
print(
    "with half the dead zone:",
    "ok" if ss.check(half, montecarlo=False, random_states=200).ok else "violated",
)

res = ss.simulate(sc, replicates=args.replicates)
final = res.to_xarray().isel(step=-1).mean("replicate")
print("mean final levels (input, output) per PP:")
print(final.to_pandas().round(2).to_string())
