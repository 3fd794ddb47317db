"""Dotted-key overrides of a raw scenario table (:meth:`Scenario.with_overrides`).

A key names a place in the TOML table the way error messages do: ``control.gain``,
``transport.delay``, ``vehicles.fleet``, with 1-based list indices such as ``flows[2].rate``
or ``factory.input_levels[3]``. Setting a key writes the value there, creating missing
tables on the way (as adding the line to the file would); the value ``None`` removes the key
(TOML has no null). The result is a new raw table that the loader validates from scratch, so
an override is checked exactly as the same line in a file would be.
"""

from __future__ import annotations

import copy
import re
from collections.abc import Mapping
from typing import Any

from swarmsim.errors import ScenarioError

__all__ = ["apply_overrides", "plain_value"]

_PART = re.compile(r"([A-Za-z_][A-Za-z0-9_-]*)((?:\[\d+\])*)")
_INDEX = re.compile(r"\[(\d+)\]")


def plain_value(value: Any) -> Any:
    """``value`` as TOML would give it: NumPy scalars and arrays become Python numbers and
    lists, tuples become lists (a sweep's ``np.linspace`` values are then accepted as the
    file's numbers would be; an integer stays an integer)."""
    if hasattr(value, "tolist") and type(value).__module__ == "numpy":
        return value.tolist()  # numpy scalar -> int/float/bool, array -> nested lists
    if isinstance(value, tuple | list):
        return [plain_value(v) for v in value]
    if isinstance(value, Mapping):
        return {str(k): plain_value(v) for k, v in value.items()}
    return value


def _steps(source: str, key: str, value: Any) -> list[str | int]:
    """``"flows[2].rate"`` -> ``["flows", 1, "rate"]`` (0-based indices)."""
    if not isinstance(key, str) or not key:
        raise ScenarioError(source, str(key), value, "an override key is a dotted key string")
    steps: list[str | int] = []
    for part in key.split("."):
        m = _PART.fullmatch(part)
        if m is None:
            raise ScenarioError(
                source,
                key,
                value,
                "a dotted key such as control.gain or flows[1].rate (1-based list indices)",
            )
        steps.append(m.group(1))
        for index in _INDEX.findall(m.group(2)):
            if int(index) < 1:
                raise ScenarioError(source, key, value, "list indices start at 1")
            steps.append(int(index) - 1)
    return steps


def _where(steps: list[str | int]) -> str:
    out = ""
    for s in steps:
        out += f"[{s + 1}]" if isinstance(s, int) else (f".{s}" if out else s)
    return out


def apply_overrides(
    table: Mapping[str, Any], overrides: Mapping[str, Any], source: str
) -> dict[str, Any]:
    """A deep copy of the raw ``table`` with each dotted key of ``overrides`` set (``None``
    deletes it). Raises :class:`ScenarioError` naming ``source`` and the key when a key
    cannot name a place in the table (it runs through a value that is not a table or list, or
    indexes past the end of a list). Whether the value is allowed is the loader's business."""
    if not isinstance(overrides, Mapping):
        raise ScenarioError(
            source,
            "<overrides>",
            overrides,
            'a mapping of dotted keys to values, e.g. {"control.gain": 0.5}',
        )
    out = copy.deepcopy(dict(table))
    for key, raw_value in overrides.items():
        value = plain_value(raw_value)
        steps = _steps(source, key, raw_value)
        node: Any = out
        for depth, step in enumerate(steps):
            last = depth == len(steps) - 1
            if isinstance(step, int):
                if not isinstance(node, list):
                    raise ScenarioError(
                        source, key, raw_value, f"{_where(steps[:depth])} is not a list"
                    )
                if step >= len(node):
                    raise ScenarioError(
                        source,
                        key,
                        raw_value,
                        f"{_where(steps[:depth])} has {len(node)} entr{'y' if len(node) == 1 else 'ies'}"
                        + (f" (indices 1..{len(node)})" if node else ""),
                    )
            elif not isinstance(node, dict):
                raise ScenarioError(
                    source, key, raw_value, f"{_where(steps[:depth])} is not a table"
                )
            if last:
                if value is None:
                    if isinstance(step, int):
                        del node[step]
                    else:
                        node.pop(step, None)
                else:
                    node[step] = value
            else:
                if isinstance(step, str) and step not in node:
                    if value is None:
                        break  # removing a key below a missing table: nothing to remove
                    node[step] = {}  # a new table, as writing [name] into the file would
                node = node[step]
    return out
