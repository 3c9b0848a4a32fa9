"""Obstacle shapes: the obstacle function c_k, the sensing function b_k, and clearance.

Conventions of the paper: the obstacle is C_k = {c_k <= 0}, the sensing region is
{b_k <= 0} minus C_k, so b_k < c_k wherever both matter. Every function here takes states
of shape (..., n_x) and acts on the coordinates ``dims`` of the state (for the Dubins car,
x1 and x2 only); gradients are returned in the full state space.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from cdfbench.exceptions import ScenarioError

FD_STEP = 1e-6
SEGMENT_GRID = np.linspace(0.0, 1.0, 33)  # a segment search's points per round
SEGMENT_ROUNDS = 6  # each narrows the bracket 16-fold: 16^-6 = 6e-8 of the segment


class Obstacle:
    """Base class: subclasses implement the ``_local`` forms on the position coordinates."""

    dims: tuple[int, ...]

    def _project(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if max(self.dims) >= x.shape[-1]:
            raise ScenarioError(
                f"{self!r} acts on state coordinates {self.dims}, but the state has "
                f"dimension {x.shape[-1]}"
            )
        return x[..., list(self.dims)]

    def _embed(self, x: np.ndarray, grad_local: np.ndarray) -> np.ndarray:
        out = np.zeros(np.shape(x), dtype=float)
        out[..., list(self.dims)] = grad_local
        return out

    def c(self, x):
        """Obstacle function: <= 0 inside the obstacle."""
        return self._c(self._project(x))

    def b(self, x):
        """Sensing function: <= 0 inside the sensing region (obstacle included)."""
        return self._b(self._project(x))

    def grad_c(self, x):
        return self._embed(x, self._grad_c(self._project(x)))

    def grad_b(self, x):
        return self._embed(x, self._grad_b(self._project(x)))

    def clearance(self, x):
        """Signed Euclidean distance from the position to the obstacle surface (< 0 inside)."""
        return self._clearance(self._project(x))

    def contains(self, x):
        return self.c(x) <= 0.0

    def segment_clearance(self, x0, x1):
        """Smallest signed distance from the segment x0 -> x1 to the surface.

        The signed distance to a convex set is convex along a line, so its minimum lies
        next to the smallest of any grid of points: each round evaluates a grid of the
        bracket (one vectorised call) and keeps the two cells around the smallest, 16 times
        narrower; six rounds pin the closest point to 6e-8 of the segment. Sphere and
        FunctionObstacle override this.
        """
        x0, x1 = np.asarray(x0, dtype=float), np.asarray(x1, dtype=float)
        d = (x1 - x0)[..., None, :]
        lo, width = np.zeros(x0.shape[:-1]), np.ones(x0.shape[:-1])
        best = np.minimum(self.clearance(x0), self.clearance(x1))
        for _ in range(SEGMENT_ROUNDS):
            t = lo[..., None] + width[..., None] * SEGMENT_GRID  # (..., G)
            f = self.clearance(x0[..., None, :] + t[..., None] * d)
            i = np.argmin(f, axis=-1)[..., None]
            best = np.minimum(best, np.take_along_axis(f, i, axis=-1)[..., 0])
            cell = width / (len(SEGMENT_GRID) - 1)
            lo = np.clip(np.take_along_axis(t, i, axis=-1)[..., 0] - cell, 0.0, 1.0 - 2 * cell)
            width = 2 * cell
        return best

    def segment_hits(self, x0, x1, margin: float = 0.0):
        """Whether the segment x0 -> x1 comes within ``margin`` of the obstacle (touching
        counts)."""
        return self.segment_clearance(x0, x1) <= margin


def _as_vector(name: str, value, dim: int | None = None) -> np.ndarray:
    arr = np.asarray(value, dtype=float).reshape(-1)
    if dim is not None and arr.size != dim:
        raise ScenarioError(f"{name} must have {dim} entries, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise ScenarioError(f"{name} must be finite, got {arr.tolist()}")
    return arr


class Sphere(Obstacle):
    r"""Circle (n-sphere): c = ||p - o||^2 - r^2, b = ||p - o||^2 - r_s^2 (the paper's forms)."""

    shape = "circle"

    def __init__(
        self,
        center: Sequence[float],
        radius: float,
        sensing_radius: float,
        dims: Sequence[int] | None = None,
    ):
        self.center = _as_vector("center", center)
        self.radius = float(radius)
        self.sensing_radius = float(sensing_radius)
        if not (math.isfinite(self.radius) and self.radius > 0):
            raise ScenarioError(f"radius must be > 0 and finite, got {radius}")
        if not (math.isfinite(self.sensing_radius) and self.sensing_radius > self.radius):
            raise ScenarioError(
                f"sensing_radius must be > radius ({self.radius}), got {sensing_radius}"
            )
        self.dims = tuple(dims) if dims is not None else tuple(range(self.center.size))
        if len(self.dims) != self.center.size:
            raise ScenarioError(f"dims {self.dims} do not match the centre's dimension")

    def spec(self) -> dict:
        """The scenario-file form of this obstacle."""
        return {
            "shape": "circle",
            "center": self.center.tolist(),
            "radius": self.radius,
            "sensing_radius": self.sensing_radius,
            "dims": list(self.dims),
        }

    def _c(self, p):
        return np.sum((p - self.center) ** 2, axis=-1) - self.radius**2

    def _b(self, p):
        return np.sum((p - self.center) ** 2, axis=-1) - self.sensing_radius**2

    def _grad_c(self, p):
        return 2.0 * (p - self.center)

    _grad_b = _grad_c

    def _clearance(self, p):
        return np.linalg.norm(p - self.center, axis=-1) - self.radius

    def segment_clearance(self, x0, x1):
        """Exact: the distance from the centre to the closest point of the segment."""
        p0, p1 = self._project(x0), self._project(x1)
        d = p1 - p0
        dd = np.sum(d * d, axis=-1)
        along = np.sum((self.center - p0) * d, axis=-1)
        t = np.clip(np.divide(along, dd, out=np.zeros_like(dd), where=dd > 0), 0.0, 1.0)
        return self._clearance(p0 + t[..., None] * d)

    def grown(self, margin: float) -> Sphere:
        """The Minkowski sum with a ball of radius ``margin`` (exact)."""
        return Sphere(self.center, self.radius + margin, self.sensing_radius + margin, self.dims)

    def __repr__(self):
        return (
            f"Sphere(center={self.center.tolist()}, radius={self.radius}, "
            f"sensing_radius={self.sensing_radius})"
        )


Circle = Sphere


class Ellipse(Obstacle):
    r"""Ellipse (axis-aligned ellipsoid in n-D, rotated by ``angle`` in 2-D).

    With q = R(angle)^T (p - o): c = sum_i (q_i / a_i)^2 - 1 and b the same with the
    sensing semi-axes s_i > a_i (``sensing_axes``, or ``axes + sensing_margin``).
    """

    shape = "ellipse"

    def __init__(
        self,
        center: Sequence[float],
        axes: Sequence[float],
        angle: float = 0.0,
        sensing_axes: Sequence[float] | None = None,
        sensing_margin: float | None = None,
        dims: Sequence[int] | None = None,
    ):
        self.center = _as_vector("center", center)
        d = self.center.size
        self.axes = _as_vector("axes", axes, d)
        if np.any(self.axes <= 0):
            raise ScenarioError(f"axes must be > 0, got {self.axes.tolist()}")
        if (sensing_axes is None) == (sensing_margin is None):
            raise ScenarioError("give exactly one of sensing_axes and sensing_margin")
        if sensing_axes is None:
            sensing_axes = self.axes + float(sensing_margin)
        self.sensing_axes = _as_vector("sensing_axes", sensing_axes, d)
        if np.any(self.sensing_axes <= self.axes):
            raise ScenarioError(
                f"sensing_axes {self.sensing_axes.tolist()} must exceed axes {self.axes.tolist()}"
            )
        self.angle = float(angle)
        if not math.isfinite(self.angle):  # a NaN angle made the ellipse invisible
            raise ScenarioError(f"angle must be a finite number (radians), got {angle}")
        if self.angle != 0.0 and d != 2:
            raise ScenarioError("a rotation angle is supported for 2-D ellipses only")
        c, s = np.cos(self.angle), np.sin(self.angle)
        self.R = np.array([[c, -s], [s, c]]) if d == 2 else np.eye(d)
        self.dims = tuple(dims) if dims is not None else tuple(range(d))
        if len(self.dims) != d:
            raise ScenarioError(f"dims {self.dims} do not match the centre's dimension")

    def spec(self) -> dict:
        """The scenario-file form of this obstacle."""
        return {
            "shape": "ellipse",
            "center": self.center.tolist(),
            "axes": self.axes.tolist(),
            "angle": self.angle,
            "sensing_axes": self.sensing_axes.tolist(),
            "dims": list(self.dims),
        }

    def _q(self, p):
        return (p - self.center) @ self.R  # R^T (p - o), row-vector form

    def _c(self, p):
        return np.sum((self._q(p) / self.axes) ** 2, axis=-1) - 1.0

    def _b(self, p):
        return np.sum((self._q(p) / self.sensing_axes) ** 2, axis=-1) - 1.0

    def _grad_c(self, p):
        return (2.0 * self._q(p) / self.axes**2) @ self.R.T

    def _grad_b(self, p):
        return (2.0 * self._q(p) / self.sensing_axes**2) @ self.R.T

    def _clearance(self, p):
        """Exact signed distance, by bisection on the Lagrange multiplier (vectorised)."""
        q = self._q(p)
        a2 = self.axes**2
        y = np.maximum(np.abs(q), 1e-9 * self.axes)  # off the axes: the root is then unique
        lo = np.full(q.shape[:-1], -a2.min())
        hi = np.max(self.axes) * np.linalg.norm(y, axis=-1) + 1.0
        for _ in range(120):
            t = 0.5 * (lo + hi)
            F = np.sum((self.axes * y / (t[..., None] + a2)) ** 2, axis=-1) - 1.0
            positive = F > 0
            lo = np.where(positive, t, lo)
            hi = np.where(positive, hi, t)
        t = 0.5 * (lo + hi)
        closest = a2 * y / (t[..., None] + a2)
        dist = np.linalg.norm(y - closest, axis=-1)
        return np.where(self._c(p) < 0, -dist, dist)

    def _segment_c_min(self, p0, p1, axes):
        """min over the segment of sum((q / axes)^2) - 1: a quadratic in the segment's t."""
        q0, w = self._q(p0), (p1 - p0) @ self.R
        A = np.sum((w / axes) ** 2, axis=-1)
        B = 2.0 * np.sum(q0 * w / axes**2, axis=-1)
        t = np.clip(np.divide(-B, 2.0 * A, out=np.zeros_like(A), where=A > 0), 0.0, 1.0)
        return np.sum(((q0 + t[..., None] * w) / axes) ** 2, axis=-1) - 1.0

    def segment_hits(self, x0, x1, margin: float = 0.0):
        """Exact: with no margin the quadratic test; else the grown ellipse (it contains the
        Minkowski sum) rules out most segments before the search."""
        p0, p1 = self._project(x0), self._project(x1)
        grown_axes = self.axes * (1.0 + margin / float(np.min(self.axes)))
        near = self._segment_c_min(p0, p1, grown_axes) <= 0.0
        if margin == 0.0 or not np.any(near):
            return near
        return near & (self.segment_clearance(x0, x1) <= margin)

    def grown(self, margin: float) -> Ellipse:
        """The ellipse scaled by 1 + margin / (smallest semi-axis), sensing axes alike: it
        contains the Minkowski sum with a ball of radius ``margin`` (its support function,
        at least the smallest semi-axis, grows by at least the margin), so avoiding it keeps
        the margin. Conservative along the longer axes; adding the margin to every axis
        would not contain the sum (a test shows it)."""
        scale = 1.0 + margin / float(np.min(self.axes))
        return Ellipse(
            self.center,
            self.axes * scale,
            self.angle,
            sensing_axes=self.sensing_axes * scale,
            dims=self.dims,
        )

    def __repr__(self):
        return (
            f"Ellipse(center={self.center.tolist()}, axes={self.axes.tolist()}, "
            f"angle={self.angle}, sensing_axes={self.sensing_axes.tolist()})"
        )


class FunctionObstacle(Obstacle):
    """An obstacle given by user callables c(x) and b(x) on the full state.

    Gradients default to central differences; ``clearance`` defaults to the first-order
    distance estimate c / ||grad c|| (exact to first order near the surface).
    """

    shape = "function"

    def __init__(
        self,
        c: Callable[[np.ndarray], float],
        b: Callable[[np.ndarray], float],
        n_x: int,
        grad_c: Callable | None = None,
        grad_b: Callable | None = None,
        clearance: Callable | None = None,
    ):
        self._cf, self._bf = c, b
        self._gc, self._gb, self._cl = grad_c, grad_b, clearance
        self.dims = tuple(range(int(n_x)))

    def spec(self) -> dict:
        return {"shape": "function", "c": repr(self._cf), "b": repr(self._bf)}

    @staticmethod
    def _pointwise(fun, x, out_shape=()):
        x = np.asarray(x, dtype=float)
        flat = x.reshape(-1, x.shape[-1])
        vals = np.array([np.asarray(fun(xi), dtype=float) for xi in flat])
        return vals.reshape(x.shape[:-1] + out_shape)

    @staticmethod
    def _fd(fun, x):
        x = np.asarray(x, dtype=float)
        grad = np.empty(x.shape)
        for i in range(x.shape[-1]):
            e = np.zeros(x.shape[-1])
            e[i] = FD_STEP
            grad[..., i] = (fun(x + e) - fun(x - e)) / (2 * FD_STEP)
        return grad

    def _c(self, x):
        return self._pointwise(self._cf, x)

    def _b(self, x):
        return self._pointwise(self._bf, x)

    def _grad_c(self, x):
        if self._gc is not None:
            return self._pointwise(self._gc, x, (x.shape[-1],))
        return self._fd(self._c, x)

    def _grad_b(self, x):
        if self._gb is not None:
            return self._pointwise(self._gb, x, (x.shape[-1],))
        return self._fd(self._b, x)

    def _clearance(self, x):
        if self._cl is not None:
            return self._pointwise(self._cl, x)
        return self._c(x) / np.maximum(np.linalg.norm(self._grad_c(x), axis=-1), 1e-12)

    def segment_clearance(self, x0, x1):
        """The smaller of the end points' clearances: c may be anything, so nothing between
        the samples is checked (the one shape for which collisions are sampled)."""
        return np.minimum(self.clearance(x0), self.clearance(x1))

    def grown(self, margin: float):
        if margin == 0.0:
            return self
        raise ScenarioError("a function obstacle cannot be grown by a body radius")

    def __repr__(self):
        return f"FunctionObstacle(c={self._cf!r}, b={self._bf!r})"


def path_clearance(obstacles: Sequence[Obstacle], x) -> float:
    """Smallest signed distance from the polygonal path through the states x (N, n_x) to
    the obstacles: every segment between two samples counts, not only the samples.

    Signed distance is 1-Lipschitz, so a segment whose end points have clearances e0, e1
    and length L stays above (e0 + e1 - L) / 2; only segments whose bound is below the
    samples' minimum are searched.
    """
    x = np.asarray(x, dtype=float)
    if not obstacles or len(x) == 0:
        return math.inf
    best = math.inf
    for ob in obstacles:
        e = ob.clearance(x)
        best = min(best, float(np.min(e)))
        if len(x) < 2:
            continue
        if isinstance(ob, Sphere):
            best = min(best, float(np.min(ob.segment_clearance(x[:-1], x[1:]))))
            continue
        length = np.linalg.norm(ob._project(x[1:]) - ob._project(x[:-1]), axis=-1)
        candidates = np.flatnonzero((e[:-1] + e[1:] - length) / 2.0 < best)
        if len(candidates):
            inner = ob.segment_clearance(x[candidates], x[candidates + 1])
            best = min(best, float(np.min(inner)))
    return best


def min_clearance(obstacles: Sequence[Obstacle], x) -> np.ndarray:
    """Signed distance to the nearest obstacle surface, shape x.shape[:-1] (inf if none)."""
    x = np.asarray(x, dtype=float)
    if not obstacles:
        return np.full(x.shape[:-1], np.inf)
    return np.min(np.stack([ob.clearance(x) for ob in obstacles]), axis=0)
