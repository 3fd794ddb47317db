"""Scenarios: the validated model, the TOML loader and the built-in scenario files.

The names load when first used (PEP 562): ``swarmsim list`` reads the built-in files through
:mod:`swarmsim.scenario.builtin` without importing the loader (NumPy, SciPy, networkx).
"""

from __future__ import annotations

import importlib
from typing import Any

#: Public name -> the module that defines it.
_LAZY = {
    "Disturbance": "swarmsim.scenario.model",
    "Flow": "swarmsim.scenario.model",
    "Scenario": "swarmsim.scenario.model",
    "TransportSpec": "swarmsim.scenario.model",
    "builtin_names": "swarmsim.scenario.builtin",
    "builtin_root": "swarmsim.scenario.builtin",
    "resolve_scenario": "swarmsim.scenario.builtin",
    "load_scenario": "swarmsim.scenario.loader",
    "parse_scenario": "swarmsim.scenario.loader",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'swarmsim.scenario' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
