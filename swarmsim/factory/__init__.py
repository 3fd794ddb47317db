"""Factory topology: PPs, routes, the matrices A and B, layouts."""

from swarmsim.factory.factory import Factory, input_row, output_row
from swarmsim.factory.topologies import (
    TOPOLOGIES,
    build_topology,
    cycle,
    grid,
    line,
    random_factory,
    star,
)

__all__ = [
    "TOPOLOGIES",
    "Factory",
    "build_topology",
    "cycle",
    "grid",
    "input_row",
    "line",
    "output_row",
    "random_factory",
    "star",
]
