"""The local linear controller of Assumption 2: LQR on the linearisation at the target."""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from cdfbench.exceptions import ScenarioError

CANONICAL_DIGITS = 12  # P and K's significant digits: the same on every machine (D14)


@dataclass(frozen=True)
class LQR:
    """u = u_eq - K (x - x_T), from the continuous algebraic Riccati equation.

    Attributes:
        K: gain (n_u, n_x).
        P: Riccati solution (n_x, n_x); QP-CDF also uses it in V = e^T P e.
        target: x_T.
        u_eq: input that holds x_T (zero for the built-in examples).
    """

    K: np.ndarray
    P: np.ndarray
    target: np.ndarray
    u_eq: np.ndarray

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return self.u_eq - self.K @ (np.asarray(x, dtype=float) - self.target)


def compute_lqr(system, target, Q=None, R=None) -> LQR:
    """Solve the CARE of ``system`` linearised at ``target`` (Q = I, R = I by default)."""
    target = np.asarray(target, dtype=float).reshape(-1)
    if target.size != system.n_x:
        raise ScenarioError(f"target has {target.size} entries, {system.name} has {system.n_x}")
    u_eq = system.equilibrium_input(target)
    A, B = system.jacobians(target, u_eq)
    Q = np.eye(system.n_x) if Q is None else np.asarray(Q, dtype=float)
    R = np.eye(system.n_u) if R is None else np.asarray(R, dtype=float)
    A, B, Q, R = (np.ascontiguousarray(a, dtype=float) for a in (A, B, Q, R))
    try:
        P, K = _solve(*((a.tobytes(), a.shape) for a in (A, B, Q, R)))
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ScenarioError(
            f"no LQR for {system.name} at {target.tolist()}: the linearisation is not "
            f"stabilisable ({exc})"
        ) from exc
    return LQR(K=K.copy(), P=P.copy(), target=target, u_eq=u_eq)


@functools.lru_cache(maxsize=512)
def _solve(*matrices) -> tuple[np.ndarray, np.ndarray]:
    """(P, K) of the CARE of (A, B, Q, R), each given as (bytes, shape): a study builds one
    controller per scene and configuration, thousands of the same few problems, and the
    answer is a function of the matrices' bits alone."""
    A, B, Q, R = (np.frombuffer(data).reshape(shape) for data, shape in matrices)
    P = scipy.linalg.solve_continuous_are(A, B, Q, R)
    P = canonical(0.5 * (P + P.T))
    K = canonical(np.linalg.solve(R, B.T @ P))
    return P, K


def canonical(a: np.ndarray, digits: int = CANONICAL_DIGITS) -> np.ndarray:
    """``a`` rounded to ``digits`` significant decimal digits, and its entries below
    10^-digits of the largest set to 0 (decision D14).

    LAPACK's Riccati solution differs in its last bits with the BLAS kernels the CPU
    selects (OpenBLAS's Sandybridge and Haswell kernels give P's 2-4 ulps apart; an entry
    that is 0 may come out 1e-17), and the Duffing rollouts move with those bits. Rounding
    far above the solver's error and far below anything physical gives the same P on every
    machine; Python's formatting rounds correctly, so the rounding is the same everywhere.
    """
    a = np.asarray(a, dtype=float)
    scale = float(np.abs(a).max(initial=0.0))
    if not np.isfinite(scale):
        return a
    rounded = [
        float(f"{v:.{digits - 1}e}") if abs(v) >= scale * 10.0**-digits else 0.0 for v in a.ravel()
    ]
    return np.array(rounded).reshape(a.shape)
