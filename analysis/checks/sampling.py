"""Statistical tests of the sampled checks, valid in every regime.

The sampled checks compare what the implementation draws (the actuator, the simulator's next
state) with what the paper's model says the distribution is. Under that model the
distribution is known *exactly*, so no plug-in standard error is needed:

* the actuator's firings at a given ``u_c`` are binomial: :func:`binomial_pvalues` is the exact
  equal-tail binomial test, and an outcome the model gives probability 0 (a firing in the dead
  zone, a ``-1`` where ``u_c > 0``) rejects outright;
* the one-step change of a quadratic storage function is a bounded variable whose mean,
  variance and range :func:`quadratic_step_moments` computes exactly from the model;
  :func:`bernstein_halfwidth` turns them into a deviation bound (Bernstein's inequality) that
  holds for every sample size and every variance, including 0 (every actuator saturated or in
  its dead zone), where only a stated rounding tolerance remains.

The family-wise false-alarm rate of one report is controlled by Bonferroni: each sampled check
gets a share of the report's ``alpha`` and splits it evenly over the points it tests.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy import stats

#: A linear operator of the plant: sparse or dense.
Matrix = sp.spmatrix | np.ndarray

__all__ = [
    "StepMoments",
    "bernstein_halfwidth",
    "binomial_pvalues",
    "quadratic_step_moments",
    "step_moments",
    "swarm_count_top",
    "swarm_step_moments",
    "truncated_binomial_moments",
]


def binomial_pvalues(k: np.ndarray, n: int, p: np.ndarray) -> np.ndarray:
    """Exact two-sided (equal-tail) p-values of ``k`` successes in ``n`` trials at rate ``p``.

    ``min(1, 2 min(P(K <= k), P(K >= k)))`` for ``K ~ Binomial(n, p)``; vectorized. At ``p = 0``
    any success gives 0, at ``p = 1`` any failure gives 0: the test is exact at the ends too,
    where a z test on ``sqrt(p (1 - p) / n)`` divides by 0.
    """
    k = np.asarray(k)
    p = np.clip(np.asarray(p, dtype=float), 0.0, 1.0)
    lower = stats.binom.cdf(k, n, p)
    upper = stats.binom.sf(k - 1, n, p)
    return np.minimum(1.0, 2.0 * np.minimum(lower, upper))


def bernstein_halfwidth(
    n: int, variance: np.ndarray | float, bound: np.ndarray | float, alpha: float
) -> np.ndarray:
    """Half-width ``t`` with ``P(|mean - mu| >= t) <= alpha`` for ``n`` i.i.d. draws.

    Bernstein's inequality for draws with ``|X - mu| <= bound`` almost surely and variance
    ``variance``: ``P(|mean - mu| >= t) <= 2 exp(-n t^2 / (2 variance + 2 bound t / 3))``, solved
    for ``t``. Both are properties of the model, not estimates, so the bound holds at any ``n``;
    with variance and bound 0 the half-width is 0 (the draw is deterministic).
    """
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha = {alpha!r}: must lie in (0, 1)")
    log_term = np.log(2.0 / alpha)
    b = np.asarray(bound, dtype=float) * log_term / 3.0
    v = np.asarray(variance, dtype=float)
    return (b + np.sqrt(b**2 + 2.0 * n * v * log_term)) / n


@dataclass(frozen=True)
class StepMoments:
    """Exact moments of ``D = V(F s + H u_a) - V(s)``, ``V = 0.5 s^T P s``, under (8).

    Attributes
    ----------
    mean:
        ``E[D]``: the drift (same value as :func:`swarmsim.theory.drift.quadratic_drift`).
    variance:
        ``Var[D]``.
    bound:
        An almost-sure bound on ``|D - E[D]|`` (0 when every actuator is deterministic).
    low, high:
        ``E[D] - bound`` and ``E[D] + bound``: a draw outside is impossible under the model.
    """

    mean: float
    variance: float
    bound: float

    @property
    def low(self) -> float:
        return self.mean - self.bound

    @property
    def high(self) -> float:
        return self.mean + self.bound


def _batch(
    F: Matrix, H: Matrix, P: Matrix, S: np.ndarray, MU: np.ndarray
) -> tuple[sp.csr_matrix, sp.csr_matrix, sp.csr_matrix, np.ndarray, np.ndarray]:
    """The operators as CSR matrices, the states ``S`` and means ``MU`` as 2-D float arrays
    (one row per state of the batch)."""
    S = np.atleast_2d(np.asarray(S, dtype=float))
    MU = np.atleast_2d(np.asarray(MU, dtype=float))
    F, H, P = (sp.csr_matrix(X) for X in (F, H, P))
    return F, H, P, S, MU


def quadratic_step_moments(
    F: Matrix,
    H: Matrix,
    P: Matrix,
    s: np.ndarray,
    mu: np.ndarray,
) -> StepMoments:
    """Moments of the one-step change of ``V = 0.5 s^T P s`` for ``s+ = F s + H u_a``.

    The actuators draw independently: route ``e`` emits ``sign(mu_e)`` with probability
    ``p_e = |mu_e|``, else 0 (8). Write ``u_e = sign(mu_e) b_e`` with ``b_e ~ Bernoulli(p_e)``.
    Then ``D`` is a polynomial of degree 2 in the ``b``; in the centred variables
    ``eps_e = b_e - p_e`` it is ``E[D] + sum_e alpha_e eps_e + sum_{e<f} c_ef eps_e eps_f``,
    whose terms are uncorrelated, so
    ``Var[D] = sum_e alpha_e^2 v_e + sum_{e<f} c_ef^2 v_e v_f`` with ``v_e = p_e (1 - p_e)``, and
    ``|D - E[D]| <= sum_e |alpha_e| r_e + sum_{e<f} |c_ef| r_e r_f`` with ``r_e`` the largest
    ``|eps_e|`` (``max(p_e, 1 - p_e)``, or 0 when route ``e`` is deterministic).

    ``s``: ``(n,)`` state; ``mu``: ``(M,)`` actuator means ``u_c``.
    """
    mean, var, bound = step_moments(F, H, P, np.atleast_2d(s), np.atleast_2d(mu))
    return StepMoments(float(mean[0]), float(var[0]), float(bound[0]))


def step_moments(
    F: Matrix,
    H: Matrix,
    P: Matrix,
    S: np.ndarray,
    MU: np.ndarray,
    vehicles: int = 1,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`quadratic_step_moments` for a batch: ``S`` ``(B, n)``, ``MU`` ``(B, M)``; returns
    ``(mean, variance, bound)``, each ``(B,)``. ``vehicles`` > 1: the swarm actuator
    (:func:`swarm_step_moments`)."""
    if vehicles > 1:
        return swarm_step_moments(F, H, P, S, MU, vehicles)
    F, H, P, S, MU = _batch(F, H, P, S, MU)
    m0 = np.asarray(F @ S.T).T
    g = np.asarray(H.T @ (P @ m0.T)).T  # (B, M)
    K = (H.T @ P @ H).toarray()
    k_diag = np.diag(K)
    k_off = K - np.diag(k_diag)
    sign = np.sign(MU)
    p = np.abs(MU)
    # D as a polynomial in b: linear coefficients a (b_e^2 = b_e, sign^2 = 1 where p_e > 0) and
    # pairwise coefficients c_ef = K_ef sign_e sign_f (e != f).
    a = sign * g + 0.5 * k_diag
    sp_ = sign * p  # = MU
    quad_now = 0.5 * np.einsum("bi,bi->b", S, np.asarray(P @ S.T).T)
    quad_next = 0.5 * np.einsum("bi,bi->b", m0, np.asarray(P @ m0.T).T)
    pairs = 0.5 * np.einsum("be,ef,bf->b", sp_, k_off, sp_)
    mean = quad_next - quad_now + (a * p).sum(axis=1) + pairs
    random = (p > 0) & (p < 1)
    v = np.where(random, p * (1.0 - p), 0.0)
    r = np.where(random, np.maximum(p, 1.0 - p), 0.0)
    alpha = a + sign * (sp_ @ k_off)  # a_e + sum_f c_ef p_f
    variance = (alpha**2 * v).sum(axis=1) + 0.5 * np.einsum("be,ef,bf->b", v, k_off**2, v)
    bound = (np.abs(alpha) * r).sum(axis=1) + 0.5 * np.einsum("be,ef,bf->b", r, np.abs(k_off), r)
    return mean, np.maximum(variance, 0.0), bound


def swarm_step_moments(
    F: Matrix,
    H: Matrix,
    P: Matrix,
    S: np.ndarray,
    MU: np.ndarray,
    vehicles: int,
    top: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`step_moments` under the swarm actuator of ``vehicles`` = K per route.

    Route ``e`` moves ``u_e = sign(mu_e) N_e`` units, ``N_e ~ Binomial(K, |mu_e| / K)``,
    independently of the other routes (docs/theory.md, 9). With ``a_e = E[N_e]``,
    ``eps_e = N_e - a_e``, ``m = F s + H (sign a)`` and ``Q = H^T P H``,
    ``D = E[D] + sum_e q_e(eps_e) + sum_{e<f} Q_ef sign_e sign_f eps_e eps_f`` where
    ``q_e(eps) = beta_e eps + Q_ee (eps^2 - v_e) / 2``, ``beta_e = sign_e (H^T P m)_e`` and
    ``v_e = Var N_e``. The ``q_e`` and the products are uncorrelated (independent, centred
    factors), so ``Var[D] = sum_e Var q_e + sum_{e<f} Q_ef^2 v_e v_f`` with
    ``Var q_e = beta_e^2 v_e + beta_e Q_ee m3_e + Q_ee^2 (m4_e - v_e^2) / 4`` from the count's
    central moments ``m3``, ``m4``. The almost-sure bound takes each ``|q_e|`` at its largest
    over the counts ``0..K`` (a quadratic: at an end of the range or next to its vertex) and
    ``|eps_e| <= max(a_e, K - a_e)`` in the products. K = 1 is :func:`step_moments`'s single
    actuator (the same values to rounding; that function keeps its own arithmetic).

    ``top``: ``(B, M)`` whole numbers; when given, the moments are those of the law conditioned
    on ``N_e <= top_e`` for every route (each count's binomial law truncated there and
    renormalized, still independent across routes), and the counts range over ``0..top_e``.
    """
    if int(vehicles) != vehicles or vehicles < 1:
        raise ValueError(f"vehicles = {vehicles!r}: must be an integer >= 1")
    k = float(vehicles)
    F, H, P, S, MU = _batch(F, H, P, S, MU)
    sign = np.sign(MU)
    if top is None:
        a = np.abs(MU)  # E[N_e]
        p = a / k
        v = a * (1.0 - p)  # K p (1 - p)
        m3 = v * (1.0 - 2.0 * p)
        m4 = v * (1.0 + 3.0 * (k - 2.0) * p * (1.0 - p))
        hi = np.full_like(a, k)
    else:
        a, v, m3, m4 = truncated_binomial_moments(vehicles, np.abs(MU) / k, top)
        hi = np.minimum(np.asarray(top, dtype=float), k)
    m = np.asarray(F @ S.T).T + np.asarray(H @ (sign * a).T).T  # E[next state], (B, n)
    Q = (H.T @ P @ H).toarray()
    q_diag = np.diag(Q)
    q_off = Q - np.diag(q_diag)
    quad_now = 0.5 * np.einsum("bi,bi->b", S, np.asarray(P @ S.T).T)
    quad_next = 0.5 * np.einsum("bi,bi->b", m, np.asarray(P @ m.T).T)
    mean = quad_next - quad_now + 0.5 * (v @ q_diag)
    beta = sign * np.asarray(H.T @ (P @ m.T)).T  # (B, M)
    var_q = beta**2 * v + beta * q_diag * m3 + 0.25 * q_diag**2 * (m4 - v**2)
    variance = var_q.sum(axis=1) + 0.5 * np.einsum("be,ef,bf->b", v, q_off**2, v)
    # Largest |q_e| over the counts 0..hi: the ends and the two counts around the vertex.
    vertex = np.where(q_diag > 0, a - beta / np.where(q_diag > 0, q_diag, 1.0), 0.0)
    counts = np.stack([np.zeros_like(a), hi, np.floor(vertex), np.ceil(vertex)], axis=-1)
    eps = np.clip(counts, 0.0, hi[..., None]) - a[..., None]
    q_at = beta[..., None] * eps + 0.5 * q_diag[:, None] * (eps**2 - v[..., None])
    random = v > 0  # for K >= 2 every route with u_c != 0 (unless truncated to one count)
    q_max = np.where(random, np.abs(q_at).max(axis=-1), 0.0)
    r = np.where(random, np.maximum(a, hi - a), 0.0)
    bound = q_max.sum(axis=1) + 0.5 * np.einsum("be,ef,bf->b", r, np.abs(q_off), r)
    return mean, np.maximum(variance, 0.0), bound


def truncated_binomial_moments(
    n: int, p: np.ndarray, top: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Mean and central moments 2-4 of ``N ~ Binomial(n, p)`` conditioned on ``N <= top``
    (elementwise; ``top >= 0`` whole numbers), from the pmf over ``0..min(top, n)``."""
    p = np.asarray(p, dtype=float)
    top = np.minimum(np.broadcast_to(np.asarray(top, dtype=np.int64), p.shape), n)
    width = int(top.max(initial=0)) + 1
    j = np.arange(width, dtype=float)
    pmf = stats.binom.pmf(j, n, p[..., None])
    pmf = np.where(j <= top[..., None], pmf, 0.0)
    mass = pmf.sum(axis=-1, keepdims=True)
    if (mass <= 0).any():
        raise ValueError("top cuts off the whole binomial law (P(N <= top) = 0)")
    pmf /= mass
    mean = (pmf * j).sum(axis=-1)
    d = j - mean[..., None]
    return mean, (pmf * d**2).sum(axis=-1), (pmf * d**3).sum(axis=-1), (pmf * d**4).sum(axis=-1)


def swarm_count_top(vehicles: int, p: np.ndarray, tail: float) -> np.ndarray:
    """Smallest whole ``top`` with ``P(Binomial(vehicles, p) > top) <= tail``, elementwise."""
    p = np.asarray(p, dtype=float)
    top = np.asarray(stats.binom.isf(tail, vehicles, p), dtype=float)
    top = np.where(np.isnan(top), vehicles, top)
    # isf rounds to the grid of the discrete law; step up until the tail really is <= tail.
    while True:
        over = stats.binom.sf(top, vehicles, p) > tail
        if not over.any():
            return np.minimum(top, vehicles).astype(np.int64)
        top = np.where(over, top + 1, top)
