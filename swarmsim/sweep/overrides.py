"""Dotted-key overrides of a scenario's TOML table, validated like a scenario file.

A key names a value of the scenario file by its path: ``control.gain``, ``transport.delay``,
``factory.input_levels``, ``flows[2].rate`` (1-based index into an array of tables, as in the
loader's messages). Applying overrides edits a copy of the file's table and validates the
result with :func:`swarmsim.scenario.parse_scenario`, so a bad value is reported exactly as
in a scenario file, with ``source`` naming where the override came from.

This is the small override path the sweep needs; ``Scenario.with_overrides`` (same dotted
keys) is meant to take its place once it exists.
"""

from __future__ import annotations

import copy
import re
from collections.abc import Mapping
from typing import Any

from swarmsim.errors import ScenarioError
from swarmsim.scenario import parse_scenario
from swarmsim.scenario.model import Scenario

__all__ = ["apply_overrides", "override_table", "split_key"]

_SEGMENT = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)(?:\[([0-9]+)\])?")


def split_key(key: str) -> list[tuple[str, int | None]]:
    """``"flows[2].rate"`` -> ``[("flows", 2), ("rate", None)]``; ValueError when malformed."""
    parts = []
    for seg in key.split("."):
        m = _SEGMENT.fullmatch(seg)
        if m is None:
            raise ValueError(seg)
        parts.append((m.group(1), None if m.group(2) is None else int(m.group(2))))
    return parts


def override_table(
    table: Mapping[str, Any], overrides: Mapping[str, Any], source: str
) -> dict[str, Any]:
    """A deep copy of the scenario table ``table`` with each dotted key of ``overrides`` set.

    Missing tables on the way are created (``control.theta_max`` may be absent from the
    file); an index past the end of an array, or a path through a value that is not a
    table, is a :class:`ScenarioError` naming ``source``, the key and the value.
    """
    out = copy.deepcopy(dict(table))
    for key, value in overrides.items():
        try:
            path = split_key(key)
        except ValueError:
            raise ScenarioError(
                source, key, value, "a dotted scenario key such as control.gain or flows[1].rate"
            ) from None
        node: Any = out
        for depth, (name, index) in enumerate(path):
            last = depth == len(path) - 1
            where = ".".join(f"{n}" if i is None else f"{n}[{i}]" for n, i in path[: depth + 1])
            if not isinstance(node, dict):
                raise ScenarioError(source, key, value, f"{where} is not inside a table")
            if index is None:
                if last:
                    node[name] = copy.deepcopy(value)
                else:
                    node = node.setdefault(name, {})
                continue
            items = node.get(name)
            if not isinstance(items, list) or not 1 <= index <= len(items):
                have = len(items) if isinstance(items, list) else 0
                raise ScenarioError(
                    source, key, value, f"{name} has {have} entries; the index is 1-based"
                )
            if last:
                items[index - 1] = copy.deepcopy(value)
            else:
                node = items[index - 1]
    return out


def apply_overrides(
    table: Mapping[str, Any], overrides: Mapping[str, Any], source: str
) -> tuple[Scenario, dict[str, Any]]:
    """The validated scenario of ``table`` with ``overrides``, and its TOML table.

    ``source`` names the origin in every error (e.g. ``sweep.toml, point 3``). A
    ``[vehicles]`` table is validated too (as ``swarmsim run`` does for any model).
    """
    new = override_table(table, overrides, source)
    scenario = parse_scenario(new, source)
    if scenario.vehicles:
        from swarmsim.vehicles import VehicleConfig

        VehicleConfig.from_table(scenario.vehicles, source=source, factory=scenario.factory)
    return scenario, new
