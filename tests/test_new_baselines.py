"""The potential field, the navigation function, the nominal and the rotated CLF-CBF-QP:
hand-computed cases, finite differences, and their batched path against one at a time."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_baselines import collinear_scenario
from test_batch import assert_same_run

from cdfbench import duffing_scenario, make_controller, rollout
from cdfbench.bench.suites.random_obstacles import random_scenarios
from cdfbench.controllers import NotApplicable
from cdfbench.exceptions import ControllerError, ParameterError
from cdfbench.sim.batch import rollout_batch
from cdfbench.sim.metrics import trajectory_metrics
from cdfbench.studies.basins import start_grid

H = 1e-6


def reset(name, scenario, **params):
    controller = make_controller(name, scenario, **params)
    controller.reset(scenario)
    return controller


def test_potential_field_hand_case():
    """One circle r = 1 (ring to 1.5) at the origin, x = (-1.2, 0), goal (3, 0), k_att = 1,
    k_rep = 0.1: the pull is -(x - x_T) = (4.2, 0); rho = 0.2, rho_0 = 0.5, so the push is
    0.1 (1/0.2 - 1/0.5) / 0.2^2 = 7.5 along -e1: u = (-3.3, 0), rescaled to the bound 2."""
    scenario = collinear_scenario()
    apf = reset("apf", scenario, k_att=1.0, k_rep=0.1)
    u, info = apf.control(0.0, np.array([-1.2, 0.0]))
    assert u == pytest.approx([-2.0, 0.0], abs=1e-12)
    loose = reset("apf", scenario, k_att=1.0, k_rep=0.1, u_bound=10.0)
    assert loose.control(0.0, np.array([-1.2, 0.0]))[0] == pytest.approx([-3.3, 0.0], abs=1e-12)
    # outside the influence distance only the attraction acts; conic beyond d* = 2
    assert loose.control(0.0, np.array([-1.6, 0.0]))[0] == pytest.approx([4.6, 0.0])
    conic = reset("apf", scenario, k_att=1.0, conic_radius=2.0, u_bound=10.0)
    assert conic.control(0.0, np.array([-1.6, 0.0]))[0] == pytest.approx([2.0, 0.0])
    assert info.mode == "closed_form"


def test_potential_field_is_minus_the_gradient_of_its_potential():
    scenario = random_scenarios(3, n_fields=1, systems=("single_integrator",))[0]
    apf = reset("apf", scenario, k_att=0.7, k_rep=0.3, conic_radius=3.0, u_bound=1e12)
    target = scenario.target

    def potential(x):
        d = np.linalg.norm(x - target)
        attract = 0.5 * 0.7 * d**2 if d <= 3.0 else 0.7 * 3.0 * d - 0.5 * 0.7 * 9.0
        for ob in scenario.obstacles:
            rho = np.linalg.norm(x - ob.center) - ob.radius
            rho0 = ob.sensing_radius - ob.radius
            if rho < rho0:
                attract += 0.5 * 0.3 * (1 / rho - 1 / rho0) ** 2
        return attract

    rng = np.random.default_rng(0)
    checked = 0
    for x in rng.uniform([0.0, -4.0], [10.0, 4.0], size=(400, 2)):
        if min(np.linalg.norm(x - ob.center) - ob.radius for ob in scenario.obstacles) < 0.05:
            continue
        if np.linalg.norm(x - target) < 0.1 or abs(np.linalg.norm(x - target) - 3.0) < 1e-3:
            continue
        fd = -np.array([(potential(x + H * e) - potential(x - H * e)) / (2 * H) for e in np.eye(2)])
        assert apf.control(0.0, x)[0] == pytest.approx(fd, rel=1e-5, abs=1e-5)
        checked += 1
    assert checked > 300


def test_navigation_function_value_and_gradient():
    """phi is 0 at the goal and 1 on every obstacle's boundary and the workspace's; its
    compiled gradient matches central differences of its value."""
    from baselines.closed_form_laws import navigation_gradient, navigation_value

    scenario = random_scenarios(3, n_fields=1, systems=("single_integrator",))[0]
    nav = reset("nav_fn", scenario, kappa=3.0)
    law, target = nav.law, nav.target
    assert navigation_value(target, law) == 0.0
    for ob in scenario.obstacles:
        edge = ob.center + ob.radius * np.array([math.cos(0.3), math.sin(0.3)])
        assert navigation_value(edge, law) == pytest.approx(1.0, abs=1e-9)
    rim = nav.q0 + nav.R0 * np.array([0.0, 1.0])
    assert navigation_value(rim, law) == pytest.approx(1.0, abs=1e-9)
    out = np.empty(2)
    for x in np.random.default_rng(1).uniform([0.0, -4.0], [10.0, 4.0], size=(300, 2)):
        if any(ob.c(x) < 0.05 for ob in scenario.obstacles):
            continue
        navigation_gradient(x, law, out)
        fd = [
            (navigation_value(x + H * e, law) - navigation_value(x - H * e, law)) / (2 * H)
            for e in np.eye(2)
        ]
        assert out == pytest.approx(fd, rel=1e-5, abs=1e-9)


def test_navigation_function_hand_case():
    """No obstacle, workspace ball R_0 centred at q_0: with y = (x - q_0)/R_0,
    grad_x phi = s^(-1/k - 1) (beta 2 (y - y_T) + (gamma/k) 2 y) / R_0, s = gamma^k + beta."""
    from baselines.closed_form_laws import NAVIGATION, closed_form_law, navigation_gradient

    kappa, R0 = 2.0, 4.0
    x, target = np.array([1.0, 2.0]), np.array([-1.0, 0.0])
    law = closed_form_law(NAVIGATION, np.zeros((0, 4)), target, kappa=kappa, gain=1.0, r0=R0)
    y, yt = x / R0, target / R0
    gamma, beta = np.sum((y - yt) ** 2), 1 - np.sum(y**2)  # 0.5, 0.6875
    expected = (
        (gamma**kappa + beta) ** (-1 / kappa - 1)
        * (beta * 2 * (y - yt) + gamma / kappa * 2 * y)
        / R0
    )
    out = np.empty(2)
    navigation_gradient(x, law, out)
    assert out == pytest.approx(expected, rel=1e-14)


def test_nominal_is_the_clipped_lqr_and_ignores_obstacles():
    scenario = collinear_scenario()
    nominal = reset("nominal", scenario)
    x = np.array([-3.0, 0.4])
    assert nominal.control(0.0, x)[0] == pytest.approx(np.clip(-(x - scenario.target), -2, 2))
    traj = rollout(scenario, make_controller("nominal", scenario), scenario.initial_states[0])
    assert traj.status == "collision"  # straight through the circle
    duffing = duffing_scenario()
    ctrl = reset("nominal", duffing)
    x = np.array([1.0, -0.5])
    assert ctrl.control(0.0, x)[0] == pytest.approx(np.clip(ctrl.lqr(x), -2, 2))


def test_rotated_clf_leaves_the_collinear_boundary_equilibrium():
    """The start, centre and goal on one line stall the plain CLF-CBF-QP at the boundary
    (test_baselines); the rotated CLF row goes round and reaches, and theta_max = 0 is the
    plain QP step for step."""
    scenario = collinear_scenario()
    x0 = scenario.initial_states[0]
    for solver in ("cbf_exact", "piqp"):
        rotated = rollout(
            scenario, make_controller("clf_cbf_qp_rotated", scenario, solver=solver), x0
        )
        metrics = trajectory_metrics(rotated, scenario)
        assert metrics["status"] == "reached" and metrics["min_clearance"] > 0
    plain = rollout(scenario, make_controller("clf_cbf_qp", scenario, solver="cbf_exact"), x0)
    zero = rollout(
        scenario,
        make_controller("clf_cbf_qp_rotated", scenario, solver="cbf_exact", theta_max=0.0),
        x0,
    )
    assert plain.status == zero.status == "stalled"
    assert np.array_equal(plain.x, zero.x)


def test_rotated_rows_hold_and_solvers_agree():
    """At states in the rings, the returned control satisfies the rotated CLF row (with its
    delta), the CBF rows and the box, and cbf_exact agrees with piqp."""
    from baselines.cbf_qp_law import rotation_angle

    scenario = random_scenarios(0, n_fields=1, systems=("single_integrator",))[0]
    exact = reset("clf_cbf_qp_rotated", scenario, solver="cbf_exact", theta_max=1.0)
    piqp = reset("clf_cbf_qp_rotated", scenario, solver="piqp", theta_max=1.0,
                 solver_settings={"eps_abs": 1e-10, "eps_rel": 1e-10})  # fmt: skip
    rng = np.random.default_rng(4)
    checked = 0
    for x in rng.uniform([0.0, -4.0], [10.0, 4.0], size=(600, 2)):
        inside_ring = [
            0.02 < ob.c(x) < ob.sensing_radius**2 - ob.radius**2 for ob in scenario.obstacles
        ]
        if not any(inside_ring) or any(ob.c(x) <= 0.02 for ob in scenario.obstacles):
            continue
        u, info = exact.control(0.0, x)
        if info.fallback_used:
            continue
        theta = rotation_angle(x, exact.rings, 1.0)
        assert theta > 0
        rot = np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])
        e = x - exact.target
        delta = exact.last_solution[2]
        assert (rot @ (2 * exact.P @ e)) @ u - delta <= -exact.c * (e @ exact.P @ e) + 1e-7
        for ob in scenario.obstacles:
            assert ob.grad_c(x) @ u + exact.gamma * ob.c(x) >= -1e-7
        assert np.all(np.abs(u) <= 2.0 + 1e-12)
        assert piqp.control(0.0, x)[0] == pytest.approx(u, abs=1e-5)
        checked += 1
    assert checked >= 20


@pytest.mark.parametrize("name", ["apf", "nav_fn", "nominal", "clf_cbf_qp_rotated", "planner"])
@pytest.mark.parametrize("system", ["single_integrator", "dubins"])
def test_batched_equals_one_at_a_time(name, system):
    scenario = random_scenarios(0, n_fields=1, systems=(system,))[0]
    states, _, inside = start_grid(scenario, 7)
    x0s = states[~inside][::2]
    solver = "cbf_exact" if name == "clf_cbf_qp_rotated" else None
    batch = rollout_batch(scenario, x0s, make_controller(name, scenario, solver=solver))
    for i, x0 in enumerate(x0s):
        traj = rollout(scenario, make_controller(name, scenario, solver=solver), x0)
        if system == "dubins":  # the car amplifies ulps (as in test_batch): outcomes exactly
            assert batch["status"][i] == traj.status
            assert batch["n_steps"][i] == len(traj.infos)
        else:
            assert_same_run(batch, i, scenario, traj, final_atol=1e-9)


def test_where_they_apply_and_bad_parameters():
    duffing = duffing_scenario()
    for name in ("apf", "nav_fn"):
        with pytest.raises(NotApplicable):
            make_controller(name, duffing)
    with pytest.raises(NotApplicable):
        make_controller("clf_cbf_qp_rotated", duffing, solver="piqp")
    make_controller("nominal", duffing)  # the nominal applies everywhere
    scenario = collinear_scenario()
    with pytest.raises(ParameterError, match="kappa"):
        make_controller("nav_fn", scenario, kappa=0.5)
    with pytest.raises(ParameterError, match="theta_max"):
        make_controller("clf_cbf_qp_rotated", scenario, solver="piqp", theta_max=2.0)
    with pytest.raises(ParameterError, match="k_rep"):
        make_controller("apf", scenario, k_rep=-1.0)
    from pathlib import Path

    from cdfbench.bench.scenario_files import load_scenario

    ellipses = load_scenario(
        Path(__file__).parent.parent / "examples" / "dubins_three_obstacles.toml"
    )
    with pytest.raises(NotApplicable, match="circles"):
        make_controller("apf", ellipses)
    apf = make_controller("apf", collinear_scenario())
    with pytest.raises(ControllerError, match="circle"):  # reset on a scene it was not built for
        apf.reset(ellipses.design())


def test_the_planner_follows_the_shortest_path_and_keeps_its_margin():
    """Decision V6: on the random fields the planner reaches from every start, its path
    that of the shortest path around the circles grown by its margin (less the goal ball),
    never closer to a circle than the margin (less a step's travel)."""
    from cdfbench.model.shortest_paths import shortest_path_lengths

    checked = 0
    for scenario in random_scenarios(0, n_fields=3, systems=("single_integrator",)):
        x0s = np.asarray(scenario.initial_states)
        planner = make_controller("planner", scenario)
        batch = rollout_batch(scenario, x0s, planner)
        obstacles = scenario.grown_obstacles
        shortest = shortest_path_lengths(x0s, [ob.center for ob in obstacles],
                                         [ob.radius for ob in obstacles], scenario.target,
                                         margin=planner.margin)  # fmt: skip
        assert list(batch["status"]) == ["reached"] * len(x0s)
        step = scenario.dt * planner.u_bound * np.sqrt(2)  # the last step may enter the ball
        short = batch["path_length"] - shortest
        assert np.all(short >= -(scenario.goal_tolerance + step)), short
        assert np.all(short <= 2e-3 * shortest), short  # the feedback's corners cost < 0.2%
        assert np.all(batch["min_clearance"] >= planner.margin - scenario.dt * 1.5)
        checked += len(x0s)
    assert checked >= 6


def test_the_planner_heads_for_the_best_visible_node():
    """The compiled law tries the nodes in order of segment plus distance to go; at random
    states its direction is the one a plain search over every visible node picks (the least
    sum, the lower index among equals)."""
    from baselines.closed_form_laws import planner_direction, sees

    checked = 0
    for field in range(3):
        scenario = random_scenarios(field, n_fields=1, systems=("single_integrator",))[0]
        planner = make_controller("planner", scenario)
        planner.reset(scenario)
        law = planner.law
        nodes, to_go, count = law.nodes, law.to_go, len(law.nodes)
        rng = np.random.default_rng(field)
        for x in rng.uniform([-1.0, -5.0], [11.0, 5.0], size=(200, 2)):
            if any(ob.c(x) <= 0 for ob in scenario.grown_obstacles):
                continue
            best, expected = math.inf, np.zeros(2)
            for j in range(count):
                dist = math.hypot(*(nodes[j] - x))
                if not math.isfinite(to_go[j]) or dist < 1e-9 or dist + to_go[j] >= best:
                    continue
                if sees(x, nodes[j, 0], nodes[j, 1], planner.obs, law.margin):
                    best, expected = dist + to_go[j], (nodes[j] - x) / dist
            out = np.empty(2)
            planner_direction(x, law, out)
            assert np.allclose(out, expected, rtol=0.0, atol=1e-12)  # numba's hypot: an ulp
            checked += 1
    assert checked > 400


def test_the_planner_stalls_where_no_path_is_wide_enough():
    """A gap narrower than twice the margin: no node is visible past it, the planner stops
    (stalled), it never pushes through."""
    from cdfbench import Scenario, SingleIntegrator, Sphere

    ring = 0.52 / np.sin(np.pi / 12)  # 12 circles of radius 0.5 around the start, gaps 0.04
    wall = tuple(Sphere((ring * np.cos(a), ring * np.sin(a)), 0.5, 0.9)
                 for a in 2 * np.pi * (np.arange(12) + 0.5) / 12)  # fmt: skip
    scenario = Scenario(name="wall", system=SingleIntegrator(2), target=(10.0, 0.0),
                        initial_states=((0.0, 0.0),), obstacles=wall, horizon=20.0)  # fmt: skip
    traj = rollout(scenario, make_controller("planner", scenario), scenario.initial_states[0])
    assert traj.status in ("stalled", "timeout")
    with pytest.raises(ParameterError, match="margin"):
        make_controller("planner", scenario, margin=-0.1)


def test_native_car_cbf_qp_exact_equals_quadprog_at_random_states_and_speeds():
    """The compiled rows and exact solve (cbf_exact) of the car-native CBF-QP give quadprog's
    control on the QP of build_qp, feasible and relaxed, at random poses and speeds (quadprog:
    an active-set solver, exact at the box's corners where piqp stops 1e-3 short)."""
    scenario = random_scenarios(0, n_fields=1, systems=("dubins",))[0]
    gains = {"gamma0": 5.0, "gamma1": 5.0}  # the range's top: fast at a circle, no solution
    exact = make_controller("cbf_qp_native", scenario, solver="cbf_exact", **gains)
    piqp = make_controller("cbf_qp_native", scenario, solver="quadprog", **gains)
    dense = make_controller("cbf_qp_native", scenario, solver="cbf_exact", **gains)
    for controller in (exact, piqp, dense):
        controller.reset(scenario)
    dense._law = None  # build_qp's rows into cbf_exact: the path for other shapes
    rng = np.random.default_rng(3)
    statuses = []
    obstacles = scenario.grown_obstacles
    for i in range(600):
        x = np.array([*rng.uniform([0.0, -4.0], [10.0, 4.0]), rng.uniform(-np.pi, np.pi)])
        v = rng.uniform(0.0, exact.v_max)
        if i % 2:  # just outside a circle, heading at it fast: the rows go infeasible
            ob = obstacles[rng.integers(len(obstacles))]
            out = rng.normal(size=2)
            out /= np.linalg.norm(out)
            p = ob.center[:2] + (ob.radius + rng.uniform(0.01, 0.1)) * out
            x = np.array([*p, math.atan2(-out[1], -out[0]) + rng.normal(0, 0.3)])
            v = exact.v_max * rng.uniform(0.8, 1.0)
        if i % 10 == 0:  # within the hand-over radius of the target
            x[:2] = exact.target[:2] + rng.uniform(-0.5, 0.5, 2) * exact.eta
        if any(ob.c(x) <= 0.001 for ob in obstacles):
            continue
        for controller in (exact, piqp, dense):
            controller.v = v
            controller.heading._previous_reference = None
        u, info = exact.control(0.0, x)
        expected, reference = piqp.control(0.0, x)
        assert np.allclose(dense.control(0.0, x)[0], u, rtol=0.0, atol=1e-9)
        assert info.qp_status == reference.qp_status
        assert np.allclose(u, expected, atol=1e-5), (x, v)
        assert info.design_u == pytest.approx(reference.design_u, abs=1e-5)
        if info.qp_status.value == "optimal":
            assert info.violation < 1e-9
        statuses.append(info.qp_status.value)
    assert statuses.count("optimal") > 100 and statuses.count("infeasible") > 5
    assert "no_qp" in statuses  # the hand-over near the target


def test_native_car_cbf_qp_batched_equals_one_at_a_time():
    """From rest the car's QPs keep a solution (132 grid starts, the range's top gains too:
    no relaxed step), so the relaxed QP is checked at the compiled step against quadprog
    (above); here the runs, their hand-over included."""
    local = 0
    for system in ("dubins", "dubins_random_heading"):
        scenario = random_scenarios(1, n_fields=1, systems=(system,))[0]
        x0s = np.array(scenario.initial_states)[:6]
        batch = rollout_batch(scenario, x0s, native(scenario))
        for i, x0 in enumerate(x0s):  # the car: outcomes exactly (ulps, as test_batch)
            traj = rollout(scenario, native(scenario), x0)
            assert batch["status"][i] == traj.status
            assert batch["n_steps"][i] == len(traj.infos)
            row = trajectory_metrics(traj, scenario)
            assert batch["qp_infeasible_steps"][i] == row["qp_infeasible_steps"]
            assert batch["min_clearance"][i] == pytest.approx(row["min_clearance"], abs=1e-6)
            local += sum(info.mode == "local" for info in traj.infos)
    assert local > 0  # the hand-over ran


def native(scenario, gains=None):
    return make_controller("cbf_qp_native", scenario, solver="cbf_exact", **(gains or {}))
