"""Local dissipativity of one PP without transport delay (Procedure 1, Prop. 6).

With output ``y = x`` and storage ``V = 0.5 x^T x``, PP ``i`` is
``(0, gamma I, 0.5 I)`` dissipative iff ``gamma >= gamma_m = 1 / (2 (1 - h))``
(docs/theory.md, section 3: eigen-directions [1, 1] and [1, -1] of ``A^i``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

__all__ = ["LocalCertificate", "gamma_m_no_delay", "local_certificate"]

#: Tolerance on eigenvalues that must be <= 0 (negative semidefinite up to rounding).
EIG_TOL = 1e-9


def gamma_m_no_delay(h: float | np.ndarray) -> float | np.ndarray:
    """``gamma_m = 1 / (2 (1 - h))`` of Procedure 1 (dimensionless)."""
    h = np.asarray(h, dtype=float)
    out = 1.0 / (2.0 * (1.0 - h))
    return float(out) if out.ndim == 0 else out


@dataclass(frozen=True)
class LocalCertificate:
    """KYP certificate of ``(0, gamma I, 0.5 I)`` dissipativity of one PP without delay.

    ``max_eig_kyp`` is the largest eigenvalue of
    ``[[A^T A - I, A^T - I], [A - I, I - 2 gamma I]]``; dissipativity holds when it is <= 0.
    """

    h: float
    gamma: float
    gamma_m: float
    max_eig_kyp: float
    holds: bool

    def to_dict(self) -> dict:
        return asdict(self)


def local_certificate(h: float, gamma: float | None = None) -> LocalCertificate:
    """Certificate at ``gamma`` (default ``gamma_m``) for a PP with gain ``h``."""
    gm = gamma_m_no_delay(h)
    g = gm if gamma is None else float(gamma)
    a = np.array([[1 - h, h], [h, 1 - h]])
    eye = np.eye(2)
    kyp = np.block([[a.T @ a - eye, a.T - eye], [a - eye, eye - 2 * g * eye]])
    lam = float(np.linalg.eigvalsh(kyp).max())
    return LocalCertificate(float(h), g, float(gm), lam, lam <= EIG_TOL * max(1.0, g))
