"""Typed checks of scenario values that raise :class:`~swarmsim.errors.ScenarioError`.

Each check takes the dotted key (``control.gain``, ``flows[2].pp``) and the value, and
raises an error naming the source file, the key, the value and what is allowed. Booleans
are never accepted as numbers (TOML ``true`` is a Python ``bool``, a subclass of ``int``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any, NoReturn

from swarmsim.errors import ScenarioError

__all__ = ["MISSING", "Checker"]


class _Missing:
    """Stands for the value of a required key that is absent (shown as ``<missing>``)."""

    def __repr__(self) -> str:
        return "<missing>"


MISSING: Any = _Missing()
"""The value shown for a required key that is absent."""


class Checker:
    """Typed accessors that raise :class:`ScenarioError` naming ``source`` and the key."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, key: str, value: Any, allowed: str) -> NoReturn:
        raise ScenarioError(self.source, key, value, allowed)

    def check_keys(
        self,
        prefix: str,
        table: Mapping[str, Any],
        allowed: tuple[str, ...],
        required: tuple[str, ...] = (),
    ) -> None:
        where = f"[{prefix}]" if prefix else "the top level"
        for key, value in table.items():
            if key not in allowed:
                self.fail(
                    _join(prefix, key),
                    value,
                    f"unknown key; allowed in {where} are {', '.join(allowed)}",
                )
        for key in required:
            if key not in table:
                self.fail(_join(prefix, key), MISSING, f"required key in {where}")

    def table(self, key: str, value: Any) -> dict[str, Any]:
        if not isinstance(value, dict):
            self.fail(key, value, f"a table [{key}]")
        return value

    def array_of_tables(self, key: str, value: Any) -> list[dict[str, Any]]:
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            self.fail(key, value, f"an array of tables [[{key}]]")
        return value

    def string(self, key: str, value: Any) -> str:
        if not isinstance(value, str):
            self.fail(key, value, "a string")
        return value

    def choice(self, key: str, value: Any, choices: tuple[str, ...]) -> str:
        if not isinstance(value, str) or value not in choices:
            self.fail(key, value, "one of " + ", ".join(repr(c) for c in choices))
        return value

    def integer(
        self, key: str, value: Any, minimum: int | None = None, maximum: int | None = None
    ) -> int:
        ok = isinstance(value, int) and not isinstance(value, bool)
        if ok and minimum is not None and value < minimum:
            ok = False
        if ok and maximum is not None and value > maximum:
            ok = False
        if not ok:
            self.fail(key, value, "an integer" + _range_text(minimum, maximum))
        return int(value)

    def number(
        self,
        key: str,
        value: Any,
        *,
        low: float | None = None,
        high: float | None = None,
        open_low: bool = False,
        open_high: bool = False,
        what: str = "",
    ) -> float:
        ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
        if ok and low is not None and (value < low or (open_low and value == low)):
            ok = False
        if ok and high is not None and (value > high or (open_high and value == high)):
            ok = False
        if not ok:
            self.fail(
                key,
                value,
                "a finite number" + _interval_text(low, high, open_low, open_high) + what,
            )
        return float(value)

    def per_item(
        self, key: str, value: Any, count: int, noun: str, check: Callable[[str, Any], Any]
    ) -> Any:
        """A scalar checked by ``check``, or a list of ``count`` entries (one per ``noun``)
        each checked by ``check``; returns the scalar or a tuple."""
        if isinstance(value, list):
            if len(value) != count:
                self.fail(
                    key, value, f"a list of {count} values, one per {noun} (got {len(value)})"
                )
            return tuple(check(f"{key}[{k}]", v) for k, v in enumerate(value, start=1))
        return check(key, value)


def _join(prefix: str, key: str) -> str:
    return f"{prefix}.{key}" if prefix else key


def _range_text(minimum: int | None, maximum: int | None) -> str:
    if minimum is not None and maximum is not None:
        return f" in {minimum}..{maximum}"
    if minimum is not None:
        return f" >= {minimum}"
    if maximum is not None:
        return f" <= {maximum}"
    return ""


def _interval_text(low: float | None, high: float | None, open_low: bool, open_high: bool) -> str:
    if low is not None and high is not None:
        return f" in {'(' if open_low else '['}{low:g}, {high:g}{')' if open_high else ']'}"
    if low is not None:
        return f" {'>' if open_low else '>='} {low:g}"
    if high is not None:
        return f" {'<' if open_high else '<='} {high:g}"
    return ""
