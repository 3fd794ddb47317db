"""Exceptions raised by swarmsim.

Every exception subclasses a builtin (ValueError) so callers can catch either the
specific swarmsim error or the builtin one.
"""

from __future__ import annotations

from typing import Any

__all__ = ["DesignError", "FactoryError", "ScenarioError", "SwarmsimError"]


class SwarmsimError(Exception):
    """Base class of all swarmsim errors."""


class FactoryError(SwarmsimError, ValueError):
    """An invalid factory: a self-loop, a PP on no route, a gain outside (0, 1), ..."""


class DesignError(SwarmsimError, ValueError):
    """A controller design that cannot be built (e.g. delay of a PP below 1 for Procedure 2)."""


class ScenarioError(SwarmsimError, ValueError):
    """A scenario file with a bad key or value.

    The message always names the file, the key (dotted path, e.g. ``control.gain``),
    the offending value and what is allowed.
    """

    def __init__(self, source: str, key: str, value: Any, allowed: str) -> None:
        self.source = source
        self.key = key
        self.value = value
        self.allowed = allowed
        super().__init__(f"{source}: {key} = {_shown(value)}: {allowed}")

    def __reduce__(self):
        # picklable with its fields (e.g. raised in a worker or recorder process)
        return (type(self), (self.source, self.key, self.value, self.allowed))


#: Longest rendering of a bad value in a message (a value of a million entries would make
#: a one-line error megabytes long).
SHOWN_CHARS = 120


def _shown(value: Any) -> str:
    text = repr(value)
    if len(text) <= SHOWN_CHARS:
        return text
    return f"{text[: SHOWN_CHARS - 20]}... ({len(text):,} characters)"
