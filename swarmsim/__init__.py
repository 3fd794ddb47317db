"""swarmsim: factories whose material is moved by vehicle swarms under probability control.

The flat API (``import swarmsim as ss``; reference in ``docs/api.md``)::

    sc = ss.load_scenario("paper/case-2-3")        # a built-in name, a path or a mapping
    sc2 = sc.with_overrides({"control.gain": 0.5})  # validated as the file would be
    res = ss.simulate(sc, replicates=200, seed=4)   # model="aggregate" | "vehicle"
    res.to_pandas(); res.to_xarray(); res.plot(); res.summary()
    ss.design(sc); ss.check(sc); ss.compare(sc, replicates=100)
    ss.sweep("paper/case-2-2", {"control.gain": [0.5, 0.75]}, replicates=100)  # docs/scaling.md

Every name here is imported when first used (PEP 562), so ``import swarmsim`` loads neither
NumPy nor SciPy, pandas, numba, matplotlib or rerun, and never selects a matplotlib backend.

Layers (dependencies point one way): :mod:`swarmsim.factory` (the graph and its matrices),
:mod:`swarmsim.control` (normalizers, route controllers, the stochastic actuator),
:mod:`swarmsim.theory` (dissipativity design and certificates, exact drift),
:mod:`swarmsim.scenario` (TOML scenarios), :mod:`swarmsim.aggregate` (the paper's aggregate
model), :mod:`swarmsim.vehicles` (the SimPy vehicle level), :mod:`swarmsim.recording` (rerun);
:mod:`swarmsim.api` (the flat API) and :mod:`swarmsim.cli` (the command) sit on top, and only
they import the analysis layer :mod:`swarmsim.analysis`.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

#: Public name -> the module that defines it. A new entry point of the flat API is one line
#: here (and one in docs/api.md's generator, which reads this table). A name must not be the
#: name of a subpackage of swarmsim: importing ``swarmsim.<name>`` would rebind the attribute
#: to the module.
_LAZY: dict[str, str] = {
    # functions
    "load_scenario": "swarmsim.api",
    "simulate": "swarmsim.api",
    "design": "swarmsim.api",
    "check": "swarmsim.api",
    "compare": "swarmsim.api",
    # a subpackage whose attribute "sweep" is itself, and callable: swarmsim.sweep(...) runs a
    # sweep and swarmsim.sweep.run_sweep(...) is there too, whichever import came first
    "sweep": "swarmsim.sweep",
    # the types they return
    "Scenario": "swarmsim.scenario.model",
    "AggregateResult": "swarmsim.aggregate.result",
    "VehicleResult": "swarmsim.vehicles.result",
    "Design": "swarmsim.theory.design",
    "CheckReport": "swarmsim.analysis.checks.result",
    "CheckResult": "swarmsim.analysis.checks.result",
    "Comparison": "swarmsim.analysis.compare",
    # errors
    "SwarmsimError": "swarmsim.errors",
    "ScenarioError": "swarmsim.errors",
    "FactoryError": "swarmsim.errors",
    "DesignError": "swarmsim.errors",
    "RecordingError": "swarmsim.recording.inputs",
}

__all__ = ["__version__", *_LAZY]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'swarmsim' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
