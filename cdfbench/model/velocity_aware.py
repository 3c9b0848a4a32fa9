r"""A sphere's obstacle function made velocity-aware, for a double integrator (p' = v, v' = u).

On the double integrator the input acts on the velocity, so a position-only obstacle
function c = ||p - o||^2 - r^2 has relative degree two: its density rows cannot act where
they must (inside most of the sensing ring the QP has no solution). HOCBF's first-level set
gives the construction the CBF family already has (Xiao and Belta 2019):

    c(x) = h(p) + h'(x) / gamma_c,   h = ||p - o||^2 - r^2,   h' = 2 (p - o)^T v,

so c has relative degree one, and c > 0 keeps h > 0 (h' > -gamma_c h). The sensing function
is b = c - (r_s^2 - r^2): the ring keeps its width and slides with the approach speed (at rest
it is the sphere's own ring). The physical obstacle, for clearances and collisions, stays the
sphere. ``docs/decisions.md`` (V1) gives the choice.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from cdfbench.model.obstacles import Obstacle, Sphere


class VelocityAwareSphere(Obstacle):
    """``sphere``'s velocity-aware obstacle function (module docstring) on the state's
    position coordinates ``sphere.dims`` and velocity coordinates ``velocity_dims``."""

    shape = "circle"

    def __init__(self, sphere: Sphere, velocity_dims: Sequence[int], gamma_c: float):
        if not (np.isfinite(gamma_c) and gamma_c > 0):
            raise ValueError(f"gamma_c must be > 0 and finite, got {gamma_c}")
        self.sphere, self.gamma_c = sphere, float(gamma_c)
        self.velocity_dims = tuple(velocity_dims)
        if len(self.velocity_dims) != len(sphere.dims):
            raise ValueError("one velocity coordinate per position coordinate")
        self.dims = tuple(sphere.dims) + self.velocity_dims
        self.width = sphere.sensing_radius**2 - sphere.radius**2

    def spec(self) -> dict:
        """What defines it (the sphere's form, the velocity coordinates, the gain)."""
        return {**self.sphere.spec(), "shape": "velocity_aware_circle",
                "velocity_dims": list(self.velocity_dims), "gamma_c": self.gamma_c}  # fmt: skip

    def _split(self, q):
        k = len(self.sphere.dims)
        return q[..., :k] - self.sphere.center, q[..., k:]

    def _c(self, q):
        d, v = self._split(q)
        return (
            np.sum(d * d, axis=-1)
            - self.sphere.radius**2
            + 2.0 * np.sum(d * v, axis=-1) / (self.gamma_c)
        )

    def _b(self, q):
        return self._c(q) - self.width

    def _grad_c(self, q):
        d, v = self._split(q)
        return np.concatenate([2.0 * d + 2.0 * v / self.gamma_c, 2.0 * d / self.gamma_c], -1)

    _grad_b = _grad_c

    def clearance(self, x):
        """The physical sphere's (the velocity shapes the density, not the obstacle)."""
        return self.sphere.clearance(x)

    def segment_clearance(self, x0, x1):
        return self.sphere.segment_clearance(x0, x1)

    def __repr__(self):
        return f"VelocityAwareSphere({self.sphere!r}, gamma_c={self.gamma_c})"
