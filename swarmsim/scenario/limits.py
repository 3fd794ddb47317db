"""The largest values a scenario may hold, each set by what it costs to run (docs/reliability.md,
"Inputs and limits").

A value beyond one of these is refused when the file is read, with the key named, rather
than ending minutes or gigabytes later in a MemoryError or a result of NaNs.
"""

from __future__ import annotations

__all__ = [
    "MAX_DELAY",
    "MAX_MATERIAL",
    "MAX_NOMINAL_DELAY",
    "MAX_PPS",
    "MAX_ROUTES",
    "MAX_SCENARIO_BYTES",
    "MAX_SWARM_VEHICLES",
    "MIN_POSITION_INTERVAL",
]

#: Largest compensator (nominal) delay, control steps. Proposition 8's certificate (``swarmsim
#: design``) solves three symmetric eigenproblems of size 2 (d + 1) per PP, so its cost grows
#: as d^3: on this project's 2-core machine 0.02-0.16 s of CPU per PP at d = 100, 0.07-0.27 s
#: at 200 and 1.9 s at 400, several times more when the machine is loaded (d = 1000 took
#: minutes for six PPs, d = 10^6 asked for 22.8 GB). The paper's delays are 5-12 steps.
MAX_NOMINAL_DELAY = 100
#: Largest transport delay, control steps. The aggregate model keeps a ring of D + 1 steps
#: of arrivals per PP and replicate (8 bytes each), and the vehicle level one vehicle per
#: step of a trip: 10^5 steps is 0.8 MB per PP and replicate, and far beyond any run length
#: in use (the paper's delays are 5-12 steps).
MAX_DELAY = 100_000
#: Most PPs a factory may have. networkx holds about 1 kB per PP and route, and the design's
#: eigen-solve of the M x M network matrix took 1.7 s for a 10,000-PP cycle and 24 s for the
#: 100,000-PP cycle of the aggregate benchmark; grids and stars converge more slowly (about
#: 8 s at 2,000 PPs, over 2 minutes at 10,000), which this limit does not bound.
MAX_PPS = 200_000
#: Most routes of an explicit graph (``topology = "graph"``): the network matrix is M x M.
MAX_ROUTES = 4 * MAX_PPS
#: Largest magnitude of a stock level, flow rate or disturbance amount, units of material.
#: Dispatches move single units, and float64 resolves 1 unit only below 2^53 ~ 9e15: with
#: 1e12 a level can grow by a 10^3-fold over a run before the unit is lost in rounding (and
#: 1e308 overflowed to inf, giving a NaN mass balance).
MAX_MATERIAL = 1e12
#: Smallest ``[vehicles] position_interval``, control steps: 100 samples a step, the same
#: bound as ``--samples-per-step``; positions.parquet has one row per vehicle per sample.
MIN_POSITION_INTERVAL = 0.01
#: Largest scenario file, bytes (a 5,000-PP explicit graph with positions is about 1 MB).
MAX_SCENARIO_BYTES = 16 * 2**20
#: Most candidate vehicles per route of the swarm actuator (``[transport] actuator``). A
#: route's draw walks the binomial law from 0 up to the count it moves (a few terms, as the
#: mean is ``|u_c| <= 1``), so K costs nothing per step; the bound keeps a typo (10**9) from
#: standing for a design no floor can have.
MAX_SWARM_VEHICLES = 10_000
