"""Result objects of the proposition checks: a verdict with its evidence, never a bare bool."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

__all__ = [
    "EXTRA",
    "HOLDS",
    "KINDS",
    "NOT_APPLICABLE",
    "PROPOSITION",
    "SELF_CHECK",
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

#: A check of one of the paper's propositions on this design: it can fail on a legitimate design.
PROPOSITION = "proposition"
#: An implementation self-check: the code against the paper's formulas (the KYP test at its own
#: gamma_m, Prop. 8's certificate at its optimum, OSP at the controller's own dead zone, the
#: actuator and the simulator against the model). On a correct implementation it cannot fail,
#: so it is never counted among the propositions that hold; a failure is a defect of swarmsim.
SELF_CHECK = "self-check"
#: An extra robustness check beyond the propositions (sets the exit status only when strict).
EXTRA = "extra"
KINDS = (PROPOSITION, SELF_CHECK, EXTRA)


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
    kind:
        ``proposition`` (a check of one of the paper's propositions; its verdict sets the exit
        status), ``self-check`` (an implementation self-check that cannot fail on a correct
        implementation; a failure sets the exit status too, as the verdict cannot be trusted
        then) or ``extra`` (a robustness check beyond the propositions, e.g. Prop. 9's storage
        function on the true plant when the nominal delay differs from the true one, which sets
        the exit status only in strict mode).
    margin_tol:
        A margin within ``margin_tol`` of 0 is 0 to rounding (reported so, not as a sign).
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
    kind: str = PROPOSITION
    margin_tol: float = 0.0

    @property
    def extra(self) -> bool:
        """True for an extra robustness check (not a proposition of the paper)."""
        return self.kind == EXTRA

    @property
    def self_check(self) -> bool:
        """True for an implementation self-check."""
        return self.kind == SELF_CHECK

    @property
    def margin_is_zero(self) -> bool:
        """True when the margin is 0 to rounding (``|margin| <= margin_tol``)."""
        return self.margin is not None and abs(self.margin) <= self.margin_tol

    def __post_init__(self) -> None:
        if self.verdict not in VERDICTS:
            raise ValueError(f"verdict = {self.verdict!r}: allowed are {', '.join(VERDICTS)}")
        if self.kind not in KINDS:
            raise ValueError(f"kind = {self.kind!r}: allowed are {', '.join(KINDS)}")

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
                "margin_zero_to_rounding": self.margin_is_zero,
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
        if self.margin is None:
            m = ""
        elif self.margin == 0:
            m = f"  margin 0 {self.margin_unit}".rstrip()
        elif self.margin_is_zero:
            m = f"  margin 0 to rounding ({self.margin:.1g}) {self.margin_unit}".rstrip()
        else:
            m = f"  margin {self.margin:+.4g} {self.margin_unit}".rstrip()
        return (
            f"[{self.verdict:^14}] {self.proposition:<28} {self.name:<22}{m}\n{'':17}{self.reason}"
        )


#: Drift checks whose holding certifies stability (Props. 6/7 without delay, 9 with compensators).
STABILITY_PREFIXES = ("prop6.", "prop7.", "prop9.")

_SECTIONS = {
    PROPOSITION: "Proposition checks (the paper's Props. 5-9 on this design; they set the exit "
    "status)",
    SELF_CHECK: "Implementation self-checks (swarmsim against the paper's formulas; they cannot "
    "fail on a correct implementation, so they are not counted among the propositions; one "
    "that fails makes the check fail)",
}


@dataclass(frozen=True, eq=False)
class CheckReport:
    """All checks of one scenario.

    Exit status: 1 when a proposition check is violated or an implementation self-check fails
    (then the verdict cannot be trusted), else 0. Extra robustness checks
    (``CheckResult.extra``) are reported beside them and count towards the exit status only
    when ``strict`` is set. ``alpha`` is the family-wise false-alarm rate of the report's
    sampled checks (Bonferroni: their shares add up to it).
    """

    scenario: str
    results: tuple[CheckResult, ...]
    design: dict[str, Any] = field(default_factory=dict)
    strict: bool = False
    alpha: float | None = None

    def __getitem__(self, name: str) -> CheckResult:
        for r in self.results:
            if r.name == name:
                return r
        raise KeyError(f"no check named {name!r}; checks are {[r.name for r in self.results]}")

    def _of(self, kind: str) -> list[CheckResult]:
        return [r for r in self.results if r.kind == kind]

    @property
    def propositions(self) -> list[CheckResult]:
        """The checks of the paper's propositions."""
        return self._of(PROPOSITION)

    @property
    def self_checks(self) -> list[CheckResult]:
        """The implementation self-checks (never counted among the propositions)."""
        return self._of(SELF_CHECK)

    @property
    def extras(self) -> list[CheckResult]:
        """The extra robustness checks (not propositions of the paper)."""
        return self._of(EXTRA)

    @property
    def violated(self) -> list[CheckResult]:
        """The violated checks that set the exit status: propositions, self-checks and, in
        strict mode, extra checks."""
        return [r for r in self.results if r.violated and (self.strict or not r.extra)]

    @property
    def exit_status(self) -> int:
        """1 when a proposition check is violated, a self-check fails, or (strict mode) an extra
        check is violated; else 0."""
        return 1 if self.violated else 0

    @property
    def ok(self) -> bool:
        """True when no applicable check is violated (``exit_status`` 0; in strict mode the
        extra robustness checks count too). Not a certificate: see :attr:`certified_by`."""
        return self.exit_status == 0

    @property
    def verdict(self) -> str:
        """Verdict of the proposition checks (not of the self-checks or the extra ones)."""
        return _verdict_of(self.propositions)

    @property
    def self_check_verdict(self) -> str:
        """Verdict of the implementation self-checks."""
        return _verdict_of(self.self_checks)

    @property
    def extra_verdict(self) -> str:
        """Verdict of the extra robustness checks (``not applicable`` when there are none)."""
        return _verdict_of(self.extras)

    @property
    def on_boundary(self) -> bool:
        """True when the design meets (47) with margin 0 to rounding (e.g. ``delta = "min"``)."""
        return any(
            r.name == "network" and r.holds and r.margin_is_zero for r in self.propositions
        )

    @property
    def certified_by(self) -> list[str]:
        """The stability propositions (6, 7, 9) whose drift checks apply and all hold; empty
        when a proposition is violated or a self-check fails, or when none certifies."""
        if self.verdict == VIOLATED or self.self_check_verdict == VIOLATED:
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
                "headline": self.headline(),
                "verdict": self.verdict,
                "self_check_verdict": self.self_check_verdict,
                "extra_verdict": self.extra_verdict,
                "certified_by": self.certified_by,
                "on_boundary": self.on_boundary,
                "strict": self.strict,
                "exit_status": self.exit_status,
                "alpha": self.alpha,
                "design": self.design,
                "propositions": [r.to_dict() for r in self.propositions],
                "self_checks": [r.to_dict() for r in self.self_checks],
                "extra_checks": [r.to_dict() for r in self.extras],
            }
        )

    def counts(self, extra: bool = False, kind: str | None = None) -> dict[str, int]:
        """How many checks of ``kind`` (default: propositions; ``extra=True``: extra checks)
        hold, are violated, do not apply."""
        rs = self._of(kind or (EXTRA if extra else PROPOSITION))
        return {v: sum(r.verdict == v for r in rs) for v in VERDICTS}

    def headline(self) -> str:
        """The report's first lines: the verdicts, why, and the exit status really returned."""
        c = self.counts()
        lines = [
            f"scenario {self.scenario}: propositions: {self.verdict} ({c[HOLDS]} hold, "
            f"{c[VIOLATED]} violated, {c[NOT_APPLICABLE]} not applicable: never counted as "
            "passed)"
        ]
        if self.self_checks:
            s = self.counts(kind=SELF_CHECK)
            lines.append(
                f"implementation self-checks: {s[HOLDS]} pass, {s[VIOLATED]} fail"
                + (f", {s[NOT_APPLICABLE]} not applicable" if s[NOT_APPLICABLE] else "")
                + " (not counted among the propositions)"
            )
        why = []
        if self.verdict == VIOLATED:
            names = ", ".join(r.name for r in self.propositions if r.violated)
            why.append(f"the design does not meet a proposition ({names})")
        bad_self = [r.name for r in self.self_checks if r.violated]
        if bad_self:
            why.append(
                f"implementation self-check failed ({', '.join(bad_self)}): swarmsim disagrees "
                "with the paper's formulas, so its verdict cannot be trusted"
            )
        bad_extra = [r.name for r in self.extras if r.violated]
        if bad_extra and self.strict:
            why.append(f"strict mode: extra robustness check violated ({', '.join(bad_extra)})")
        if not why:
            if self.certified_by:
                why.append(f"stability certified by {', '.join(self.certified_by)}")
            else:
                why.append(
                    "no applicable proposition is violated, but no stability proposition "
                    "(6, 7, 9) applies: the design is not certified"
                )
            if bad_extra:
                why.append(
                    f"extra robustness check violated ({', '.join(bad_extra)}), which does not "
                    "change the exit status without --strict"
                )
        if self.on_boundary and self.verdict != VIOLATED:
            why.append("the design is on the boundary of (47) (margin 0 to rounding)")
        lines.append(f"{'; '.join(why)}: exit status {self.exit_status}")
        return "\n".join(lines)

    def text(self) -> str:
        lines = [self.headline()]
        for kind in (PROPOSITION, SELF_CHECK):
            rs = self._of(kind)
            if rs:
                lines += ["", f"{_SECTIONS[kind]}:", *(r.line() for r in rs)]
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
        if self.alpha is not None:
            lines += [
                "",
                f"Sampled checks: family-wise false-alarm rate <= {self.alpha:.2g} (Bonferroni "
                "over the sampled checks and their points; exact binomial tests and Bernstein "
                "bounds, see docs/checks.md)",
            ]
        for r in self.results:
            if r.violated and r.violating_state:
                tag = {EXTRA: " [extra]", SELF_CHECK: " [self-check]"}.get(r.kind, "")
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
