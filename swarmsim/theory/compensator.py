"""The delay compensator of Proposition 8 (paper eqs. 36-45).

For a PP with production gain ``h`` whose inflows arrive ``d >= 1`` steps after
dispatch, the augmented state ``xbar = [x; z_d; ...; z_1]`` with ``z_k = u(t - k)``
evolves as ``xbar(t+1) = Abar xbar(t) + Bbar u(t)`` (39). The storage matrix ``Omega``
(40) and the output map ``Cbar`` (41) make the compensated PP ``(0, gamma I, 0.5 I)``
dissipative for ``gamma >= gamma_m`` of (44). The compensator output
``y = Cbar xbar`` uses only local data: ``x^i(t)`` and ``u^i(t-d) .. u^i(t-1)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

__all__ = [
    "B_I",
    "B_O",
    "CompensatorCertificate",
    "DelayCompensator",
    "add_lag",
    "compensator_output",
    "compensator_output_lanes",
    "gamma_m_delay",
    "weigh_levels",
]

B_I = np.array([[1.0, 0.0], [0.0, 0.0]])
"""Selects the input buffer: the delayed part of ``u`` (35)."""
B_O = np.eye(2) - B_I
"""Selects the output buffer: the instantaneous part of ``u`` (35)."""

#: Tolerances of the certificate (relative to the size of the matrices involved).
PSD_TOL = 1e-9
RESIDUAL_TOL = 1e-9
GAMMA_TOL = 1e-9


def weigh_levels(c, x_i, x_o):
    """``C_1 x(t)`` of (41-a) for one element: ``(c_II x_I + c_IO x_O, c_OI x_I + c_OO x_O)``
    with ``c = coef[0]`` (units of material). The first term of :func:`compensator_output`
    and :func:`compensator_output_lanes`, written once."""
    return c[0] * x_i + c[1] * x_o, c[2] * x_i + c[3] * x_o


def add_lag(c, y_i, y_o, u_i, u_o):
    """``y + C u(t - lag)`` for one element, ``c = coef[lag]``: each output plus its two
    weighted inputs, added left to right (the one order every path uses)."""
    return y_i + c[0] * u_i + c[1] * u_o, y_o + c[2] * u_i + c[3] * u_o


def compensator_output(coef, x_i, x_o, hist_i, hist_o, t: int, d: int):
    """The compensator's output ``(y_I, y_O) = C_1 x(t) + sum_{lag=1..d} C_{d-lag+2} u(t-lag)``
    (41-a), the one definition every simulator path uses.

    ``coef[lag] = (c_II, c_IO, c_OI, c_OO)`` weighs ``x(t)`` (lag 0) or ``u(t - lag)``:
    ``y_I += c_II u_I + c_IO u_O``, ``y_O += c_OI u_I + c_OO u_O``
    (:attr:`DelayCompensator.lag_coefficients`). ``hist_i``, ``hist_o`` are rings of the
    inputs ``u = [units sent toward I; -(units sent out of O)]``: ``u(s)`` is at position
    ``s % len(hist_i)``, the ring holds at least ``d`` steps, and steps before the run are 0.
    ``x_i``, ``x_o`` are the levels (units of material).

    Written with indexing and arithmetic only, so one function serves floats (the vehicle
    level, numba in the aggregate kernel) and arrays (the NumPy reference: ``coef`` entries
    of shape ``(N, 1)``, ``hist[s]`` of shape ``(N, R)``, vectorized over PPs and replicates).
    The sums run in a fixed order, so all paths agree to the last bit;
    :func:`compensator_output_lanes` is the same sums over a batch's replicates in compiled
    code.
    """
    y_i, y_o = weigh_levels(coef[0], x_i, x_o)
    size = len(hist_i)
    for lag in range(1, d + 1):
        slot = (t - lag) % size
        y_i, y_o = add_lag(coef[lag], y_i, y_o, hist_i[slot], hist_o[slot])
    return y_i, y_o


def compensator_output_lanes(coef, x_i, x_o, hist_i, hist_o, t: int, d: int, y_i, y_o) -> None:
    """:func:`compensator_output` of one PP for each of a batch's ``b`` replicates (lanes),
    written into ``y_i``, ``y_o`` (b,): the form the aggregate kernel compiles, lags outside
    and replicates inside, so that the loops over replicates vectorize.

    ``x_i``, ``x_o`` (b,) levels; ``hist_i``, ``hist_o`` (H, b): row ``s % H`` holds every
    replicate's ``u(s)``. Per element it performs the operations of
    :func:`compensator_output`, in its order (:func:`weigh_levels`, then :func:`add_lag` for
    lags 1..d), so the two agree to the last bit (tests/test_compensator_lanes.py); only the
    order in which elements are visited differs.
    """
    lanes = len(x_i)
    c = coef[0]
    for r in range(lanes):
        y_i[r], y_o[r] = weigh_levels(c, x_i[r], x_o[r])
    size = len(hist_i)
    for lag in range(1, d + 1):
        slot = (t - lag) % size
        c = coef[lag]
        u_i, u_o = hist_i[slot], hist_o[slot]
        for r in range(lanes):
            y_i[r], y_o[r] = add_lag(c, y_i[r], y_o[r], u_i[r], u_o[r])


def gamma_m_delay(h: float, d: int) -> float:
    """``gamma_m`` of eq. (44): ``(3 + sqrt(1 + ((1 - 2h)^d - 1)^2)) / 4``."""
    return (3.0 + np.sqrt(1.0 + ((1.0 - 2.0 * h) ** d - 1.0) ** 2)) / 4.0


@dataclass(frozen=True)
class CompensatorCertificate:
    """Numerical certificate of Proposition 8 for one PP.

    Attributes
    ----------
    min_eig_omega:
        Smallest eigenvalue of ``Omega`` (must be > 0: ``V`` is a valid storage function).
    max_eig_lyapunov:
        Largest eigenvalue of ``Abar^T Omega Abar - Omega`` (must be <= 0).
    gamma_from_eig:
        ``lambda_max(Bbar^T Omega Bbar) / 2``: the smallest ``gamma`` the KYP matrix admits.
    gamma_formula:
        ``gamma_m`` of (44); must equal ``gamma_from_eig``.
    residual:
        Largest absolute entry of ``Cbar(41) - Bbar^T Omega Abar`` (must be 0).
    """

    h: float
    d: int
    min_eig_omega: float
    max_eig_lyapunov: float
    gamma_from_eig: float
    gamma_formula: float
    residual: float

    @property
    def holds(self) -> bool:
        """True when every part of the certificate holds to its tolerance."""
        return (
            self.min_eig_omega > 0
            and self.max_eig_lyapunov <= PSD_TOL
            and abs(self.gamma_from_eig - self.gamma_formula) <= GAMMA_TOL
            and self.residual <= RESIDUAL_TOL
        )

    def to_dict(self) -> dict:
        return {
            "h": self.h,
            "d": self.d,
            "min_eig_omega": self.min_eig_omega,
            "max_eig_lyapunov": self.max_eig_lyapunov,
            "gamma_from_eig": self.gamma_from_eig,
            "gamma_formula": self.gamma_formula,
            "residual": self.residual,
            "holds": self.holds,
        }


@dataclass(frozen=True)
class DelayCompensator:
    """The compensator ``Xi`` of Proposition 8 for one PP (gain ``h``, nominal delay ``d``).

    ``d`` is in control steps and must be >= 1. Blocks are 2 x 2; block index 0 is the
    PP's own state ``x``, block ``k >= 1`` is ``z_{d+1-k}`` (so the last block is ``u(t-1)``).
    """

    h: float
    d: int

    def __post_init__(self) -> None:
        if not (0.0 < self.h < 1.0):
            raise ValueError(f"production gain h = {self.h!r} must lie in (0, 1)")
        if int(self.d) != self.d or self.d < 1:
            raise ValueError(f"compensator delay d = {self.d!r} must be an integer >= 1 (steps)")
        # Store plain Python numbers: a float d (e.g. 2.0 read from a file) breaks the block
        # sizes and ranges below, and numpy scalars would leak into to_dict().
        object.__setattr__(self, "h", float(self.h))
        object.__setattr__(self, "d", int(self.d))

    @property
    def size(self) -> int:
        """Dimension of the augmented state, ``2 (d + 1)``."""
        return 2 * (self.d + 1)

    @cached_property
    def A(self) -> np.ndarray:
        """Local production matrix ``A^i`` (6)."""
        h = self.h
        return np.array([[1 - h, h], [h, 1 - h]])

    @cached_property
    def A_bar(self) -> np.ndarray:
        """Augmented dynamics ``Abar`` of (39)."""
        d, n = self.d, self.size
        a = np.zeros((n, n))
        a[0:2, 0:2] = self.A
        a[0:2, 2:4] = B_I
        for k in range(1, d):  # z_{d+1-k}(t+1) = z_{d-k}(t): block k takes block k+1
            a[2 * k : 2 * k + 2, 2 * k + 2 : 2 * k + 4] = np.eye(2)
        return a

    @cached_property
    def B_bar(self) -> np.ndarray:
        """Augmented input matrix ``Bbar`` of (39)."""
        b = np.zeros((self.size, 2))
        b[0:2] = B_O
        b[-2:] = np.eye(2)
        return b

    @cached_property
    def omega_blocks(self) -> list[list[np.ndarray]]:
        """``Omega_{j,k}`` of (40-a..e), 1-based in the paper, 0-based here."""
        d1 = self.d + 1
        om: list[list[np.ndarray | None]] = [[None] * d1 for _ in range(d1)]
        for j in range(d1):
            om[j][j] = np.eye(2)  # (40-a)
        if d1 >= 2:
            om[0][1] = self.A @ om[0][0] @ B_I  # (40-b)
        for j in range(2, d1):
            om[0][j] = self.A @ om[0][j - 1]  # (40-b)
            om[1][j] = B_I @ om[0][j - 1]  # (40-c)
        for j in range(2, d1):
            for k in range(j + 1, d1):
                om[j][k] = om[j - 1][k - 1]  # (40-d)
        for j in range(d1):
            for k in range(j):
                om[j][k] = om[k][j].T  # (40-e)
        return om  # type: ignore[return-value]

    @cached_property
    def Omega(self) -> np.ndarray:
        """The storage matrix ``Omega`` (``V = 0.5 xbar^T Omega xbar``), symmetric."""
        return np.block(self.omega_blocks)

    @cached_property
    def C_blocks(self) -> list[np.ndarray]:
        """``C_1 .. C_{d+1}`` of (41-b..d)."""
        om, a, d = self.omega_blocks, self.A, self.d
        c = [B_O @ om[0][0] @ a + om[d][0] @ a, B_O @ om[0][0] @ B_I + om[d][0] @ B_I]
        for j in range(3, d + 2):  # paper's j, 1-based
            c.append(B_O @ om[0][j - 2] + om[d][j - 2] @ B_I)
        return c

    @cached_property
    def lag_coefficients(self) -> tuple[tuple[float, float, float, float], ...]:
        """The ``coef`` of :func:`compensator_output`: ``coef[0]`` from ``C_1`` (weighs
        ``x(t)``), ``coef[lag]`` from ``C_{d-lag+2}`` (weighs ``u(t - lag)``), each as
        ``(c[0,0], c[0,1], c[1,0], c[1,1])``; plain floats."""
        c, d = self.C_blocks, self.d
        blocks = [c[0]] + [c[d - lag + 1] for lag in range(1, d + 1)]
        return tuple(tuple(float(v) for v in b.ravel()) for b in blocks)

    @cached_property
    def C_bar(self) -> np.ndarray:
        """The compensator's output map ``Cbar = [C_1 ... C_{d+1}]`` of (41)."""
        return np.hstack(self.C_blocks)

    @cached_property
    def gamma_m(self) -> float:
        """``gamma_m`` of (44) (dimensionless)."""
        return float(gamma_m_delay(self.h, self.d))

    def certificate(self) -> CompensatorCertificate:
        """Check Proposition 8 numerically (see :class:`CompensatorCertificate`)."""
        om, ab, bb = self.Omega, self.A_bar, self.B_bar
        lyap = ab.T @ om @ ab - om
        kb = bb.T @ om @ bb
        return CompensatorCertificate(
            h=float(self.h),
            d=int(self.d),
            min_eig_omega=float(np.linalg.eigvalsh(om).min()),
            max_eig_lyapunov=float(np.linalg.eigvalsh((lyap + lyap.T) / 2).max()),
            gamma_from_eig=float(np.linalg.eigvalsh(kb).max() / 2.0),
            gamma_formula=self.gamma_m,
            residual=float(np.abs(self.C_bar - bb.T @ om @ ab).max()),
        )

    def output(self, x: np.ndarray, u_hist: np.ndarray) -> np.ndarray:
        """Compensated output ``y = C_1 x + sum_j C_{j+1} u(t - d + j - 1)`` (41-a).

        ``x``: ``(..., 2)`` current levels; ``u_hist``: ``(..., d, 2)`` with
        ``u_hist[..., 0, :] = u(t-d)`` and ``u_hist[..., d-1, :] = u(t-1)``.
        """
        x = np.asarray(x, dtype=float)
        u = np.moveaxis(np.asarray(u_hist, dtype=float), -2, 0)  # (d, ..., 2): ring, t = d
        y_i, y_o = compensator_output(
            self.lag_coefficients, x[..., 0], x[..., 1], u[..., 0], u[..., 1], self.d, self.d
        )
        return np.stack(np.broadcast_arrays(y_i, y_o), axis=-1)
