r"""The safety density of the paper: rho(x) = prod_k Psi_k(x) / V(x)^alpha.

Everything is computed in log form, because rho spans many decades between the target
(rho -> infinity) and the obstacles (rho -> 0): grad log rho is well scaled where rho is not.
All functions take states of shape (..., n).
"""

from __future__ import annotations

import copy
from collections.abc import Sequence

import numpy as np
from scipy.special import expit

from cdfbench.model.obstacles import Obstacle


def compute_bump(obstacle: Obstacle, x) -> tuple[np.ndarray, np.ndarray]:
    r"""log Psi_k and grad log Psi_k at x.

    With m = c / (c - b), the paper's psi = e^{-1/m} / (e^{-1/m} + e^{-1/(1-m)}) is the
    logistic function of -phi, phi = 1/m - 1/(1-m), so
    log psi = -log(1 + e^phi) and d log psi / dm = (1 - psi) (1/m^2 + 1/(1-m)^2).
    1 - m = -b / (c - b) is used as written, so m = 1 never rounds to a division by zero.

    Returns:
        (log_psi, grad_log_psi): log_psi is -inf inside the obstacle and 0 outside the
        sensing region; grad_log_psi is 0 in both (inside it is undefined; callers treat
        points with rho = 0 separately).
    """
    x = np.asarray(x, dtype=float)
    c = np.asarray(obstacle.c(x), dtype=float)
    b = np.asarray(obstacle.b(x), dtype=float)
    ring = (c > 0) & (b < 0)
    log_psi = np.where(c <= 0, -np.inf, 0.0)
    grad = np.zeros(x.shape)
    if np.any(ring):
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            cr, br = np.where(ring, c, 1.0), np.where(ring, b, -1.0)
            width = cr - br  # > 0 in the ring
            phi = width / cr + width / br  # 1/m - 1/(1-m)
            log_psi_ring = -np.logaddexp(0.0, phi)
            one_minus_psi = expit(phi)
            dlog_dm = one_minus_psi * width**2 * (1.0 / cr**2 + 1.0 / br**2)
            dlog_dm = np.where(one_minus_psi == 0.0, 0.0, dlog_dm)
            grad_m = (cr[..., None] * obstacle.grad_b(x) - br[..., None] * obstacle.grad_c(x)) / (
                width[..., None] ** 2
            )
        log_psi = np.where(ring, log_psi_ring, log_psi)
        grad = np.where(ring[..., None], dlog_dm[..., None] * grad_m, 0.0)
    return log_psi, grad


def bump(obstacle: Obstacle, x) -> np.ndarray:
    """The inverse bump Psi_k(x) in [0, 1]: 0 in the obstacle, 1 outside the sensing region."""
    return np.exp(compute_bump(obstacle, x)[0])


class Density:
    r"""rho(x) = prod_k Psi_k(x) / V(x)^alpha with V = (x - x_T)^T P (x - x_T).

    Args:
        obstacles: the obstacles; the product of their bumps is exact where sensing
            regions overlap.
        target: x_T, shape (n,).
        P: symmetric positive definite (n, n).
        alpha: exponent > 0 (the paper's convergence-rate knob, Remark 2).
    """

    def __init__(self, obstacles: Sequence[Obstacle], target, P, alpha: float):
        self.obstacles = tuple(obstacles)
        self.target = np.asarray(target, dtype=float).reshape(-1)
        self.P = np.asarray(P, dtype=float)
        n = self.target.size
        if self.P.shape != (n, n):
            raise ValueError(f"P must be ({n}, {n}), got {self.P.shape}")
        if not np.allclose(self.P, self.P.T) or np.linalg.eigvalsh(self.P).min() <= 0:
            raise ValueError("P must be symmetric positive definite")
        if not alpha > 0:
            raise ValueError(f"alpha must be > 0, got {alpha}")
        self.alpha = float(alpha)

    def moved(self, obstacles: Sequence[Obstacle]) -> Density:
        """This density with ``obstacles`` (the same shapes, moved: a snapshot a step of a
        moving scene), without checking P and alpha again."""
        moved = copy.copy(self)
        moved.obstacles = tuple(obstacles)
        return moved

    def V(self, x) -> np.ndarray:
        e = np.asarray(x, dtype=float) - self.target
        return np.einsum("...i,ij,...j->...", e, self.P, e)

    def grad_V(self, x) -> np.ndarray:
        return 2.0 * (np.asarray(x, dtype=float) - self.target) @ self.P

    def evaluate(self, x) -> tuple[np.ndarray, np.ndarray]:
        """(log rho, grad log rho) at x in one pass."""
        x = np.asarray(x, dtype=float)
        V = self.V(x)
        with np.errstate(divide="ignore", invalid="ignore"):
            log_rho = -self.alpha * np.log(V)
            grad = -self.alpha * self.grad_V(x) / V[..., None]
        for ob in self.obstacles:
            log_psi, grad_psi = compute_bump(ob, x)
            log_rho = log_rho + log_psi
            grad = grad + grad_psi
        return log_rho, grad

    def dt_log_rho(self, x, velocities) -> np.ndarray:
        """d/dt log rho at x when obstacle k translates at ``velocities[k]`` (state
        coordinates): Psi_k(x - o_k(t)) gives -grad log Psi_k . w_k (the time term, H23)."""
        x = np.asarray(x, dtype=float)
        total = np.zeros(x.shape[:-1])
        for ob, w in zip(self.obstacles, velocities, strict=True):
            if np.any(w):
                total = total - compute_bump(ob, x)[1] @ np.asarray(w, dtype=float)
        return total

    def log_rho(self, x) -> np.ndarray:
        return self.evaluate(x)[0]

    def rho(self, x) -> np.ndarray:
        return np.exp(self.log_rho(x))

    def grad_log_rho(self, x) -> np.ndarray:
        return self.evaluate(x)[1]

    def grad_rho(self, x) -> np.ndarray:
        """grad rho = rho grad log rho; 0 inside obstacles, where rho is identically 0."""
        log_rho, grad = self.evaluate(x)
        rho = np.exp(log_rho)
        return np.where(rho[..., None] > 0, rho[..., None] * grad, 0.0)


def compute_cdf_row_terms(
    system, density: Density, z, velocities=None
) -> tuple[float, np.ndarray, bool]:
    r"""The rho-normalised terms of one CDF density row at the point z.

    div(f rho) + div(g rho) u >= beta rho, divided by rho > 0, reads d + a^T u >= beta with

    .. math::  d = \nabla\cdot f + f^\top \nabla \log\rho, \qquad
               a_i = \nabla\cdot g_i + g_i^\top \nabla \log\rho;

    with the obstacles moving at ``velocities`` (state coordinates) the row is that of
    d rho/dt + div(rho F) >= beta rho, and d gains d/dt log rho (:meth:`Density.dt_log_rho`).

    Returns:
        (d, a, active): ``active`` is False where rho(z) = 0 (inside an obstacle), where
        rho vanishes identically, the unnormalised row reads 0 >= 0 and so is vacuous.
    """
    log_rho, grad_log = density.evaluate(z)
    if not np.isfinite(log_rho):
        return 0.0, np.zeros(system.n_u), False
    f = system.f(z)
    g = system.g(z)
    d = system.div_f(z) + f @ grad_log
    if velocities is not None:
        d = d + density.dt_log_rho(z, velocities)
    a = system.div_g(z) + g.T @ grad_log
    return float(d), a, True
