"""Every controller's ``compiled_law()`` (the law perf times in a compiled loop and the batched
loop runs) computes the control its ``control()`` returns."""

from __future__ import annotations

import numpy as np
import pytest

from cdfbench import make_controller
from cdfbench.bench.suites.random_obstacles import random_scenarios
from cdfbench.controllers import CONTROLLERS, is_applicable
from cdfbench.studies.defaults import default_solver
from cdfbench.studies.perf_controllers import free_states

SYSTEMS = ("single_integrator", "double_integrator")


@pytest.mark.parametrize("system", SYSTEMS)
def test_the_compiled_law_is_the_control(system):
    scenario = random_scenarios(0, n_fields=1, systems=(system,))[0]
    compiled = []
    for name in CONTROLLERS:
        if not is_applicable(name, scenario):
            continue
        controller = make_controller(name, scenario, solver=default_solver(name, True, scenario))
        controller.reset(scenario)
        found = controller.compiled_law()
        if found is None:
            continue
        compiled.append(name)
        step, args = found
        for x in free_states(scenario, 40, seed=len(compiled)):
            u = np.full(scenario.system.n_u, np.nan)
            step(x, *args, u)
            expected, _ = controller.control(0.0, x)
            assert np.array_equal(u, expected), name
    expected = {"qp_cdf", "clf_cbf_qp", "grad_rho", "apf", "nav_fn", "nominal", "planner"}
    if system == "double_integrator":
        expected = {"qp_cdf", "qp_cdf_position", "hocbf", "nominal"}
    assert expected <= set(compiled)


def test_the_like_with_like_table_has_every_controller_and_its_ways():
    from cdfbench.studies.perf_controllers import like_with_like, step_by_size

    scenario = random_scenarios(0, n_fields=1, systems=("single_integrator",))[0]
    table = like_with_like(scenario, count=4, inner=1, compiled_inner=1)
    applicable = {name for name in CONTROLLERS if is_applicable(name, scenario)}
    assert set(table) == applicable
    assert all("control()" in ways for ways in table.values())
    for name in ("qp_cdf", "clf_cbf_qp", "grad_rho", "planner"):
        assert "compiled step" in table[name]
    assert "bare solve" in table["qp_cdf"] and "bare solve" not in table["apf"]
    assert "compiled step" not in table["mpc_cbf"]  # its solve is stateful: its own section
    sizes = step_by_size(dims=(2, 3), counts=(1, 2), samples=2, repeat=1)
    assert ("planner", 2, 2) in sizes and ("planner", 3, 1) not in sizes  # planar only
    assert {("grad_rho", n, k) for n in (2, 3) for k in (1, 2)} <= set(sizes)
    assert sizes[("mpc_cbf", 3, 2)][1] and not sizes[("qp_cdf", 3, 2)][1]  # control(), compiled


@pytest.mark.parametrize("name", ["qp_cdf", "clf_cbf_qp", "apf"])
def test_control_takes_any_array_layout_through_its_bound_step(name):
    """control() calls the compiled step's entry point once bound (controllers.base
    .bound_step), which reads x as float64 and C-contiguous: a strided view, a list or
    integers give the control of the same state as a plain array."""
    scenario = random_scenarios(0, n_fields=1, systems=("single_integrator",))[0]
    solver = default_solver(name, True, scenario)
    plain, other = (make_controller(name, scenario, solver=solver) for _ in range(2))
    plain.reset(scenario)
    other.reset(scenario)
    other.control(0.0, np.array(scenario.initial_states[0], dtype=float))  # binds: C layout
    plain.control(0.0, np.array(scenario.initial_states[0], dtype=float))
    for x in [*free_states(scenario, 10, seed=5), np.array([1.0, -1.0])]:
        strided = np.repeat(x, 2)[::2]
        assert not strided.flags.c_contiguous
        expected, _ = plain.control(0.0, x.copy())
        given = [strided, list(x)] + ([x.astype(int)] if np.all(x == x.astype(int)) else [])
        for state in given:
            u, _ = other.control(0.0, state)
            assert np.array_equal(u, expected), (name, state)


@pytest.mark.parametrize("name", ["qp_cdf", "clf_cbf_qp", "apf"])
def test_a_controller_pickles_after_its_step_is_bound(name):
    """A controller whose compiled step is bound (a closure numba cannot pickle) still
    pickles, as the study's workers need, and its copy computes the same control."""
    import pickle

    scenario = random_scenarios(0, n_fields=1, systems=("single_integrator",))[0]
    controller = make_controller(name, scenario, solver=default_solver(name, True, scenario))
    controller.reset(scenario)
    x = np.array(scenario.initial_states[0], dtype=float)
    expected, _ = controller.control(0.0, x)
    assert controller._bound is not None
    copy = pickle.loads(pickle.dumps(controller))
    assert copy._bound is None
    u, _ = copy.control(0.0, x.copy())
    assert np.array_equal(u, expected)
