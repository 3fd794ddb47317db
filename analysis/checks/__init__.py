"""Proposition checks: each returns a :class:`CheckResult` (verdict, margin, certificate or
violating state, ``to_pandas()``), and :func:`run_checks` bundles them into a
:class:`CheckReport` whose ``exit_status`` is what ``swarmsim check`` returns."""

from swarmsim.analysis.checks.design_checks import (
    local_check,
    network_check,
    osp_check,
    prop8_check,
)
from swarmsim.analysis.checks.drift_checks import applicability, drift_checks
from swarmsim.analysis.checks.montecarlo import montecarlo_check
from swarmsim.analysis.checks.result import (
    HOLDS,
    NOT_APPLICABLE,
    VIOLATED,
    CheckReport,
    CheckResult,
)
from swarmsim.analysis.checks.suite import run_checks

__all__ = [
    "HOLDS",
    "NOT_APPLICABLE",
    "VIOLATED",
    "CheckReport",
    "CheckResult",
    "applicability",
    "drift_checks",
    "local_check",
    "montecarlo_check",
    "network_check",
    "osp_check",
    "prop8_check",
    "run_checks",
]
