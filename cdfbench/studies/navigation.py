"""Where kappa is too small: spurious minima of the navigation function on the study's fields.

Rimon and Koditschek prove that phi is a navigation function (one minimum, at the goal) only
for kappa above a scene-dependent bound they do not give in closed form. This check finds
the minima instead: normalised gradient descent of phi from a seeded grid of free starts,
all at once in compiled code; a descent that settles away from the goal and outside every
obstacle has found a local minimum, so phi with that kappa is not a navigation function
there (the closed loop u = -K grad phi parks in it).
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
from numba import njit, prange

from baselines.closed_form_laws import navigation_gradient

STEP = 0.02  # units per descent step
STEPS = 3000
SETTLED = 1e-3  # units: a descent whose last 100 steps moved less than this has settled
GOAL_NEAR = 0.2  # units: a minimum this close to the goal is the goal's
SEEDS = 15  # grid points per axis of the starts


@njit(cache=True, parallel=True, error_model="numpy")
def _descend(X, law, steps, step, out, moved):
    for j in prange(X.shape[0]):
        x = X[j].copy()
        g = np.empty(x.size)
        late = x.copy()
        for k in range(steps):
            if k == steps - 100:
                late[:] = x
            navigation_gradient(x, law, g)
            norm = 0.0
            for i in range(x.size):
                norm += g[i] * g[i]
            norm = math.sqrt(norm)
            if not (norm > 0.0) or not math.isfinite(norm):
                break
            for i in range(x.size):
                x[i] -= step * g[i] / norm
        out[j] = x
        d = 0.0
        for i in range(x.size):
            d += (x[i] - late[i]) ** 2
        moved[j] = math.sqrt(d)


def spurious_minima(scenario, kappa: float, seeds: int = SEEDS) -> np.ndarray:
    """The distinct local minima of phi (kappa) away from the goal, (k, 2), on one scene."""
    from cdfbench.controllers import make_controller

    nav = make_controller("nav_fn", scenario, kappa=kappa)
    nav.reset(scenario)
    lo, hi = nav.q0 - nav.R0 / math.sqrt(2), nav.q0 + nav.R0 / math.sqrt(2)
    axes = [np.linspace(lo[i], hi[i], seeds) for i in range(2)]
    X = np.array(np.meshgrid(*axes)).reshape(2, -1).T
    grown = scenario.grown_obstacles  # the obstacles phi is built on
    X = X[[all(ob.c(x) > 0.0 for ob in grown) for x in X]]
    ends, moved = np.empty_like(X), np.empty(len(X))
    _descend(np.ascontiguousarray(X), nav.law, STEPS, STEP, ends, moved)
    keep = (moved < SETTLED) & (np.linalg.norm(ends - nav.target, axis=1) > GOAL_NEAR)
    keep &= np.array([all(ob.c(x) > 0.0 for ob in grown) for x in ends], dtype=bool)
    found: list[np.ndarray] = []
    for x in ends[keep]:
        if all(np.linalg.norm(x - y) > 5 * STEP for y in found):
            found.append(x)
    return np.array(found).reshape(-1, 2)


def kappa_check(scenes, kappas) -> pd.DataFrame:
    """One row per (field, kappa): the number of spurious minima found (and the seed grid's
    points per axis)."""
    rows = []
    for field, scene in enumerate(scenes):
        for kappa in kappas:
            minima = spurious_minima(scene, float(kappa))
            rows.append({"field": field, "scene": scene.name, "kappa": float(kappa),
                         "spurious_minima": len(minima), "grid": SEEDS})  # fmt: skip
    return pd.DataFrame(rows)


__all__ = ["kappa_check", "spurious_minima"]
