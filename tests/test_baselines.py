"""CLF-CBF-QP, the native car CBF-QP and grad rho on the shared controller interface."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import ACCURATE, SOLVERS

from baselines import CLFCBFQP, CBFQPNative, DensityGradient
from cdfbench import Scenario, SingleIntegrator, Sphere, duffing_scenario, make_controller
from cdfbench.bench.suites.dubins import dubins_scenario
from cdfbench.bench.suites.random_obstacles import random_scenarios
from cdfbench.controllers import NotApplicable
from cdfbench.controllers.base import QPStatus
from cdfbench.exceptions import UnknownName
from cdfbench.model.obstacles import min_clearance
from cdfbench.sim.rollout import rollout

TOL = 1e-6
H = 1e-6


def fd_grad(fun, x):
    return np.array([(fun(x + H * e) - fun(x - H * e)) / (2 * H) for e in np.eye(x.size)])


def safe_states(scenario, rng, count, lo, hi):
    states = []
    while len(states) < count:
        x = rng.uniform(lo, hi)
        if all(ob.c(x) > 0.05 for ob in scenario.obstacles):
            states.append(x)
    return states


CBF_CASES = {
    "duffing": (duffing_scenario, (-2, -2), (2, 2)),
    "random_field": (
        lambda: random_scenarios(0, n_fields=1, systems=("single_integrator",))[0],
        (0, -4),
        (10, 4),
    ),
}


@pytest.mark.parametrize("solver", [*SOLVERS, "cbf_exact"])
@pytest.mark.parametrize("case", CBF_CASES)
def test_cbf_rows_hold_at_the_returned_control(case, solver, rng):
    make, lo, hi = CBF_CASES[case]
    scenario = make()
    ctrl = CLFCBFQP(solver, solver_settings=ACCURATE.get(solver, {}))
    ctrl.reset(scenario)
    system = scenario.system
    optimal = 0
    for x in safe_states(scenario, rng, 30, np.array(lo), np.array(hi)):
        u, info = ctrl.control(0.0, x)
        assert np.all(u >= ctrl.u_min) and np.all(u <= ctrl.u_max)
        if info.qp_status is not QPStatus.OPTIMAL:
            assert info.fallback_used and info.relaxation > 0
            continue
        optimal += 1
        w = ctrl.last_solution
        assert w[-1] >= -TOL  # the CLF relaxation delta
        xdot = system.f(x) + system.g(x) @ u
        for ob in scenario.obstacles:
            h_dot = fd_grad(ob.c, x) @ xdot
            assert h_dot + ctrl.gamma * ob.c(x) >= -1e-5
        e = x - ctrl.target
        V = e @ ctrl.P @ e
        V_dot = fd_grad(lambda y: (y - ctrl.target) @ ctrl.P @ (y - ctrl.target), x) @ xdot
        assert V_dot + ctrl.c * V <= w[-1] + 1e-5
    assert optimal >= 10


@pytest.mark.parametrize("solver", ["piqp", "cbf_exact"])
def test_cbf_row_cannot_act_where_lgh_vanishes(solver):
    """Duffing: L_g h = 2 x2 for h = ||x||^2 - r^2, so the row is uncontrolled at x2 = 0."""
    scenario = duffing_scenario()
    ctrl = CLFCBFQP(solver)
    ctrl.reset(scenario)
    _, info = ctrl.control(0.0, np.array([-0.8, 0.0]))
    assert info.uncontrolled_rows == 1
    _, info = ctrl.control(0.0, np.array([-0.8, 0.3]))
    assert info.uncontrolled_rows == 0


@pytest.mark.parametrize("case", CBF_CASES)
@pytest.mark.parametrize("rows", ["compiled", "from the qpsolvers problem"])
def test_cbf_exact_equals_quadprog(case, rows, rng):
    """cbf_exact (compiled rows, or the Python QP turned into dense rows) against quadprog
    at high accuracy, control by control, the barrier records included."""
    make, lo, hi = CBF_CASES[case]
    scenario = make()
    exact, reference = CLFCBFQP("cbf_exact"), CLFCBFQP("quadprog")
    exact.reset(scenario)
    reference.reset(scenario)
    assert exact._law is not None
    if rows != "compiled":
        exact._law = None
    optimal = 0
    for x in safe_states(scenario, rng, 40, np.array(lo), np.array(hi)):
        u, info = exact.control(0.0, x)
        u_ref, info_ref = reference.control(0.0, x)
        assert info.qp_status == info_ref.qp_status
        assert np.max(np.abs(u - u_ref)) < 1e-8
        assert info.barrier_min == pytest.approx(info_ref.barrier_min, rel=1e-12)
        assert info.uncontrolled_rows == info_ref.uncontrolled_rows
        optimal += info.qp_status is QPStatus.OPTIMAL
    assert optimal >= 30


def test_cbf_exact_refuses_three_inputs():
    from cdfbench.exceptions import ControllerError

    scenario = Scenario(
        name="si3",
        system=SingleIntegrator(3),
        target=np.full(3, 5.0),
        initial_states=(np.zeros(3),),
        obstacles=[Sphere(np.full(3, 2.5), 0.5, 1.0)],
    )
    with pytest.raises(
        ControllerError, match="at most 2 inputs; single_integrator has 3: choose a qpsolvers"
    ):
        CLFCBFQP("cbf_exact").reset(scenario)


def test_cbf_exact_on_three_inputs_is_not_applicable(tmp_path):
    """Three inputs: CLF-CBF-QP's main solver is a qpsolvers one; cbf_exact cells are
    recorded as not applicable (with the reason), never dropped and never an error."""
    from cdfbench.bench.grid import build_grid, run_grid
    from cdfbench.bench.results import ResultsFile
    from cdfbench.exceptions import NotApplicable

    scenario = Scenario(
        name="si3",
        system=SingleIntegrator(3),
        target=np.full(3, 5.0),
        initial_states=(np.zeros(3), np.array([1.0, 0.0, 0.0])),
        obstacles=[Sphere(np.full(3, 2.5), 0.5, 1.0)],
    )
    with pytest.raises(NotApplicable, match="'cbf_exact' does not solve clf_cbf_qp's QP"):
        make_controller("clf_cbf_qp", scenario, solver="cbf_exact")
    both = ["piqp", "cbf_exact"]
    cells = build_grid(suites=(), controllers=["clf_cbf_qp"], solvers=both, scenarios=[scenario])
    assert [c.solver for c in cells] == ["piqp", "cbf_exact", "piqp", "cbf_exact"]
    main_only = build_grid(
        suites=(), controllers=["clf_cbf_qp"], solvers=both, scenarios=[scenario], study_starts=0
    )
    assert [c.solver for c in main_only] == ["piqp", "piqp"]  # the main solver applies
    rows = ResultsFile(run_grid(cells, tmp_path, progress=False, executor="serial")).read()
    assert rows.groupby("solver")["status"].agg(set).to_dict() == {
        "piqp": {"reached"},
        "cbf_exact": {"not_applicable"},
    }
    assert rows.loc[rows.solver == "cbf_exact", "error_msg"].str.contains("3 inputs").all()
    planar = build_grid(suites=("dubins",), controllers=["clf_cbf_qp"], solvers=both)
    assert {c.solver for c in planar} == {"cbf_exact", "piqp"}  # the car's planar model: 2 inputs


@pytest.mark.parametrize("solver", SOLVERS)
def test_native_car_second_order_barrier_holds(solver, rng):
    scenario = dubins_scenario()
    ctrl = CBFQPNative(solver, solver_settings=ACCURATE.get(solver, {}))
    ctrl.reset(scenario)
    checked = 0
    for p in safe_states(scenario.design(), rng, 25, np.array([-1, -3]), np.array([11, 3])):
        x = np.array([p[0], p[1], rng.uniform(-math.pi, math.pi)])
        ctrl.v = rng.uniform(0, 2)
        v = ctrl.v
        (v_next, omega), info = ctrl.control(0.0, x)
        if info.qp_status is not QPStatus.OPTIMAL:
            continue
        a = info.design_u[0]
        assert 0 <= v_next <= ctrl.v_max and abs(omega) <= ctrl.omega_max
        e, e_perp = (
            np.array([math.cos(x[2]), math.sin(x[2])]),
            np.array([-math.sin(x[2]), math.cos(x[2])]),
        )
        for ob in scenario.obstacles:
            r = p - ob.center
            d = r @ r - ob.radius**2
            d1 = 2 * v * (r @ e)
            d2 = 2 * v**2 + 2 * a * (r @ e) + 2 * v * omega * (r @ e_perp)
            assert d2 + (ctrl.gamma0 + ctrl.gamma1) * d1 + ctrl.gamma0 * ctrl.gamma1 * d >= -1e-5
        checked += 1
    assert checked >= 10


def collinear_scenario():
    """Start, obstacle centre and goal on one line (Reis, Aguiar, Tabuada 2021)."""
    return Scenario(
        name="collinear",
        system=SingleIntegrator(2),
        target=(3.0, 0.0),
        initial_states=((-3.0, 0.0),),
        obstacles=(Sphere((0.0, 0.0), 1.0, 1.5),),
        horizon=20.0,
        goal_tolerance=0.025,
        controllers={"qp_cdf": {"nominal": "lqr", "eta": 0.05}},
    )


def test_clf_cbf_qp_stalls_at_the_boundary_equilibrium():
    """With c = 0.5, p = 100, gamma = 0.5 the run stops on the x1 axis before the obstacle."""
    from cdfbench.sim.metrics import trajectory_metrics

    scenario = collinear_scenario()
    traj = rollout(
        scenario, make_controller("clf_cbf_qp", scenario, solver="piqp"), scenario.initial_states[0]
    )
    metrics = trajectory_metrics(traj, scenario)
    assert metrics["status"] == "stalled"
    assert not metrics["collided"] and metrics["min_clearance"] > 0
    assert metrics["final_distance"] > 3.0  # stopped on the near side of the obstacle
    assert abs(traj.x[-1, 1]) < 1e-9 and -1.5 < traj.x[-1, 0] < -1.0


def test_grad_rho_on_the_paper_dubins_scenario_is_safe():
    scenario = dubins_scenario()
    traj = rollout(scenario, make_controller("grad_rho", scenario), scenario.initial_states[0])
    assert traj.status == "reached"
    assert min_clearance(scenario.obstacles, traj.x).min() > 0


def test_grad_rho_rescale_keeps_direction():
    scenario = collinear_scenario()
    ctrl = DensityGradient(k=1e4)
    ctrl.reset(scenario)
    x = np.array([-2.0, 0.5])
    u, _ = ctrl.control(0.0, x)
    grad = ctrl.density.grad_rho(x)
    assert np.max(np.abs(u)) == pytest.approx(2.0)
    assert np.allclose(u / np.linalg.norm(u), grad / np.linalg.norm(grad))


def test_applicability():
    with pytest.raises(NotApplicable):
        make_controller("grad_rho", duffing_scenario())
    with pytest.raises(NotApplicable):
        make_controller("cbf_qp_native", duffing_scenario(), solver="piqp")
    with pytest.raises(UnknownName, match="Did you mean 'qp_cdf'"):
        make_controller("qp_cfd", duffing_scenario())


def thirteen_obstacles():
    """A state inside a large circle (its CBF row asks more than the box gives) and 12 far
    circles: the relaxed QP has 13 soft rows, over cbf_exact's MAX_SOFT."""
    far = [Sphere((20.0 + 3.0 * k, 15.0), 0.5, 1.0) for k in range(12)]
    return Scenario(
        name="thirteen",
        system=SingleIntegrator(2),
        target=(8.0, 0.0),
        initial_states=((-5.0, 0.0),),  # the controller is probed at (0.5, 0), inside
        obstacles=[Sphere((0.0, 0.0), 3.0, 3.5), *far],
    )


def test_cbf_exact_over_max_soft_relaxes_through_piqp():
    from cdfbench.solvers.cbf_exact import MAX_SOFT

    scenario = thirteen_obstacles()
    assert len(scenario.obstacles) == MAX_SOFT + 1
    exact, piqp = CLFCBFQP("cbf_exact"), CLFCBFQP("piqp", solver_settings=ACCURATE["piqp"])
    exact.reset(scenario)
    piqp.reset(scenario)
    x = np.array([0.5, 0.0])
    u, info = exact.control(0.0, x)
    u_ref, info_ref = piqp.control(0.0, x)
    assert info.qp_status is QPStatus.INFEASIBLE and info.fallback_used
    assert info.solver == "cbf_exact" and "over 12 CBF rows; piqp" in info.message
    assert info_ref.qp_status is QPStatus.INFEASIBLE
    assert np.allclose(u, u_ref, atol=1e-5) and u[0] == pytest.approx(2.0, abs=1e-6)


def test_cbf_exact_in_strict_mode_raises_with_the_evidence():
    from cdfbench.exceptions import InfeasibleQP

    scenario = thirteen_obstacles()
    scenario = Scenario(
        name="one", system=scenario.system, target=scenario.target,
        initial_states=scenario.initial_states, obstacles=scenario.obstacles[:1],
    )  # fmt: skip
    strict = CLFCBFQP("cbf_exact", strict=True)
    strict.reset(scenario)
    with pytest.raises(InfeasibleQP, match="clf_cbf_qp QP infeasible") as caught:
        strict.control(0.0, np.array([0.5, 0.0]))
    assert np.array_equal(caught.value.x, [0.5, 0.0]) and caught.value.problem.G is not None
    lax = CLFCBFQP("cbf_exact")
    lax.reset(scenario)
    _, info = lax.control(0.0, np.array([0.5, 0.0]))
    assert info.qp_status is QPStatus.INFEASIBLE and info.relaxation > 0


def test_native_car_cbf_qp_cost_in_consistent_units():
    """Each input against its bound: the car passes the paper's scene; with the identity
    cost (braking cheaper than turning) it deadlocks in front of the first obstacle."""
    scenario = dubins_scenario()
    ctrl = make_controller("cbf_qp_native", scenario, solver="piqp")
    ctrl.reset(scenario)  # omega_max comes from the scenario's heading table
    assert (ctrl.weight_a, ctrl.weight_omega) == (1 / 4.0**2, 1 / 10.0**2)
    from cdfbench import rollout

    assert rollout(scenario, ctrl, scenario.initial_states[0]).status == "reached"
    identity = make_controller(
        "cbf_qp_native", scenario, solver="piqp", weight_a=1.0, weight_omega=1.0
    )
    assert rollout(scenario, identity, scenario.initial_states[0]).status == "stalled"
