"""The vehicle-level discrete-event simulator (SimPy): vehicles under probability guidance.

``mode = "aggregate"`` reproduces the aggregate model of the paper in distribution;
``mode = "physical"`` adds what a real floor does (finite shared fleet, empty travel, lost
dispatches, full buffers, real reverse trips, breakdowns). See ``docs/vehicles.md``.

Modules: :mod:`~swarmsim.vehicles.config` (the ``[vehicles]`` table),
:mod:`~swarmsim.vehicles.floor` (clock, PP and route processes),
:mod:`~swarmsim.vehicles.aggregate_mode`, :mod:`~swarmsim.vehicles.physical` (the two
modes), :mod:`~swarmsim.vehicles.fleet` (the physical floor's fleet policy), :mod:`~swarmsim.vehicles.transit` (trip times), :mod:`~swarmsim.vehicles.guidance`
(the laws, scalar: route guidance and PP sensors), :mod:`~swarmsim.vehicles.buffer` (the
physical floor's buffers), :mod:`~swarmsim.vehicles.simulate` (replicates, workers),
:mod:`~swarmsim.vehicles.result` (tables, summary). Benchmarks: :mod:`swarmsim.bench.vehicles`.
"""

from swarmsim.vehicles.config import MODES, TRANSIT_MODELS, Breakdowns, TransitSpec, VehicleConfig
from swarmsim.vehicles.result import VehicleResult
from swarmsim.vehicles.simulate import simulate_vehicles

__all__ = [
    "MODES",
    "TRANSIT_MODELS",
    "Breakdowns",
    "TransitSpec",
    "VehicleConfig",
    "VehicleResult",
    "simulate_vehicles",
]
