"""Perturbations of a run: what the controller sees, what pushes the plant, how wrong the
controller's model is, and how often and how late its control is applied.

Every stochastic perturbation is drawn before the run from streams keyed by the
perturbation's seed, the scene's name and the start's index (decision R2), so every
controller on a start meets the same noise and disturbance (paired comparisons), every
executor draws the same numbers, and a larger sigma scales the same draws (common random
numbers along a sweep). ``docs/robustness.md`` describes the models.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, fields

import numpy as np

from cdfbench.exceptions import ScenarioError

NOISE_KINDS = ("none", "gaussian", "uniform")
DISTURBANCE_KINDS = ("none", "gaussian", "uniform", "bias")
SCALE_KEY = {"gaussian": "sigma", "uniform": "bound", "bias": "bias"}  # in scenario files


def _steps(seconds: float, dt: float, what: str) -> int:
    """``seconds`` as a whole number of integration steps of ``dt`` (refused otherwise)."""
    steps = round(seconds / dt)
    if not math.isclose(steps * dt, seconds, rel_tol=1e-9, abs_tol=1e-12):
        raise ScenarioError(f"{what} = {seconds:g} s is not a whole number of steps dt = {dt:g} s")
    return int(steps)


@dataclass(frozen=True)
class Perturbation:
    """The perturbations of one scenario (the default: none, the nominal run).

    Attributes:
        noise: "gaussian" (``noise_scale`` the standard deviations) or "uniform" (the
            bounds of a uniform law on [-bound, bound]) noise added to the state the
            controller sees, one draw per integration step; the plant and the outcome
            checks keep the true state.
        noise_scale: one value for every state component, or one per component.
        disturbance: an additive term d in x' = f(x) + g(x) u + d, held over each
            integration step: "gaussian" or "uniform" draws (scale as above), or a
            constant "bias" (``disturbance_scale`` the vector).
        disturbance_scale: one value, or one per state component.
        damping: the controller's model has this multiple of the plant's damping
            (the Duffing oscillator's; 1: the true value).
        input_gain: the plant applies ``input_gain`` times the commanded input (the
            model assumes 1).
        control_period: seconds between control updates, held in between (zero-order
            hold); 0: every integration step. A multiple of ``dt``.
        control_delay: seconds from a control's computation to its application (the
            plant's input is 0, the built-in systems' equilibrium input, before the
            first arrives). A multiple of ``dt``.
        seed: the streams' seed (an integer >= 0).
    """

    noise: str = "none"
    noise_scale: tuple[float, ...] = ()
    disturbance: str = "none"
    disturbance_scale: tuple[float, ...] = ()
    damping: float = 1.0
    input_gain: float = 1.0
    control_period: float = 0.0
    control_delay: float = 0.0
    seed: int = 0

    def __post_init__(self):
        set_ = object.__setattr__
        for name in ("noise_scale", "disturbance_scale"):
            value = np.atleast_1d(np.asarray(getattr(self, name), dtype=float)).ravel()
            set_(self, name, tuple(float(v) for v in value))
        if self.noise not in NOISE_KINDS:
            raise ScenarioError(f"measurement_noise: kind must be one of {NOISE_KINDS}")
        if self.disturbance not in DISTURBANCE_KINDS:
            raise ScenarioError(f"disturbance: kind must be one of {DISTURBANCE_KINDS}")
        for name, kind in (("noise_scale", self.noise), ("disturbance_scale", self.disturbance)):
            scale = getattr(self, name)
            if kind != "none" and not scale:
                raise ScenarioError(f"{name}: needs a value for {kind!r}")
            if not all(math.isfinite(v) for v in scale):
                raise ScenarioError(f"{name}: must be finite")
            if kind in ("gaussian", "uniform") and any(v < 0 for v in scale):
                raise ScenarioError(f"{name}: a {kind} scale must be >= 0")
        for name in ("damping", "input_gain"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ScenarioError(f"model_error.{name} must be a finite number > 0, got {value}")
        for name in ("control_period", "control_delay"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ScenarioError(f"{name} must be a finite number >= 0, got {value}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ScenarioError(f"perturbation_seed must be an integer >= 0, got {self.seed!r}")

    @property
    def is_nominal(self) -> bool:
        return self == NOMINAL

    def spec(self) -> dict:
        """The scenario-file form (only what differs from the nominal)."""
        out = {}
        for table, kind, scale in (
            ("measurement_noise", self.noise, self.noise_scale),
            ("disturbance", self.disturbance, self.disturbance_scale),
        ):
            if kind != "none":
                out[table] = {"kind": kind, SCALE_KEY[kind]: list(scale)}
        error = {n: getattr(self, n) for n in ("damping", "input_gain") if getattr(self, n) != 1}
        if error:
            out["model_error"] = error
        for name in ("control_period", "control_delay"):
            if getattr(self, name) != 0.0:
                out[name] = getattr(self, name)
        if self.seed != 0:
            out["perturbation_seed"] = self.seed
        return out

    def check(self, n_x: int, dt: float, system_name: str, has_damping: bool,
              horizon: float = math.inf) -> None:  # fmt: skip
        """Sizes against the system, periods against ``dt`` and the horizon (ScenarioError)."""
        for name in ("noise_scale", "disturbance_scale"):
            size = len(getattr(self, name))
            if size not in (0, 1, n_x):
                raise ScenarioError(f"{name}: has {size} entries, {system_name} has {n_x} states")
        if self.damping != 1.0 and not has_damping:
            raise ScenarioError(f"model_error.damping: {system_name} has no damping")
        for name in ("control_period", "control_delay"):
            if getattr(self, name) > horizon:
                raise ScenarioError(f"{name} = {getattr(self, name):g} s is over the horizon")
        self.period_steps(dt)
        self.delay_steps(dt)

    def period_steps(self, dt: float) -> int:
        """Integration steps per control update (1: every step)."""
        if self.control_period == 0.0:
            return 1
        return max(1, _steps(self.control_period, dt, "control_period"))

    def delay_steps(self, dt: float) -> int:
        return _steps(self.control_delay, dt, "control_delay")

    def streams(self, scene: str, start: int, n_steps: int, n_x: int):
        """(noise, disturbance): (n_steps, n_x) arrays, one row per integration step, or
        None where that perturbation is off. Draws of ``default_rng`` on the seed
        sequence [seed, crc32(scene), start, 0] (noise) and [..., 1] (disturbance)."""
        key = [self.seed, zlib.crc32(scene.encode()), start]
        return (
            _draw(self.noise, self.noise_scale, key + [0], n_steps, n_x),
            _draw(self.disturbance, self.disturbance_scale, key + [1], n_steps, n_x),
        )


def _draw(kind: str, scale: tuple[float, ...], key: list[int], n_steps: int, n_x: int):
    if kind == "none":
        return None
    s = np.broadcast_to(np.asarray(scale, dtype=float), (n_x,))
    if kind == "bias":
        return np.broadcast_to(s, (n_steps, n_x)).copy()
    rng = np.random.default_rng(key)
    if kind == "gaussian":
        return rng.standard_normal((n_steps, n_x)) * s
    return rng.uniform(-1.0, 1.0, (n_steps, n_x)) * s


NOMINAL = Perturbation()
FIELD_NAMES = tuple(f.name for f in fields(Perturbation))

__all__ = ["DISTURBANCE_KINDS", "NOISE_KINDS", "NOMINAL", "Perturbation"]
