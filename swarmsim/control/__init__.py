"""Transportation control: normalizers, route controllers, the stochastic actuator."""

from swarmsim.control.actuator import actuate, actuator_moments
from swarmsim.control.controller import LAWS, RouteControllers
from swarmsim.control.normalizers import NORMALIZERS, make_normalizer

__all__ = [
    "LAWS",
    "NORMALIZERS",
    "RouteControllers",
    "actuate",
    "actuator_moments",
    "make_normalizer",
]
