"""Control-affine systems x' = f(x) + g(x) u and the divergence terms a CDF needs."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

FD_STEP = 1e-6  # central-difference step for systems given only by f and g


class ControlAffineSystem:
    """Base class of every system: subclasses give ``f`` and ``g``.

    The CDF constraint needs ``div f`` and ``div g_i``. Subclasses with closed forms
    override :meth:`div_f`, :meth:`div_g` and :meth:`jacobians`; the defaults here use
    central finite differences, so a user system needs only ``f`` and ``g``.

    Attributes:
        name: registry name.
        n_x: state dimension.
        n_u: input dimension.
        goal_dims: state coordinates compared with the target (all of them, unless
            the system has coordinates the goal ignores, such as a heading angle).
    """

    name: str = "system"
    goal_is_position: bool = False  # the goal coordinates are a position (a body can have a radius)
    # the plane a law drives it through (the car's, the bicycle's): controllers are designed
    # on this model and their planar velocity mapped to the inputs; None: controlled directly
    planar_model: ControlAffineSystem | None = None
    # the law that maps a planar controller's velocity to its inputs, as "module:Class" (the
    # registry imports it: the model names no controller); None: controlled directly
    drive_law: str | None = None
    # a row of the study (cdfbench.studies.study), run on the random planar fields
    in_study: bool = False
    # the headings a random field starts it at: "facing" the goal, or "random" ones
    field_headings: str = "facing"
    n_x: int
    n_u: int

    @property
    def goal_dims(self) -> tuple[int, ...]:
        return tuple(range(self.n_x))

    @property
    def position_dims(self) -> tuple[int, ...]:
        """The coordinates of the position: paths, speeds, plots and obstacles' plane. The
        goal's coordinates unless the goal also fixes a velocity (the double integrator)."""
        return self.goal_dims

    def batched_plant(self, input_gain: float):
        """The record of this system's compiled dynamics for the batched loop
        (:mod:`cdfbench.model.batched`), the plant applying ``input_gain`` times the
        input; None: runs one start at a time only."""
        return None

    def field_state(self, position, heading: float) -> np.ndarray:
        """Its start at a planar ``position`` of a random field: the position on
        :attr:`position_dims`, at rest (zeros elsewhere). A system with a heading
        coordinate puts ``heading`` there (overridden)."""
        if len(self.position_dims) != len(position):
            raise ValueError(
                f"{self.name} has {len(self.position_dims)} position coordinates, "
                f"a planar field {len(position)}"
            )
        state = np.zeros(self.n_x)
        state[list(self.position_dims)] = position
        return state

    def field_target(self, goal) -> tuple[float, ...]:
        """Its target for a planar ``goal``: the goal on the position coordinates of
        :attr:`goal_dims`, zero on the others (the double integrator's velocity)."""
        where = dict(zip(self.position_dims, goal))
        return tuple(float(where.get(d, 0.0)) for d in self.goal_dims)

    def spec(self) -> dict:
        """Name and parameters, as in a scenario file's [system] table."""
        return {"name": self.name}

    def f(self, x: np.ndarray) -> np.ndarray:
        """Drift, shape (n_x,)."""
        raise NotImplementedError

    def g(self, x: np.ndarray) -> np.ndarray:
        """Input matrix, shape (n_x, n_u)."""
        raise NotImplementedError

    def dynamics(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        return self.f(x) + self.g(x) @ u

    def project(self, x: np.ndarray) -> np.ndarray:
        """The state after the plant's hard limits (a steering stop); x itself for most."""
        return x

    def state_problem(self, x: np.ndarray) -> str:
        """Why ``x`` is not a state the system can be in ("" if it is)."""
        return ""

    def div_f(self, x: np.ndarray) -> float:
        """Divergence of the drift at x (central differences)."""
        x = np.asarray(x, dtype=float)
        total = 0.0
        for i in range(self.n_x):
            e = np.zeros(self.n_x)
            e[i] = FD_STEP
            total += (self.f(x + e)[i] - self.f(x - e)[i]) / (2 * FD_STEP)
        return float(total)

    def div_g(self, x: np.ndarray) -> np.ndarray:
        """Divergence of each input column g_i at x, shape (n_u,) (central differences)."""
        x = np.asarray(x, dtype=float)
        total = np.zeros(self.n_u)
        for i in range(self.n_x):
            e = np.zeros(self.n_x)
            e[i] = FD_STEP
            total += (self.g(x + e)[i] - self.g(x - e)[i]) / (2 * FD_STEP)
        return total

    def jacobians(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Linearisation (A, B) of f + g u at (x, u), by central differences."""
        x = np.asarray(x, dtype=float)
        u = np.asarray(u, dtype=float)
        A = np.empty((self.n_x, self.n_x))
        for i in range(self.n_x):
            e = np.zeros(self.n_x)
            e[i] = FD_STEP
            A[:, i] = (self.dynamics(x + e, u) - self.dynamics(x - e, u)) / (2 * FD_STEP)
        return A, self.g(x)

    def equilibrium_input(self, x: np.ndarray, tol: float = 1e-8) -> np.ndarray:
        """The input u_eq with f(x) + g(x) u_eq = 0; raises if x cannot be held."""
        from cdfbench.exceptions import ScenarioError

        g = self.g(x)
        u_eq, *_ = np.linalg.lstsq(g, -self.f(x), rcond=None)
        residual = np.linalg.norm(self.f(x) + g @ u_eq)
        if residual > tol * max(1.0, np.linalg.norm(self.f(x))):
            raise ScenarioError(
                f"target {list(map(float, x))} is not an equilibrium of {self.name} for any "
                f"constant input (residual {residual:.3g}); the local LQR needs one"
            )
        return u_eq

    def __repr__(self) -> str:
        return f"{type(self).__name__}(n_x={self.n_x}, n_u={self.n_u})"


class UserSystem(ControlAffineSystem):
    """A system given only by callables f(x) and g(x); divergences by finite differences.

    Example:
        >>> sys = UserSystem(lambda x: -x, lambda x: np.eye(2), n_x=2, n_u=2)
    """

    def __init__(
        self,
        f: Callable[[np.ndarray], np.ndarray],
        g: Callable[[np.ndarray], np.ndarray],
        n_x: int,
        n_u: int,
        name: str = "user",
    ):
        self._f, self._g = f, g
        self.n_x, self.n_u, self.name = int(n_x), int(n_u), name

    def f(self, x):
        return np.asarray(self._f(x), dtype=float).reshape(self.n_x)

    def g(self, x):
        return np.asarray(self._g(x), dtype=float).reshape(self.n_x, self.n_u)
