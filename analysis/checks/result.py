"""Result objects of the proposition checks: a verdict with its evidence, never a bare bool."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

__all__ = ["HOLDS", "NOT_APPLICABLE", "VERDICTS", "VIOLATED", "CheckReport", "CheckResult"]

HOLDS = "holds"
VIOLATED = "violated"
#: A check whose hypotheses the design does not meet; it is never counted as passed.
NOT_APPLICABLE = "not applicable"
VERDICTS = (HOLDS, VIOLATED, NOT_APPLICABLE)


def _plain(obj: Any) -> Any:
    """JSON-ready copy of ``obj`` (numpy scalars and arrays to Python)."""
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, float) and not np.isfinite(obj):
        return None if np.isnan(obj) else ("inf" if obj > 0 else "-inf")
    return obj


@dataclass(frozen=True, eq=False)
class CheckResult:
    """One check of one proposition.

    Attributes
    ----------
    name:
        Short id, e.g. ``"prop7.random"``.
    proposition:
        What it checks, as the paper names it, e.g. ``"Prop. 7 (30)"``.
    verdict:
        ``holds``, ``violated`` or ``not applicable``.
    margin:
        How far inside the bound the worst case is (>= 0 holds); None when not applicable.
        Its unit is given by ``margin_unit``.
    reason:
        One line saying what was checked, or why the check does not apply.
    certificate:
        The numbers behind the verdict (eigenvalues, worst values, sample sizes, ...).
    violating_state:
        When violated, the state (or input) where the bound fails, with labels.
    details:
        Optional per-item table (per route, per PP, per state).
    """

    name: str
    proposition: str
    verdict: str
    reason: str
    margin: float | None = None
    margin_unit: str = ""
    certificate: dict[str, Any] = field(default_factory=dict)
    violating_state: dict[str, Any] | None = None
    details: pd.DataFrame | None = None

    def __post_init__(self) -> None:
        if self.verdict not in VERDICTS:
            raise ValueError(f"verdict = {self.verdict!r}: allowed are {', '.join(VERDICTS)}")

    @property
    def holds(self) -> bool:
        return self.verdict == HOLDS

    @property
    def violated(self) -> bool:
        return self.verdict == VIOLATED

    @property
    def applicable(self) -> bool:
        return self.verdict != NOT_APPLICABLE

    def to_dict(self) -> dict[str, Any]:
        return _plain(
            {
                "name": self.name,
                "proposition": self.proposition,
                "verdict": self.verdict,
                "margin": self.margin,
                "margin_unit": self.margin_unit,
                "reason": self.reason,
                "certificate": self.certificate,
                "violating_state": self.violating_state,
            }
        )

    def to_pandas(self) -> pd.DataFrame:
        """The per-item details when there are any, else a one-row summary."""
        if self.details is not None:
            return self.details.copy()
        return pd.DataFrame([{k: v for k, v in self.to_dict().items() if k != "certificate"}])

    def line(self) -> str:
        """One human-readable line."""
        m = (
            ""
            if self.margin is None
            else f"  margin {self.margin:+.4g} {self.margin_unit}".rstrip()
        )
        return (
            f"[{self.verdict:^14}] {self.proposition:<28} {self.name:<22}{m}\n{'':17}{self.reason}"
        )


@dataclass(frozen=True, eq=False)
class CheckReport:
    """All checks of one scenario."""

    scenario: str
    results: tuple[CheckResult, ...]
    design: dict[str, Any] = field(default_factory=dict)

    def __getitem__(self, name: str) -> CheckResult:
        for r in self.results:
            if r.name == name:
                return r
        raise KeyError(f"no check named {name!r}; checks are {[r.name for r in self.results]}")

    @property
    def violated(self) -> list[CheckResult]:
        return [r for r in self.results if r.violated]

    @property
    def exit_status(self) -> int:
        """0 when every check that applies holds, 1 when any is violated."""
        return 1 if self.violated else 0

    @property
    def verdict(self) -> str:
        if self.violated:
            return VIOLATED
        return HOLDS if any(r.holds for r in self.results) else NOT_APPLICABLE

    def to_pandas(self) -> pd.DataFrame:
        return pd.DataFrame(
            [
                {
                    "name": r.name,
                    "proposition": r.proposition,
                    "verdict": r.verdict,
                    "margin": r.margin,
                    "margin_unit": r.margin_unit,
                    "reason": r.reason,
                }
                for r in self.results
            ]
        )

    def to_dict(self) -> dict[str, Any]:
        return _plain(
            {
                "scenario": self.scenario,
                "verdict": self.verdict,
                "exit_status": self.exit_status,
                "design": self.design,
                "checks": [r.to_dict() for r in self.results],
            }
        )

    def counts(self) -> dict[str, int]:
        """How many checks hold, are violated, do not apply."""
        return {v: sum(r.verdict == v for r in self.results) for v in VERDICTS}

    def text(self) -> str:
        c = self.counts()
        lines = [
            f"scenario {self.scenario}: {self.verdict} ({c[HOLDS]} hold, {c[VIOLATED]} violated, "
            f"{c[NOT_APPLICABLE]} not applicable: never counted as passed)"
        ]
        lines += [r.line() for r in self.results]
        for r in self.violated:
            if r.violating_state:
                lines.append(f"violating state for {r.name}: {_short(r.violating_state)}")
        return "\n".join(lines)


def _short(state: dict[str, Any]) -> str:
    parts = []
    for k, v in _plain(state).items():
        if isinstance(v, list) and len(v) > 12:
            v = [*v[:12], "..."]
        if isinstance(v, list):
            v = "[" + ", ".join(f"{x:.4g}" if isinstance(x, float) else str(x) for x in v) + "]"
        elif isinstance(v, float):
            v = f"{v:.6g}"
        parts.append(f"{k}={v}")
    return "; ".join(parts)
