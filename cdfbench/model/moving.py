"""A moving obstacle: a circle or ellipse whose centre follows a :class:`Motion`.

Its functions (c, b, their gradients, clearance) are those of the shape where it is at
t = 0; ``at(t)`` is the shape where it is at t, which is what a controller that treats the
obstacles as static sees at each step (the "frozen" reading). Collisions are tested on the
relative motion: over a step the robot goes x0 -> x1 and the centre c0 -> c1, so the
robot's position relative to the centre runs along the segment (x0 - c0) -> (x1 - c1), and
the shape's exact segment test on that segment is exact whenever the centre moves linearly
over the step (constant velocity always; waypoints but at a step that turns a corner; a
sinusoid to O(dt^2 a omega^2)). For a circle this is the quadratic in time of the issue:
|r0 + s (r1 - r0)|^2 = R^2.
"""

from __future__ import annotations

import copy

import numpy as np

from cdfbench.exceptions import ScenarioError
from cdfbench.model.motion import Motion, motion_from_spec
from cdfbench.model.obstacles import Ellipse, Obstacle, Sphere


def shifted(shape: Obstacle, offset: np.ndarray) -> Obstacle:
    """``shape`` translated by ``offset`` (its coordinates; finite, as a checked motion's)."""
    if type(shape) is Sphere:  # a snapshot a step: a copy, not checked again (25 us less)
        moved = copy.copy(shape)
        moved.center = shape.center + offset
        return moved
    if isinstance(shape, Sphere):
        return Sphere(shape.center + offset, shape.radius, shape.sensing_radius, shape.dims)
    return Ellipse(shape.center + offset, shape.axes, shape.angle,
                   sensing_axes=shape.sensing_axes, dims=shape.dims)  # fmt: skip


class Moving(Obstacle):
    """``shape`` (a circle, sphere or ellipse, where it is at t = 0) moving by ``motion``."""

    def __init__(self, shape: Obstacle, motion: Motion | dict):
        if type(shape) not in (Sphere, Ellipse):
            raise ScenarioError(f"only circles, spheres and ellipses can move, not {shape!r}")
        self.shape = shape
        self.motion = motion_from_spec(motion, len(shape.dims))
        self.dims = shape.dims

    @property
    def kind(self) -> str:
        return type(self.shape).shape

    def at(self, t: float) -> Obstacle:
        return shifted(self.shape, self.motion.offset(t))

    def spec(self) -> dict:
        return {**self.shape.spec(), "motion": self.motion.spec()}

    def grown(self, margin: float) -> Moving:
        return Moving(self.shape.grown(margin), self.motion)

    # the t = 0 pose: what code that knows no time sees
    def _c(self, p):
        return self.shape._c(p)

    def _b(self, p):
        return self.shape._b(p)

    def _grad_c(self, p):
        return self.shape._grad_c(p)

    def _grad_b(self, p):
        return self.shape._grad_b(p)

    def _clearance(self, p):
        return self.shape._clearance(p)

    def moving_segment_clearance(self, x0, x1, t0: float, t1: float) -> float:
        """The smallest signed distance between the robot on x0 -> x1 and the obstacle
        moving from its pose at t0 to its pose at t1 over the same interval."""
        relative0 = self._relative(x0, t0)
        relative1 = self._relative(x1, t1)
        return float(self.shape.segment_clearance(relative0, relative1))

    def _relative(self, x, t):
        x = np.array(x, dtype=float)
        x[..., list(self.dims)] -= self.motion.offset(t)
        return x

    def __repr__(self):
        return f"Moving({self.shape!r}, {self.motion!r})"


def at_time(obstacle: Obstacle, t: float) -> Obstacle:
    """Where ``obstacle`` is at ``t`` (a static obstacle: itself)."""
    return obstacle.at(t) if isinstance(obstacle, Moving) else obstacle


def segment_clearance_at(obstacle: Obstacle, x0, x1, t0: float, t1: float) -> float:
    """The smallest signed distance between the robot on x0 -> x1 over [t0, t1] and the
    obstacle (moving or not) over the same interval."""
    if isinstance(obstacle, Moving):
        return obstacle.moving_segment_clearance(x0, x1, t0, t1)
    return float(obstacle.segment_clearance(x0, x1))


def in_frames(obstacles, x, t) -> list[tuple[Obstacle, np.ndarray]]:
    """Each obstacle as a static shape with the states ``x`` (N, n_x) at times ``t`` (N,)
    relative to it: a moving obstacle's shape at its t = 0 pose with every state shifted
    back by the obstacle's offset at its time (the polyline through them is the relative
    path, exact under linear motion between samples); a static one with ``x`` itself."""
    x = np.asarray(x, dtype=float)
    pairs = []
    for ob in obstacles:
        if isinstance(ob, Moving):
            relative = x.copy()
            offsets = np.array([ob.motion.offset(float(s)) for s in t]).reshape(len(x), -1)
            relative[:, list(ob.dims)] -= offsets
            pairs.append((ob.shape, relative))
        else:
            pairs.append((ob, x))
    return pairs


__all__ = ["Moving", "at_time", "in_frames", "segment_clearance_at", "shifted"]
