"""Result objects of the proposition checks: a verdict with its evidence, never a bare bool."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

__all__ = [
    "HOLDS",
    "NOT_APPLICABLE",
    "STABILITY_PREFIXES",
    "VERDICTS",
    "VIOLATED",
    "CheckReport",
    "CheckResult",
]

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
    extra:
        False for a check of one of the paper's propositions (its verdict sets the exit status);
        True for an extra robustness check beyond the propositions (e.g. Prop. 9's storage
        function on the true plant when the nominal delay differs from the true one), which
        sets the exit status only in strict mode.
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
    extra: bool = False

    @property
    def kind(self) -> str:
        """``"proposition"`` or ``"extra"`` (a robustness check that is not a proposition)."""
        return "extra" if self.extra else "proposition"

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
                "kind": self.kind,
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


#: Drift checks whose holding certifies stability (Props. 6/7 without delay, 9 with compensators).
STABILITY_PREFIXES = ("prop6.", "prop7.", "prop9.")


@dataclass(frozen=True, eq=False)
class CheckReport:
    """All checks of one scenario.

    The proposition checks decide the exit status: 0 when every one that applies holds, 1 when
    any is violated. Extra robustness checks (``CheckResult.extra``) are reported beside them and
    count towards the exit status only when ``strict`` is set.
    """

    scenario: str
    results: tuple[CheckResult, ...]
    design: dict[str, Any] = field(default_factory=dict)
    strict: bool = False

    def __getitem__(self, name: str) -> CheckResult:
        for r in self.results:
            if r.name == name:
                return r
        raise KeyError(f"no check named {name!r}; checks are {[r.name for r in self.results]}")

    @property
    def propositions(self) -> list[CheckResult]:
        """The checks of the paper's propositions."""
        return [r for r in self.results if not r.extra]

    @property
    def extras(self) -> list[CheckResult]:
        """The extra robustness checks (not propositions of the paper)."""
        return [r for r in self.results if r.extra]

    @property
    def violated(self) -> list[CheckResult]:
        """Violated proposition checks (and, in strict mode, violated extra checks)."""
        return [r for r in self.results if r.violated and (self.strict or not r.extra)]

    @property
    def exit_status(self) -> int:
        """0 when every proposition check that applies holds, 1 when any is violated (strict
        mode: or an extra robustness check is violated)."""
        return 1 if self.violated else 0

    @property
    def verdict(self) -> str:
        """Verdict of the proposition checks (not of the extra ones)."""
        return _verdict_of(self.propositions)

    @property
    def extra_verdict(self) -> str:
        """Verdict of the extra robustness checks (``not applicable`` when there are none)."""
        return _verdict_of(self.extras)

    @property
    def certified_by(self) -> list[str]:
        """The stability propositions (6, 7, 9) whose drift checks apply and all hold; empty
        when no proposition check is violated but none certifies stability either."""
        if self.verdict == VIOLATED:
            return []
        out = {}
        for r in self.propositions:
            if r.name.startswith(STABILITY_PREFIXES) and r.holds:
                out[r.proposition] = True
        return list(out)

    def to_pandas(self) -> pd.DataFrame:
        return pd.DataFrame(
            [
                {
                    "name": r.name,
                    "kind": r.kind,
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
                "extra_verdict": self.extra_verdict,
                "certified_by": self.certified_by,
                "strict": self.strict,
                "exit_status": self.exit_status,
                "design": self.design,
                "checks": [r.to_dict() for r in self.results],
            }
        )

    def counts(self, extra: bool = False) -> dict[str, int]:
        """How many proposition checks (``extra``: extra checks) hold, are violated, do not apply."""
        rs = self.extras if extra else self.propositions
        return {v: sum(r.verdict == v for r in rs) for v in VERDICTS}

    def _headline(self) -> str:
        c = self.counts()
        head = (
            f"scenario {self.scenario}: propositions: {self.verdict} ({c[HOLDS]} hold, "
            f"{c[VIOLATED]} violated, {c[NOT_APPLICABLE]} not applicable: never counted as passed)"
        )
        if self.verdict == VIOLATED:
            tail = "the design does not meet a proposition: exit status 1"
        elif self.certified_by:
            tail = f"stability certified by {', '.join(self.certified_by)}: exit status 0"
        else:
            tail = (
                "no applicable proposition is violated, but no stability proposition (6, 7, 9) "
                "applies: the design is not certified (exit status 0)"
            )
        return f"{head}\n{tail}"

    def text(self) -> str:
        lines = [
            self._headline(),
            "",
            "Proposition checks (the paper's Props. 4-9; they set the exit status):",
        ]
        lines += [r.line() for r in self.propositions]
        if self.extras:
            c = self.counts(extra=True)
            rule = (
                "strict mode: they set the exit status too"
                if self.strict
                else "they do not change the exit status unless --strict is given"
            )
            lines += [
                "",
                f"Extra robustness checks (not propositions of the paper; {rule}): "
                f"{self.extra_verdict} ({c[HOLDS]} hold, {c[VIOLATED]} violated)",
            ]
            lines += [r.line() for r in self.extras]
        for r in self.results:
            if r.violated and r.violating_state:
                tag = " [extra]" if r.extra else ""
                lines.append(f"violating state for {r.name}{tag}: {_short(r.violating_state)}")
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


def _verdict_of(results) -> str:
    """``violated`` if any result is, else ``holds`` if any holds, else ``not applicable``."""
    if any(r.violated for r in results):
        return VIOLATED
    return HOLDS if any(r.holds for r in results) else NOT_APPLICABLE
