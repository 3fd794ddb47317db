"""The vehicle level against the aggregate model on case 2-3: the same scenario, two models.

    python examples/vehicles_vs_aggregate.py [--replicates 100] [--steps 300]

In mode "aggregate" the vehicles reproduce the aggregate model in distribution; on a
physical floor (a finite fleet, empty trips, lost dispatches) they depart from it when the
fleet is small.
"""

import argparse

import swarmsim as ss

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--replicates", "-R", type=int, default=100)
parser.add_argument("--steps", type=int, default=300)
args = parser.parse_args()
R, T = args.replicates, args.steps

sc = ss.load_scenario("paper/case-2-3")
aggregate = ss.simulate(sc, replicates=R, steps=T, seed=1)
vehicles = ss.simulate(sc, replicates=R, steps=T, seed=2, model="vehicle", mode="aggregate")
floor = ss.simulate(sc, replicates=R, steps=T, seed=3, model="vehicle", mode="physical", fleet=8)

mean = {
    name: r.to_xarray().mean("replicate")
    for name, r in [("aggregate", aggregate), ("vehicles", vehicles), ("floor, 8 vehicles", floor)]
}
for name in ("vehicles", "floor, 8 vehicles"):
    gap = abs(mean[name] - mean["aggregate"]).mean()
    print(f"{name:<18} mean |difference| of the ensemble means: {float(gap):.3f} units")

s = floor.summary()
print(f"floor: {s['lost_dispatches']} lost dispatches, utilisation {s['utilisation']:.2f}")

# The comparison `swarmsim compare` makes, with its verdict.
cmp = ss.compare(sc, replicates=R, steps=T, ks_steps=[T // 2, T])
print("compare:", cmp.sentence(), "-", cmp.reason)
