"""QP-CDF: every returned solution satisfies the constraints it was solved under, checked
independently of the controller's own row construction, for every installed solver."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ACCURATE, SOLVERS

from cdfbench import (
    QPCDF,
    Ellipse,
    QPStatus,
    Scenario,
    SingleIntegrator,
    Sphere,
    UserSystem,
    duffing_scenario,
)
from cdfbench.bench.suites.dubins import dubins_scenario
from cdfbench.exceptions import InfeasibleQP

H = 1e-6
TOL = 1e-6  # stated tolerance on the rho-normalised rows, at the ACCURATE settings


def single_integrator_3d():
    return Scenario(
        name="si3",
        system=SingleIntegrator(3),
        target=(1.5, 0.0, 0.0),
        initial_states=((-1.5, 0.1, 0.0),),
        obstacles=(Sphere((0.0, 0.0, 0.0), 0.5, 0.9),),
    )


def ellipse_field():
    return Scenario(
        name="ellipses",
        system=SingleIntegrator(2),
        target=(1.8, 0.0),
        initial_states=((-1.8, 0.1),),
        obstacles=(
            Ellipse((0.0, 0.3), (0.5, 0.25), angle=0.6, sensing_margin=0.4),
            Ellipse((0.9, -1.0), (0.3, 0.45), sensing_margin=0.3),
        ),
    )


def state_dependent_input():
    """A user system whose g depends on the state with div g_i != 0, a term of the rows."""
    system = UserSystem(
        lambda x: np.array([-0.1 * x[0], 0.2 * np.sin(x[0])]),
        lambda x: np.array(
            [[1.0 + 0.3 * np.sin(x[0]), 0.1 * x[1]], [0.2 * x[0], 1.0 + 0.1 * x[1] ** 2]]
        ),  # div g = (0.3 cos x1, 0.2 x2)
        n_x=2,
        n_u=2,
        name="state_dependent_g",
    )
    return Scenario(
        name="user_g",
        system=system,
        target=(1.5, 0.0),
        initial_states=((-1.5, 0.2),),
        obstacles=(Sphere((0.0, 0.0), 0.5, 0.9),),
    )


def pull_to_target(x):
    """A callable nominal for the Duffing input: a pull of x1 towards the target's 1."""
    return np.array([1.0 - x[0] - x[1]])


def duffing_off_equilibrium():
    """The Duffing scene with the target at (1.3, 0): u_eq = x1^3 - x1 = 0.897, not 0."""
    import dataclasses

    return dataclasses.replace(duffing_scenario(), target=np.array([1.3, 0.0]))


# Cases the compiled rows cover (circles / n-spheres on a built-in system) ...
CASES = {
    "duffing": (duffing_scenario, {}),
    "duffing_u_eq": (duffing_off_equilibrium, {"nominal": "lqr"}),
    "dubins_plane": (lambda: dubins_scenario().design(), {"nominal": "lqr", "eta": 0.05}),
    "single_integrator_3d": (single_integrator_3d, {"nominal": "lqr"}),
}
# ... and cases only the general rows serve: ellipses, a user system, a callable nominal.
GENERAL_CASES = {
    "ellipses": (ellipse_field, {"nominal": "lqr"}),
    "user_state_dependent_g": (state_dependent_input, {"nominal": "lqr"}),
    "duffing_callable_nominal": (duffing_scenario, {"nominal": pull_to_target}),
}
ALL_CASES = {**CASES, **GENERAL_CASES}


def unnormalised_rows(system, density, z):
    """div(f rho)(z) and div(g_i rho)(z) by central differences of the products."""
    n = system.n_x
    div_f_rho, div_g_rho = 0.0, np.zeros(system.n_u)
    for i in range(n):
        e = np.zeros(n)
        e[i] = H
        fp, fm = system.f(z + e)[i] * density.rho(z + e), system.f(z - e)[i] * density.rho(z - e)
        gp, gm = system.g(z + e)[i] * density.rho(z + e), system.g(z - e)[i] * density.rho(z - e)
        div_f_rho += (fp - fm) / (2 * H)
        div_g_rho += (gp - gm) / (2 * H)
    return div_f_rho, div_g_rho


def random_states(controller, scenario, rng, count):
    """States outside the obstacles' closure, the eta-ball, and at least 2 eps away."""
    system = scenario.system
    lo = np.array([-2.0] * system.n_x)
    hi = (
        np.array([2.0] * system.n_x)
        if system.n_x != 2 or "dubins" not in scenario.name
        else (np.array([11.0, 3.5]))
    )
    if "dubins" in scenario.name:
        lo = np.array([-1.0, -3.5])
    states = []
    while len(states) < count:
        x = rng.uniform(lo, hi)
        if any(ob.c(x) <= 0.05 for ob in scenario.obstacles):
            continue
        if np.linalg.norm(x - controller.target) <= controller.eta + 1e-3:
            continue
        states.append(x)
    return states


def check_solution(controller, x, w):
    """Every constraint of the paper's split form, recomputed from rho itself."""
    system, density = controller.system, controller.density
    n, m = system.n_x, system.n_u
    beta, eps = controller.beta, controller.eps
    blocks = [w[j * m : (j + 1) * m] for j in range(n + 1)]
    s = w[-1]
    points = [x] + [x + eps * e for e in np.eye(n)]
    for z, u in zip(points, blocks):
        rho = density.rho(z)
        div_f_rho, div_g_rho = unnormalised_rows(system, density, z)
        assert (div_f_rho + div_g_rho @ u) / rho >= beta - TOL * 10
    J = np.stack([(blocks[j + 1] - blocks[0]) / eps for j in range(n)], axis=1)  # (m, n)
    trace = np.trace(J @ system.g(x))
    assert abs(trace) <= beta - s + TOL
    assert s >= controller.s_min - TOL
    for u in blocks:
        assert np.all(u >= controller.u_min - TOL) and np.all(u <= controller.u_max + TOL)


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("case", ALL_CASES)
def test_solutions_satisfy_their_constraints(case, solver, rng):
    make_scenario, params = ALL_CASES[case]
    scenario = make_scenario()
    params = {**scenario.controllers.get("qp_cdf", {}), **params}
    controller = QPCDF(solver, solver_settings=ACCURATE.get(solver, {}), **params)
    controller.reset(scenario)
    checked = 0
    for x in random_states(controller, scenario, rng, 30):
        u, info = controller.control(0.0, x)
        assert np.all(np.isfinite(u))
        assert np.all(u >= controller.u_min) and np.all(u <= controller.u_max)
        if info.qp_status is not QPStatus.OPTIMAL:
            assert info.fallback_used
            if info.qp_status is QPStatus.INFEASIBLE:
                assert info.relaxation >= 0
            else:  # osqp fails on some of these QPs even at tight settings: recorded
                assert info.qp_status is QPStatus.SOLVER_ERROR and "failed" in info.message
            continue
        from cdfbench.solvers.qp import solve

        result = solve(controller.build_qp(0.0, x)[0], solver, **ACCURATE.get(solver, {}))
        check_solution(controller, x, result.x)
        assert np.allclose(result.x[: scenario.system.n_u], u, atol=1e-9)
        assert info.violation <= TOL
        checked += 1
    assert checked >= 10, f"only {checked} feasible states"


@pytest.mark.parametrize("case", ALL_CASES)
def test_solvers_agree_on_u(case, rng):
    make_scenario, params = ALL_CASES[case]
    scenario = make_scenario()
    params = {**scenario.controllers.get("qp_cdf", {}), **params}
    controllers = {}
    for solver in SOLVERS:
        controllers[solver] = QPCDF(solver, solver_settings=ACCURATE.get(solver, {}), **params)
        controllers[solver].reset(scenario)
    reference = next(iter(controllers.values()))
    for x in random_states(reference, scenario, rng, 25):
        controls = {s: c.control(0.0, x) for s, c in controllers.items()}
        statuses = {info.qp_status for _, info in controls.values()}
        if statuses != {QPStatus.OPTIMAL}:
            continue
        us = np.array([u for u, _ in controls.values()])
        assert np.max(np.abs(us - us[0])) < 1e-5, dict(zip(controls, us))


@pytest.mark.parametrize("case", ALL_CASES)
def test_rows_equal_finite_differences_of_f_rho_and_g_rho(case, rng):
    """d and a of each row against div(f rho) / rho and div(g_i rho) / rho by central
    differences of the products, at the n + 1 points of random states."""
    from cdfbench.model.density import compute_cdf_row_terms

    make_scenario, params = ALL_CASES[case]
    scenario = make_scenario()
    controller = QPCDF("piqp", **{**scenario.controllers.get("qp_cdf", {}), **params})
    controller.reset(scenario)
    system, density = controller.system, controller.density
    for x in random_states(controller, scenario, rng, 10):
        for z in [x] + [x + controller.eps * e for e in np.eye(system.n_x)]:
            d, a, active = compute_cdf_row_terms(system, density, z)
            assert active
            rho = density.rho(z)
            div_f_rho, div_g_rho = unnormalised_rows(system, density, z)
            scale = 1.0 + abs(d) + np.abs(a).max()
            assert d == pytest.approx(div_f_rho / rho, abs=1e-5 * scale)
            assert np.allclose(a, div_g_rho / rho, atol=1e-5 * scale)


def infeasible_duffing_state(controller, rng):
    scenario = duffing_scenario()
    for x in random_states(controller, scenario, rng, 400):
        _, info = controller.control(0.0, x)
        if info.qp_status is QPStatus.INFEASIBLE:
            return x
    raise AssertionError("no infeasible Duffing state found")


def test_infeasible_qp_falls_back_and_records(rng):
    scenario = duffing_scenario()
    controller = QPCDF("clarabel", **scenario.controllers.get("qp_cdf", {}))
    controller.reset(scenario)
    x = infeasible_duffing_state(controller, rng)
    u, info = controller.control(0.0, x)
    assert info.qp_status is QPStatus.INFEASIBLE and info.fallback_used
    assert info.relaxation > 1e-6 and "least slack" in info.message
    assert np.all(np.abs(u) <= 2.0)
    strict = QPCDF("clarabel", strict=True, **scenario.controllers.get("qp_cdf", {}))
    strict.reset(scenario)
    with pytest.raises(InfeasibleQP) as excinfo:
        strict.control(0.0, x)
    assert excinfo.value.problem.G is not None and np.array_equal(excinfo.value.x, x)


def test_relaxed_fallback_keeps_the_least_violation(rng):
    """The relaxed QP's slack on the row at x is no larger than the best any bounded u gets."""
    scenario = duffing_scenario()
    controller = QPCDF("clarabel", solver_settings=ACCURATE["clarabel"], nominal="none")
    controller.reset(scenario)
    from cdfbench.model.density import compute_cdf_row_terms

    x = infeasible_duffing_state(controller, rng)
    u, info = controller.control(0.0, x)
    d, a, _ = compute_cdf_row_terms(controller.system, controller.density, x)
    best = max(0.0, controller.beta - d - np.abs(a).sum() * 2.0)  # u at the box corner
    applied = max(0.0, controller.beta - d - a @ u)
    assert applied <= best + 1e-3 * (1 + best)


@pytest.mark.parametrize("fallback", ["zero", "nominal", "hold"])
def test_other_fallbacks(fallback, rng):
    scenario = duffing_scenario()
    controller = QPCDF("piqp", fallback=fallback, **scenario.controllers.get("qp_cdf", {}))
    controller.reset(scenario)
    x = infeasible_duffing_state(controller, rng)
    u, info = controller.control(0.0, x)
    assert info.fallback_used
    if fallback == "zero":
        assert np.all(u == 0)
    if fallback == "nominal":
        assert np.allclose(u, np.clip(controller.lqr(x), -2, 2))


def test_local_lqr_inside_eta_ball():
    scenario = duffing_scenario()
    controller = QPCDF("piqp", **scenario.controllers.get("qp_cdf", {}))
    controller.reset(scenario)
    x = np.array([1.005, 0.003])
    u, info = controller.control(0.0, x)
    assert info.qp_status is QPStatus.NO_QP and info.mode == "local"
    assert np.allclose(u, -controller.lqr.K @ (x - [1.0, 0.0]))


def test_minimum_norm_control_is_zero_where_the_drift_suffices():
    """Algorithm 1's cost with no nominal: where u = 0 is feasible, the solution is ~0."""
    scenario = duffing_scenario()
    controller = QPCDF("clarabel", solver_settings=ACCURATE["clarabel"], nominal="none")
    controller.reset(scenario)
    from cdfbench.model.density import compute_cdf_row_terms

    found = 0
    for x in np.random.default_rng(3).uniform(-2, 2, size=(300, 2)):
        if scenario.obstacles[0].c(x) <= 0.05 or np.linalg.norm(x - [1, 0]) < 0.05:
            continue
        points = [x] + [x + 1e-3 * e for e in np.eye(2)]
        if all(
            compute_cdf_row_terms(controller.system, controller.density, z)[0] > 2e-3
            for z in points
        ):
            u, info = controller.control(0.0, x)
            assert info.qp_status is QPStatus.OPTIMAL
            assert np.allclose(u, 0.0, atol=1e-6)
            found += 1
    assert found > 5


def test_nan_state_is_a_controller_error():
    from cdfbench.exceptions import ControllerError

    scenario = duffing_scenario()
    controller = QPCDF("piqp")
    controller.reset(scenario)
    with pytest.raises(ControllerError, match="state"):
        controller.control(0.0, np.array([np.nan, 0.0]))


def test_unknown_solver_lists_the_installed_ones():
    from cdfbench.exceptions import UnknownName

    with pytest.raises(UnknownName, match="Did you mean 'piqp'"):
        QPCDF("piqq")
