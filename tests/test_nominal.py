"""QP-CDF's nominal: u = u_nom in free space, and outcomes that do not depend on the frame."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cdfbench import QPCDF, Scenario, SingleIntegrator, Sphere, make_controller, rollout
from cdfbench.bench.suites.random_obstacles import random_scenarios


def free_space():
    """One far obstacle: its sensing ring never reaches the states tried."""
    return Scenario(
        name="free",
        system=SingleIntegrator(2),
        target=(0.0, 0.0),
        initial_states=((10.0, 0.0),),
        obstacles=(Sphere((50.0, 50.0), 0.5, 1.0),),
    )


PATHS = {  # how the step is solved: compiled, the general exact path, qpsolvers
    "compiled": ("cdf_exact", False),
    "general": ("cdf_exact", True),
    "piqp": ("piqp", False),
    "clarabel": ("clarabel", False),
}
SETTINGS = {
    "piqp": {"eps_abs": 1e-12, "eps_rel": 1e-12},
    "clarabel": {"tol_gap_abs": 1e-12, "tol_gap_rel": 1e-12, "tol_feas": 1e-12},
}


def controller(path, **params):
    solver, general = PATHS[path]
    ctrl = QPCDF(solver, nominal="lqr", eta=0.05, solver_settings=SETTINGS.get(solver), **params)
    ctrl.reset(free_space())
    if general:
        ctrl._fast = ctrl._kernel = None
    return ctrl


@pytest.mark.parametrize("path", PATHS)
def test_free_space_control_is_the_nominal(path):
    ctrl = controller(path)
    for x in ([1.0, 0.0], [0.0, -1.0], [-0.6, 0.8], [1.5, 1.2]):
        u, info = ctrl.control(0.0, np.array(x))
        assert info.qp_status.value == "optimal"
        tolerance = 1e-9 if PATHS[path][0] == "cdf_exact" else 1e-6  # interior point: ~1e-8
        assert np.max(np.abs(u - ctrl.lqr(np.array(x)))) < tolerance, (x, u)


def test_first_block_variant_bends_the_nominal():
    """The earlier form (only u^0 tracks u_nom) gives (-0.75, 0.25) one unit from the goal,
    where the LQR asks (-1, 0): the variant is kept, the default is "all"."""
    ctrl = controller("compiled", nominal_blocks="first")
    u, _ = ctrl.control(0.0, np.array([1.0, 0.0]))
    assert u == pytest.approx([-0.75, 0.25], abs=1e-5)
    assert QPCDF("cdf_exact").nominal_blocks == "all"


def transformed(scenario, M, name):
    """The scene mapped by the orthogonal M: obstacles, target and starts."""
    return dataclasses.replace(
        scenario,
        name=name,
        target=M @ scenario.target,
        initial_states=tuple(M @ x for x in scenario.initial_states),
        obstacles=[Sphere(M @ o.center, o.radius, o.sensing_radius) for o in scenario.obstacles],
    )


def rotation(degrees):
    a = np.deg2rad(degrees)
    return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])


# the symmetries of the input box |u_i| <= 2 and of the axis-aligned differences z_j
BOX_SYMMETRIES = {
    "rot90": rotation(90),
    "rot180": rotation(180),
    "rot270": rotation(270),
    "swap": np.array([[0.0, 1.0], [1.0, 0.0]]),
    "flip_x": np.diag([-1.0, 1.0]),
}
SOLVER = {"qp_cdf": "cdf_exact", "clf_cbf_qp": "cbf_exact", "grad_rho": None}


def outcomes(scenario, name):
    runs = []
    for x0 in scenario.initial_states:
        ctrl = make_controller(name, scenario, solver=SOLVER[name])
        traj = rollout(scenario, ctrl, x0)
        runs.append((traj.status, traj.t[-1]))
    return runs


@pytest.fixture(scope="module")
def field():
    return random_scenarios(0, n_fields=1, systems=("single_integrator",))[0]


@pytest.mark.parametrize("name", SOLVER)
@pytest.mark.parametrize("symmetry", BOX_SYMMETRIES)
def test_outcomes_are_invariant_under_the_box_symmetries(field, name, symmetry):
    reference = outcomes(field, name)
    moved = outcomes(transformed(field, BOX_SYMMETRIES[symmetry], symmetry), name)
    for (status, t), (status_m, t_m) in zip(reference, moved):
        assert status_m == status
        assert t_m == pytest.approx(t, rel=1e-6)


@pytest.mark.parametrize("name", SOLVER)
def test_outcomes_survive_an_arbitrary_rotation(field, name):
    """30 degrees: the box turns with the frame, so times move; the outcomes stay."""
    reference = outcomes(field, name)
    moved = outcomes(transformed(field, rotation(30), "rot30"), name)
    assert [s for s, _ in moved] == [s for s, _ in reference]
