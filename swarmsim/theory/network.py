"""The network condition of Proposition 5 / eq. (47) as a matrix inequality.

With local indices ``gamma^i`` and route OSP indices ``delta_e``, the interconnection is
stable in the sense of Prop. 5 when ``diag(delta) - B^T Gamma B >= 0`` with
``Gamma = diag(gamma^i I_2)``. On a cycle ``B^T Gamma B`` is diagonal and the condition
reduces to ``delta_e >= gamma^s + gamma^d`` (``2 gamma_m`` with equal gains); on graphs
whose routes share buffers it does not, and must be solved as a matrix inequality.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # scipy is imported where the condition is evaluated
    import scipy.sparse as sp

__all__ = ["NetworkCondition", "network_condition", "network_matrix"]

#: Above this many routes the extreme eigenvalues are found with ARPACK (eigsh).
DENSE_LIMIT = 1500
#: Number of extreme eigenvalues ARPACK is asked for; the extreme one of them is used.
SPARSE_K = 3
#: A margin above -MARGIN_TOL counts as holding (rounding of the eigen-solver).
MARGIN_TOL = 1e-9


def network_matrix(B: sp.spmatrix, gamma: np.ndarray) -> sp.csr_matrix:
    """``B^T diag(gamma^i I_2) B`` (``M x M``, sparse) for per-PP ``gamma`` (length N)."""
    import scipy.sparse as sp

    g2 = np.repeat(np.asarray(gamma, dtype=float), 2)
    return (B.T @ sp.diags(g2) @ B).tocsr()


def _extreme_eig(mat: sp.spmatrix, which: str) -> float:
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    m = mat.shape[0]
    if m <= DENSE_LIMIT:
        ev = np.linalg.eigvalsh(mat.toarray())
        return float(ev[-1] if which == "LA" else ev[0])
    diag = mat.diagonal()
    if (mat - sp.diags(diag)).count_nonzero() == 0:
        # No two routes share a buffer (cycle, line), or diag(delta) - B^T Gamma B is the zero
        # matrix there at delta_min: the eigenvalues are the diagonal. ARPACK fails on the
        # zero matrix ("starting vector is zero"), so this is not only a shortcut.
        return float(diag.max() if which == "LA" else diag.min())
    # ARPACK with k = 1 settled on a wrong eigenvalue for about 1 in 6 random factories when
    # asked for the smallest one, which sits near 0 here (relative convergence test; seen:
    # margin 0.031 or 0.17 reported instead of 0). So the smallest eigenvalue is found as
    # c - lambda_max(c I - mat), with c a Gershgorin bound (c I - mat is PSD and its top
    # eigenvalue is far from 0), from a block of SPARSE_K eigenvalues, with a fixed start
    # vector so that the result is reproducible.
    k = min(SPARSE_K, m - 1)
    ncv = min(m, max(4 * k + 1, 40))
    v0 = np.random.default_rng(0).uniform(0.5, 1.5, size=m)
    mat = mat.astype(float)
    shift = 0.0
    if which == "SA":
        shift = float(abs(mat).sum(axis=1).max())
        mat = sp.identity(m, format="csr") * shift - mat
    ev = spla.eigsh(mat, k=k, which="LA", ncv=ncv, v0=v0, return_eigenvectors=False, tol=1e-10)
    return float(ev.max()) if which == "LA" else shift - float(ev.max())


@dataclass(frozen=True)
class NetworkCondition:
    """Result of the network condition for one design.

    Attributes
    ----------
    delta_min:
        Smallest uniform route index ``delta`` admitted: ``lambda_max(B^T Gamma B)``.
    cyclic_formula:
        What the cyclic formula ``2 max(gamma)`` would give (equal to ``delta_min`` only
        when no two routes share a buffer).
    margin:
        ``lambda_min(diag(delta) - B^T Gamma B)`` at the design's ``delta`` (>= 0 holds).
    delta:
        The per-route ``delta`` checked.
    """

    delta_min: float
    cyclic_formula: float
    margin: float
    delta: np.ndarray

    @property
    def holds(self) -> bool:
        return self.margin >= -MARGIN_TOL

    def to_dict(self) -> dict:
        return {
            "delta_min": self.delta_min,
            "cyclic_formula": self.cyclic_formula,
            "margin": self.margin,
            "holds": self.holds,
        }


def network_condition(
    B: sp.spmatrix, gamma: np.ndarray, delta: np.ndarray | float | None = None
) -> NetworkCondition:
    """Evaluate (47) for incidence ``B``, per-PP ``gamma`` and per-route ``delta``.

    With ``delta=None`` the margin is evaluated at ``delta_min`` (and is 0 to rounding).
    """
    import scipy.sparse as sp

    mat = network_matrix(B, gamma)
    m = mat.shape[0]
    dmin = _extreme_eig(mat, "LA")
    d = (
        np.full(m, dmin)
        if delta is None
        else np.broadcast_to(np.asarray(delta, dtype=float), (m,)).copy()
    )
    # Uniform delta: lambda_min(delta I - M) = delta - lambda_max(M) exactly, which spares a
    # second eigen-solve (near 0 at delta_min, where iterative solvers struggle most).
    uniform = bool(np.all(d == d[0]))
    margin = float(d[0] - dmin) if uniform else _extreme_eig(sp.diags(d) - mat, "SA")
    return NetworkCondition(dmin, float(2 * np.max(gamma)), margin, d)
