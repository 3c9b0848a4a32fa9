"""The controllers with the time term of moving obstacles (issue 33, decision H23): each
term checked against a finite difference in time of the snapshots, the controls against
the rows they were solved under, the static case against the frozen parent, and the
pairing (the variant runs with its parent's parameters)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from baselines import cbf_qp_law
from cdfbench.controllers import make_controller
from cdfbench.controllers.registry import CONTROLLERS
from cdfbench.exceptions import ControllerError
from cdfbench.model.density import Density, compute_cdf_row_terms
from cdfbench.model.moving import Moving
from cdfbench.model.obstacles import Ellipse, Sphere
from cdfbench.model.scenario import Scenario
from cdfbench.model.systems import DoubleIntegrator, SingleIntegrator
from cdfbench.sim.rollout import rollout

PAIRS = {"qp_cdf_tv": "qp_cdf", "clf_cbf_qp_tv": "clf_cbf_qp", "grad_rho_tv": "grad_rho"}
SOLVER = {
    "qp_cdf": "cdf_exact",
    "clf_cbf_qp": "cbf_exact",
    "grad_rho": None,
    "mpc_cbf": "mpc_exact",
}


def _scene(obstacles, **options) -> Scenario:
    return Scenario(name="moving", system=SingleIntegrator(2), target=[10.0, 0.0],
                    initial_states=[np.array([0.0, 0.2])], obstacles=obstacles,
                    **{"horizon": 20.0, **options})  # fmt: skip


def _crossing() -> Scenario:
    """Two circles crossing the line to the goal, one with a sensing ring the robot is in."""
    straight = {"kind": "constant_velocity", "velocity": [0.2, 0.9]}
    swing = {"kind": "sinusoid", "amplitude": [0.3, -1.0], "omega": 0.8, "phase": 0.3}
    return _scene([Moving(Sphere([3.0, -1.6], 0.8, 1.8), straight),
                   Moving(Sphere([4.0, 2.5], 0.6, 1.4), swing)])  # fmt: skip


def _make(name, scene, solver=None):
    parent = CONTROLLERS[name].spec.time_term_of or name
    return make_controller(name, scene, solver or SOLVER[parent])


def test_the_snapshot_carries_each_obstacles_velocity_in_state_coordinates():
    scene = _crossing()
    snapshot = scene.at(1.3)
    assert scene.obstacle_velocities is None
    for ob, w in zip(scene.obstacles, snapshot.obstacle_velocities, strict=True):
        h = 1e-6
        rate = (ob.motion.offset(1.3 + h) - ob.motion.offset(1.3 - h)) / (2 * h)
        np.testing.assert_allclose(w, rate, atol=1e-6)


@pytest.mark.parametrize("solver", ["cbf_exact", "piqp"])
def test_the_cbf_rows_time_term_is_the_barriers_rate_in_time(solver):
    """Row rhs with the term minus the frozen one = dh_k/dt at fixed x, by central
    differences of the snapshots' barriers."""
    scene, t, h = _crossing(), 1.1, 1e-5
    x = np.array([2.8, 0.3])
    rows = {}
    for name in ("clf_cbf_qp", "clf_cbf_qp_tv"):
        controller = _make(name, scene.at(t), solver)
        controller.reset(scene.at(t))
        problem, _ = controller.build_qp(t, x)
        rows[name] = problem.h[1:3]
        if solver == "cbf_exact":  # the compiled rows of the same law
            H, q, G, rhs, _ = controller._small
            cbf_qp_law.clf_cbf_rows(x, controller._law, H, q, G, rhs)
            np.testing.assert_allclose(rhs[1:3], problem.h[1:3], rtol=1e-12, atol=1e-12)
    rate = [(scene.at(t + h).obstacles[k].c(x) - scene.at(t - h).obstacles[k].c(x)) / (2 * h)
            for k in range(2)]  # fmt: skip
    np.testing.assert_allclose(rows["clf_cbf_qp_tv"] - rows["clf_cbf_qp"], rate, rtol=1e-6)
    assert np.all(np.abs(rate) > 0.1)  # the term is there to see


def test_the_density_rows_time_term_is_the_rate_of_log_rho_at_every_point():
    """b (frozen) - b (time term) = d/dt log rho(z_j, t) at each of the n + 1 points, in the
    compiled rows; the general rows (an ellipse) likewise."""
    scene, t, h = _crossing(), 1.1, 1e-6
    x = np.array([2.9, 0.25])
    frozen, timed = (_make(n, scene.at(t)) for n in ("qp_cdf", "qp_cdf_tv"))
    for controller in (frozen, timed):
        controller.reset(scene.at(t))
        assert controller._law is not None  # the compiled rows
    _, b0, active = frozen.compute_rows(x)
    _, b1, _ = timed.compute_rows(x)
    points = np.vstack([x, x + frozen.eps * np.eye(2)])

    def log_rho(s, z):
        obstacles = scene.at(s).grown_obstacles
        return Density(obstacles, frozen.target, frozen.P_V, frozen.alpha).log_rho(z)

    rate = [(log_rho(t + h, z) - log_rho(t - h, z)) / (2 * h) for z in points]
    assert active.all() and np.min(np.abs(rate)) > 1e-3
    np.testing.assert_allclose(b0 - b1, rate, rtol=1e-5)
    # the general rows: an ellipse, so the compiled rows do not serve
    ellipse = _scene([Moving(Ellipse([3.5, -1.2], [1.0, 0.6], 0.4, sensing_axes=[2.0, 1.6]),
                             {"kind": "constant_velocity", "velocity": [-0.5, 0.8]})])  # fmt: skip
    shape = ellipse.at(t).obstacles[0]
    x = shape.center + np.array([0.3, 0.9])
    assert shape.c(x) > 0 > shape.b(x)  # in its sensing ring
    density = Density(ellipse.at(t).grown_obstacles, [10.0, 0.0], np.eye(2), 0.3)
    velocities = ellipse.at(t).obstacle_velocities
    d1 = compute_cdf_row_terms(ellipse.system, density, x, velocities)[0]
    d0 = compute_cdf_row_terms(ellipse.system, density, x)[0]

    def log_rho_e(s):
        return Density(ellipse.at(s).grown_obstacles, [10.0, 0.0], np.eye(2), 0.3).log_rho(x)

    rate = (log_rho_e(t + h) - log_rho_e(t - h)) / (2 * h)
    assert abs(rate) > 1e-3
    np.testing.assert_allclose(d1 - d0, rate, rtol=1e-5)


@pytest.mark.parametrize("name", ["qp_cdf_tv", "clf_cbf_qp_tv"])
def test_a_control_with_the_time_term_satisfies_the_rows_it_was_solved_under(name):
    scene = _crossing()
    for t, x in [(0.5, [2.5, 0.4]), (1.1, [2.9, 0.25]), (2.0, [2.2, 0.9])]:
        snapshot = scene.at(t)
        controller = _make(name, snapshot)
        controller.reset(snapshot)
        x = np.array(x)
        u, info = controller.control(t, x)
        assert info.qp_status == "optimal"
        problem, _ = controller.build_qp(t, x)
        w = controller.last_solution if name == "clf_cbf_qp_tv" else None
        if w is not None:
            assert np.max(problem.G @ w - problem.h) <= 1e-7
        else:  # QP-CDF: the rows a_j . u^j >= b_j at the blocks the exact solver returned
            A, b, active = controller.compute_rows(x)
            U = controller._work[0][0]
            slack = np.einsum("jm,jm->j", A, U) - b
            assert active.all() and np.min(slack) >= -1e-7


@pytest.mark.parametrize("name", list(PAIRS))
def test_on_a_static_scene_the_time_term_changes_nothing(name):
    scene = _scene([Sphere([4.0, 0.1], 1.0, 2.0), Sphere([7.0, -0.8], 0.7, 1.5)])
    runs = [rollout(scene, _make(n, scene), scene.initial_states[0]) for n in (name, PAIRS[name])]
    assert runs[0].status == runs[1].status
    np.testing.assert_array_equal(runs[0].x, runs[1].x)


@pytest.mark.parametrize("name", list(PAIRS))
def test_a_variant_is_tuned_as_its_parent(name, tmp_path):
    from cdfbench.studies.robustness import load_tuned

    parent = PAIRS[name]
    key = "gamma" if parent == "clf_cbf_qp" else "alpha"
    assert CONTROLLERS[name].spec.time_term_of == parent and CONTROLLERS[name].time_term
    path = tmp_path / "tuned.toml"
    path.write_text(f"[single_integrator.{parent}]\n{key} = 3.5\n")
    assert load_tuned(path, "single_integrator")[name] == {key: 3.5}
    path.write_text(f"[single_integrator.{parent}]\n{key} = 3.5\n"
                    f"[single_integrator.{name}]\n{key} = 1.5\n")  # fmt: skip
    assert load_tuned(path, "single_integrator")[name] == {key: 1.5}
    scene = _scene([], controllers={parent: {key: 2.5}})
    assert getattr(_make(name, scene), key) == 2.5  # a scenario file's overrides of the parent


@pytest.mark.parametrize("name", ["clf_cbf_qp", "qp_cdf", "mpc_cbf"])
def test_an_obstacle_that_rams_the_robot_hits_the_frozen_reading_not_the_time_term(name):
    """A circle comes down the line to the goal at half the robot's speed bound: a filter
    that sees it static lets the robot wait at its boundary and is hit; with the time term
    the barrier's rate is in the rows and the robot keeps clear. (grad rho, with its large
    gain, backs away in either reading.)"""
    towards = {"kind": "constant_velocity", "velocity": [-1.0, 0.0]}
    ram = Moving(Sphere([3.0, 0.0], 1.0, 2.5), towards)
    scene = dataclasses.replace(_scene([ram], horizon=6.0), initial_states=(np.zeros(2),))
    frozen = rollout(scene, _make(name, scene), scene.initial_states[0])
    timed = rollout(scene, _make(name + "_tv", scene), scene.initial_states[0])
    assert frozen.status == "collision"
    assert timed.status != "collision"


def test_the_grad_rho_feed_forward_is_the_same_in_the_compiled_and_the_general_step():
    from baselines.density_gradient_law import grad_rho_step
    from cdfbench.model.density import bump

    snapshot = _crossing().at(1.1)
    controller = _make("grad_rho_tv", snapshot)
    controller.reset(snapshot)
    rng = np.random.default_rng(3)
    seen = 0
    for x in rng.uniform([1.5, -1.5], [5.0, 1.5], (200, 2)):
        if any(ob.c(x) <= 0 for ob in controller.density.obstacles):
            continue
        u = np.empty(2)
        grad_rho_step(x, *controller._compiled, u)

        def rescaled(v):
            return v * min(1.0, controller.u_bound / np.max(np.abs(v)))

        expected = rescaled(controller.k * controller.density.grad_rho(x))
        for ob, w in zip(controller.density.obstacles, controller._velocities, strict=True):
            expected = expected + (1.0 - bump(ob, x)) * w
        expected = rescaled(expected)
        np.testing.assert_allclose(u, expected, rtol=1e-9, atol=1e-12)
        seen += bool(np.any([bump(ob, x) < 1 for ob in controller.density.obstacles]))
    assert seen > 20  # many points in a sensing ring, where the feed-forward acts


def test_qp_cdf_time_term_refuses_the_velocity_aware_obstacle_functions_in_a_moving_scene():
    ob = Moving(Sphere([3.0, 0.0], 1.0, 2.0), {"kind": "constant_velocity", "velocity": [-1, 0]})
    scene = Scenario(name="di", system=DoubleIntegrator(2), target=[10.0, 0.0, 0.0, 0.0],
                     initial_states=[np.zeros(4)], obstacles=[ob])  # fmt: skip
    controller = make_controller("qp_cdf_tv", scene, "cdf_exact")
    with pytest.raises(ControllerError, match="position obstacle functions"):
        controller.reset(scene.at(0.5))
    trajectory = rollout(scene, controller, scene.initial_states[0])
    assert trajectory.status == "error" and "position obstacle functions" in trajectory.message


@pytest.mark.parametrize("solver", ["cbf_exact", "piqp"])
def test_the_hocbf_row_with_the_time_term_is_psi1_rate_plus_gamma2_psi1(solver):
    """On the double integrator, with a circle moving at constant w: for a control u, the
    row's rhs + 2 (p - o).u = psi_1' + gamma2 psi_1 with psi_1 = h' + gamma1 h and h' the
    total rate in time (central differences along the motion and the flow)."""
    w = np.array([-0.7, 0.4])
    ob = Moving(Sphere([3.0, 0.5], 1.0, 2.0), {"kind": "constant_velocity", "velocity": list(w)})
    scene = Scenario(name="di", system=DoubleIntegrator(2), target=[10.0, 0.0, 0.0, 0.0],
                     initial_states=[np.zeros(4)], obstacles=[ob])  # fmt: skip
    t, x, u, dt = 0.8, np.array([0.9, -0.2, 1.1, 0.3]), np.array([0.4, -0.9]), 1e-5
    controller = make_controller("hocbf_tv", scene, solver)
    controller.reset(scene.at(t))
    problem, _ = controller.build_qp(t, x)
    g1, g2 = controller.gamma1, controller.gamma2

    def h(s, state):
        d = state[:2] - scene.at(s).obstacles[0].center
        return d @ d - 1.0

    def psi1(s, state):
        rate = (h(s + dt, state + dt * np.r_[state[2:], 0, 0]) -
                h(s - dt, state - dt * np.r_[state[2:], 0, 0])) / (2 * dt)  # fmt: skip
        return rate + g1 * h(s, state)

    flow = np.r_[x[2:], u]
    rate = (psi1(t + dt, x + dt * flow) - psi1(t - dt, x - dt * flow)) / (2 * dt)
    lhs = problem.h[1] - problem.G[1, :2] @ u  # rhs - (-2 d).u
    np.testing.assert_allclose(lhs, rate + g2 * psi1(t, x), rtol=1e-4)
    if solver == "cbf_exact":
        H, q, G, rhs, _ = controller._small
        cbf_qp_law.hocbf_rows(x, controller._law, H, q, G, rhs)
        np.testing.assert_allclose(rhs[1], problem.h[1], rtol=1e-12)


@pytest.mark.parametrize("system", ["single_integrator", "double_integrator"])
def test_mpc_cbf_predicting_the_obstacles_solves_the_same_qp_compiled_and_through_qpsolvers(
    system,
):
    """mpc_cbf_tv's compiled rows (each circle where its velocity takes it at every
    predicted step) against the Python rows of the same QP solved by quadprog; and the
    prediction's rows differ from the frozen ones by exactly the shifted circles'."""
    import qpsolvers

    from cdfbench.model.systems import DoubleIntegrator

    sys_ = SingleIntegrator(2) if system == "single_integrator" else DoubleIntegrator(2)
    pad = [0.0] * (sys_.n_x - 2)
    towards = {"kind": "constant_velocity", "velocity": [0.0, 0.5]}
    scene = Scenario(name="mpc", system=sys_, target=[10.0, 0.0, *pad],
                     initial_states=[np.array([0.0, 0.2, *pad])],
                     obstacles=[Moving(Sphere([4.0, -0.5], 1.0, 1.8), towards)])  # fmt: skip
    t = 0.6
    snapshot = scene.at(t)
    x = np.array([0.8, 0.1, *([0.3, 0.0] if pad else [])])
    exact = make_controller("mpc_cbf_tv", scene, "mpc_exact")
    exact.reset(scene.at(0.0))
    exact.follow(snapshot)
    exact.eta = 0.0
    u, info = exact.control(t, x)
    reference = make_controller("mpc_cbf_tv", scene, "quadprog")
    reference.reset(snapshot)
    reference.eta = 0.0
    problem, _ = reference.build_qp(t, x)
    assert info.qp_status == "optimal"
    theirs = qpsolvers.solve_problem(problem, solver="quadprog")
    inputs = exact.horizon * exact.n_u
    np.testing.assert_allclose(exact._work.solver.w[:inputs], theirs.x[:inputs], atol=1e-8)
    frozen = make_controller("mpc_cbf", scene, "quadprog")
    frozen.reset(snapshot)
    assert not np.allclose(frozen.build_qp(t, x)[0].h, problem.h)  # the prediction acts
