"""Dotted-key overrides of a scenario's TOML table, validated like a scenario file.

A key names a value of the scenario file by its path: ``control.gain``, ``transport.delay``,
``factory.input_levels``, ``flows[2].rate`` (1-based index into an array of tables, as in the
loader's messages). Applying overrides edits a copy of the file's table and validates the
result with :func:`swarmsim.scenario.parse_scenario`, so a bad value is reported exactly as
in a scenario file, with ``source`` naming where the override came from.

The table editing is the scenario layer's own (:mod:`swarmsim.scenario.overrides`, which
``Scenario.with_overrides`` uses too); the sweep keeps the edited table, because a point's
``scenario.toml`` and its tasks are made from it, and names each point in its errors.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

from swarmsim.scenario import parse_scenario
from swarmsim.scenario.model import Scenario
from swarmsim.scenario.overrides import apply_overrides as override_table

__all__ = ["apply_overrides", "override_table", "split_key"]

_SEGMENT = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)(?:\[([0-9]+)\])?")


def split_key(key: str) -> list[tuple[str, int | None]]:
    """``"flows[2].rate"`` -> ``[("flows", 2), ("rate", None)]`` (to read a base value back);
    ValueError when malformed."""
    parts = []
    for seg in key.split("."):
        m = _SEGMENT.fullmatch(seg)
        if m is None:
            raise ValueError(seg)
        parts.append((m.group(1), None if m.group(2) is None else int(m.group(2))))
    return parts


def apply_overrides(
    table: Mapping[str, Any], overrides: Mapping[str, Any], source: str
) -> tuple[Scenario, dict[str, Any]]:
    """The validated scenario of ``table`` with ``overrides``, and its TOML table.

    ``source`` names the origin in every error (e.g. ``sweep.toml, point 3``). A
    ``[vehicles]`` table is validated too (as ``swarmsim run`` does for any model).
    """
    new = override_table(table, overrides, source)  # the loader's own dotted-key editing
    scenario = parse_scenario(new, source)
    if scenario.vehicles:
        from swarmsim.vehicles import VehicleConfig

        VehicleConfig.from_table(scenario.vehicles, source=source, factory=scenario.factory)
    return scenario, new
