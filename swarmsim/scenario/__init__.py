"""Scenarios: the validated model, the TOML loader and the built-in scenario files."""

from swarmsim.scenario.builtin import builtin_names, builtin_root, resolve_scenario
from swarmsim.scenario.loader import load_scenario, parse_scenario
from swarmsim.scenario.model import Disturbance, Flow, Scenario, TransportSpec

__all__ = [
    "Disturbance",
    "Flow",
    "Scenario",
    "TransportSpec",
    "builtin_names",
    "builtin_root",
    "load_scenario",
    "parse_scenario",
    "resolve_scenario",
]
