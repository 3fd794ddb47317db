"""Load a built-in scenario, simulate an ensemble, look at it as a table, an array and a figure.

    python examples/simulate_and_plot.py [--replicates 200]

Writes levels.png (the figure `swarmsim plot` draws) into the current directory.
"""

import argparse

import swarmsim as ss

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--replicates", "-R", type=int, default=200)
args = parser.parse_args()

sc = ss.load_scenario("paper/case-2-3")  # small delay, delay compensator (Procedure 2)
print(f"{sc.name}: {sc.factory.n_pp} PPs, {sc.factory.n_routes} routes, {sc.steps} steps")

res = ss.simulate(sc, replicates=args.replicates, seed=4)

# The tidy table: one row per replicate, step, PP and buffer (units of material).
frame = res.to_pandas()
final = frame[frame.step == sc.steps].groupby("buffer", observed=True)["level"].mean()
print("mean final level per buffer kind:", final.round(2).to_dict())

# The same numbers, labelled: dims (replicate, step, pp, buffer).
levels = res.to_xarray()
spread = levels.max(dim=("pp", "buffer")) - levels.min(dim=("pp", "buffer"))
print(f"mean spread of the levels at step {sc.steps}: {float(spread.isel(step=-1).mean()):.3f}")
print("design margin of (47):", round(levels.attrs["margin"], 4), levels.attrs["verdict"])

# The summary.json content, and the figure.
summary = res.summary()
print(f"mass balance within {summary['mass_balance_max_error']:.1e} units")
res.plot().savefig("levels.png", dpi=100)
print("wrote levels.png")
