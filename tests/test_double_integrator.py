"""The double integrator and its controllers: dynamics, the random suite, QP-CDF's compiled
rows, the HOCBF and MPC-CBF rows on hand cases, and the batched path."""

from __future__ import annotations

import numpy as np
import pytest
from test_batch import assert_same_run

from cdfbench import Scenario, Sphere, make_controller, rollout
from cdfbench.bench.suites.random_obstacles import random_scenarios
from cdfbench.controllers import NotApplicable
from cdfbench.model.density import compute_cdf_row_terms
from cdfbench.model.systems import DoubleIntegrator
from cdfbench.sim.batch import rollout_batch
from cdfbench.sim.metrics import trajectory_metrics


def field(seed=100, starts=3):
    return random_scenarios(seed, n_fields=1, n_starts=starts, systems=("double_integrator",))[0]


def free_states(scenario, count, seed=0):
    rng = np.random.default_rng(seed)
    states = []
    while len(states) < count:
        x = np.r_[rng.uniform([0.0, -3.0], [10.0, 3.0]), rng.uniform(-1.5, 1.5, 2)]
        if all(ob.c(x) > 0.05 for ob in scenario.obstacles):
            states.append(x)
    return states


def reset(name, scenario, **params):
    controller = make_controller(name, scenario, **params)
    controller.reset(scenario)
    return controller


def test_dynamics_and_the_suite():
    system = DoubleIntegrator(2)
    x, u = np.array([1.0, 2.0, -0.5, 0.25]), np.array([0.3, -0.7])
    assert system.dynamics(x, u) == pytest.approx([-0.5, 0.25, 0.3, -0.7])
    assert system.dynamics(x, u) == pytest.approx(system.f(x) + system.g(x) @ u)
    assert system.position_dims == (0, 1) and system.goal_dims == (0, 1, 2, 3)
    scene, again = field(), field()
    assert scene.fingerprint() == again.fingerprint()  # seeded
    assert all(np.all(x0[2:] == 0) for x0 in scene.initial_states)  # starts at rest
    assert all(ob.dims == (0, 1) for ob in scene.obstacles)
    planar = random_scenarios(100, n_fields=1, n_starts=3, systems=("single_integrator",))[0]
    assert [ob.center.tolist() for ob in scene.obstacles] == [
        ob.center.tolist() for ob in planar.obstacles
    ]  # the same field as the planar systems'
    assert scene.target_position.tolist() == [10.0, 0.0]


@pytest.mark.parametrize("name", ["qp_cdf", "qp_cdf_position"])
def test_qp_cdf_compiled_rows_match_the_general_rows(name):
    """The compiled rows of both obstacle functions against the general density code (whose
    gradients tests/test_density.py checks against finite differences)."""
    scene = field()
    qp = (
        reset(name, scene, solver="cdf_exact", gamma_c=1.7)
        if name == "qp_cdf"
        else reset(name, scene, solver="cdf_exact")
    )
    aware = name == "qp_cdf"
    assert qp.obstacle_function == ("velocity_aware" if aware else "position")
    assert bool(qp._law.gamma_c == 1.7) is aware  # gamma_c: the compiled rows' switch
    assert qp._whole_step  # the compiled path serves the double integrator
    for x in free_states(scene, 100):
        A, b, active = qp.compute_rows(x)
        for j, z in enumerate(np.vstack([x, x + qp.eps * np.eye(4)])):
            d, a, on = compute_cdf_row_terms(qp.system, qp.density, z)
            assert on == active[j]
            if on:
                assert A[j] == pytest.approx(a, rel=1e-12, abs=1e-300)
                assert b[j] == pytest.approx(qp.beta - d, rel=1e-12, abs=1e-300)


def one_circle(x0=(-3.0, 0.1, 0.0, 0.0)):
    return Scenario(
        name="di_circle",
        system=DoubleIntegrator(2),
        target=(3.0, 0.0, 0.0, 0.0),
        initial_states=(x0,),
        obstacles=(Sphere((0.0, 0.0), 1.0, 1.5, (0, 1)),),
        horizon=20.0,
        goal_tolerance=0.025,
    )


def test_hocbf_hand_case():
    """p = (-2, 0), v = (1, 0), circle r = 1 at the origin, gamma1 = gamma2 = 1: h = 3,
    h' = 2 (p - c).v = -4, so the row 4 u_1 <= 2|v|^2 + 2 h' + h = -3 asks u_1 <= -0.75 (brake)."""
    scene = one_circle()
    for solver in ("cbf_exact", "piqp"):
        hocbf = reset("hocbf", scene, solver=solver, gamma1=1.0, gamma2=1.0)
        x = np.array([-2.0, 0.0, 1.0, 0.0])
        u, info = hocbf.control(0.0, x)
        assert u[0] <= -0.75 + 1e-7
        assert hocbf.lqr(x)[0] > 0  # the nominal accelerates towards the goal: the row binds
        assert u[0] == pytest.approx(-0.75, abs=1e-6)


def test_hocbf_rows_hold_at_random_states_and_solvers_agree():
    scene = field()
    exact = reset("hocbf", scene, solver="cbf_exact", gamma1=2.0, gamma2=0.7)
    piqp = reset("hocbf", scene, solver="piqp", gamma1=2.0, gamma2=0.7,
                 solver_settings={"eps_abs": 1e-10, "eps_rel": 1e-10})  # fmt: skip
    checked = 0
    for x in free_states(scene, 200, seed=1):
        if np.linalg.norm(x - exact.target) <= exact.eta:
            continue
        u, info = exact.control(0.0, x)
        if info.fallback_used:
            continue
        p, v = x[:2], x[2:]
        for ob in scene.obstacles:
            d = p - ob.center
            h, h_dot = d @ d - ob.radius**2, 2 * d @ v
            h_ddot = 2 * v @ v + 2 * d @ u
            assert h_ddot + 2.7 * h_dot + 1.4 * h >= -1e-7
        assert np.all(np.abs(u) <= 2.0 + 1e-12)
        assert piqp.control(0.0, x)[0] == pytest.approx(u, abs=1e-5)
        checked += 1
    assert checked > 150


def test_mpc_cbf_discretisation_hold_and_first_step_safety():
    from baselines.mpc_cbf import discretise

    T = 0.2
    A = np.zeros((4, 4))
    A[:2, 2:] = np.eye(2)
    B = np.vstack([np.zeros((2, 2)), np.eye(2)])
    Ad, Bd = discretise(A, B, T)
    assert Ad == pytest.approx(
        np.block([[np.eye(2), T * np.eye(2)], [np.zeros((2, 2)), np.eye(2)]])
    )
    assert Bd == pytest.approx(np.vstack([T**2 / 2 * np.eye(2), T * np.eye(2)]))
    scene = one_circle()
    mpc = reset("mpc_cbf", scene, solver="piqp", gamma=0.3)
    x = np.array([-2.4, 0.05, 0.8, 0.0])
    u0, info = mpc.control(0.0, x)
    assert info.mode == "qp" and info.qp_status.value == "optimal"
    assert np.all(np.abs(u0) <= 2 + 1e-9)
    held, info = mpc.control(0.1, x + 0.01)
    assert info.mode == "hold" and np.array_equal(held, u0)  # held until the next period
    x1 = mpc.A @ x + mpc.B @ u0
    h = scene.obstacles[0].c
    assert h(x1) >= (1 - 0.3) * h(x) - 1e-6  # the tangent row under-estimates a convex h
    problem, _ = reset("mpc_cbf", scene, solver="piqp", gamma=0.3).build_qp(0.0, x)  # as solved
    plan = mpc.last_solution
    assert np.all(problem.G @ plan <= problem.h + 1e-6)  # every linear row holds
    predicted = (mpc.Phi @ x + mpc.Gamma @ plan).reshape(mpc.horizon, 4)
    assert all(h(xk) > 0 for xk in predicted)  # the whole plan stays outside the circle
    clarabel = reset("mpc_cbf", scene, solver="clarabel", gamma=0.3)
    assert clarabel.control(0.0, x)[0] == pytest.approx(u0, abs=1e-4)


def test_mpc_cbf_without_obstacles_is_the_mpc():
    from dataclasses import replace

    scene = replace(one_circle(), obstacles=())
    traj = rollout(scene, make_controller("mpc_cbf", scene, solver="piqp"), scene.initial_states[0])
    assert traj.status == "reached"


def test_where_they_apply():
    scene = one_circle()
    with pytest.raises(NotApplicable):
        make_controller("clf_cbf_qp", scene, solver="piqp")  # relative degree two
    planar = random_scenarios(100, n_fields=1, n_starts=1, systems=("single_integrator",))[0]
    with pytest.raises(NotApplicable):
        make_controller("hocbf", planar, solver="piqp")
    make_controller("mpc_cbf", planar, solver="piqp")  # both integrators


def test_position_only_obstacles_run_qp_cdf_into_the_circle_the_velocity_aware_ones_do_not():
    """Decision V1 on one start: position-only obstacle functions reach QP-CDF's rows only
    through the drift, so it runs into the circle, as the nominal does; the velocity-aware
    ones (relative degree one) reach, as HOCBF and MPC-CBF do."""
    scene = one_circle()
    x0 = scene.initial_states[0]
    outcome = {}
    for name, solver in (("hocbf", "cbf_exact"), ("mpc_cbf", "piqp"), ("qp_cdf", "cdf_exact"),
                         ("qp_cdf_position", "cdf_exact"), ("nominal", None)):  # fmt: skip
        traj = rollout(scene, make_controller(name, scene, solver=solver), x0)
        outcome[name] = trajectory_metrics(traj, scene)["status"]
    assert outcome == {"hocbf": "reached", "mpc_cbf": "reached", "qp_cdf": "reached",
                       "qp_cdf_position": "collision", "nominal": "collision"}  # fmt: skip


def test_the_failure_causes_read_the_velocity_aware_density():
    """The study's failure causes look for the density's traps, keyed by its obstacles'
    specs (the default run stopped here once: the velocity-aware sphere had none)."""
    from cdfbench.model.critical_points import cached_traps

    qp = reset("qp_cdf", field(), solver="cdf_exact")
    specs = [ob.spec() for ob in qp.density.obstacles]
    assert {s["shape"] for s in specs} == {"velocity_aware_circle"}
    assert {s["gamma_c"] for s in specs} == {1.0}
    assert cached_traps(qp.density).shape[1] == 4


def test_the_velocity_aware_obstacle_function_is_the_double_integrators_alone():
    from cdfbench.exceptions import ControllerError, ParameterError

    planar = random_scenarios(100, n_fields=1, n_starts=1, systems=("single_integrator",))[0]
    assert reset("qp_cdf", planar, solver="cdf_exact").obstacle_function == "position"
    with pytest.raises(ControllerError, match="defined on the double integrator"):
        reset("qp_cdf", planar, solver="cdf_exact", obstacle_function="velocity_aware")
    with pytest.raises(NotApplicable):
        make_controller("qp_cdf_position", planar, solver="cdf_exact")
    with pytest.raises(ParameterError, match="unknown parameter 'gamma_c'"):
        make_controller("qp_cdf_position", one_circle(), solver="cdf_exact", gamma_c=2.0)
    with pytest.raises(ParameterError, match="obstacle_function"):
        make_controller("qp_cdf", one_circle(), solver="cdf_exact", obstacle_function="speed")
    from dataclasses import replace

    from cdfbench import Ellipse

    oval = Ellipse((0.0, 0.0), (1.0, 0.6), 0.3, sensing_axes=(1.5, 1.1), dims=(0, 1))
    among_ellipses = replace(one_circle(), obstacles=(oval,))  # the form is the spheres'
    assert reset("qp_cdf", among_ellipses, solver="piqp").obstacle_function == "position"
    with pytest.raises(ControllerError, match="circles/spheres"):
        reset("qp_cdf", among_ellipses, solver="piqp", obstacle_function="velocity_aware")


@pytest.mark.parametrize("name", ["qp_cdf", "qp_cdf_position", "hocbf", "nominal"])
def test_batched_equals_one_at_a_time(name):
    scene = field(starts=4)
    solver = {"qp_cdf": "cdf_exact", "qp_cdf_position": "cdf_exact", "hocbf": "cbf_exact"}.get(name)
    x0s = np.array(scene.initial_states)
    batch = rollout_batch(scene, x0s, make_controller(name, scene, solver=solver))
    for i, x0 in enumerate(x0s):
        traj = rollout(scene, make_controller(name, scene, solver=solver), x0)
        assert_same_run(batch, i, scene, traj, final_atol=1e-9)
