"""Property tests over random scenarios: every control is finite and within its bounds, and
a QP reported solved satisfies its constraints."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cdfbench import Scenario, SingleIntegrator, Sphere, make_controller
from cdfbench.controllers.base import QPStatus

coords = st.floats(-3.0, 3.0, allow_nan=False)


@st.composite
def scenes(draw):
    k = draw(st.integers(1, 4))
    obstacles = []
    for _ in range(k):
        r = draw(st.floats(0.2, 0.8))
        obstacles.append(Sphere((draw(coords), draw(coords)), r, r + draw(st.floats(0.1, 0.6))))
    target = np.array([draw(st.floats(3.5, 5.0)), draw(st.floats(-1.0, 1.0))])
    state = np.array([draw(coords), draw(coords)])
    if any(ob.c(state) <= 1e-3 or ob.c(target) <= 1e-3 for ob in obstacles):
        state = np.array([-4.0, 3.5])  # a start no drawn obstacle reaches
    if any(ob.c(target) <= 0 for ob in obstacles):
        obstacles = obstacles[:0]
    scenario = Scenario(
        name="h",
        system=SingleIntegrator(2),
        target=target,
        initial_states=(state,),
        obstacles=obstacles,
        controllers={"qp_cdf": {"nominal": "lqr", "eta": 0.05}},
    )
    return scenario, state


CONTROLLERS = [
    ("qp_cdf", "cdf_exact"),
    ("qp_cdf", "piqp"),
    ("clf_cbf_qp", "piqp"),
    ("grad_rho", None),
]


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenes(), st.sampled_from(CONTROLLERS))
def test_controls_are_finite_bounded_and_feasible_when_solved(scene, cell):
    scenario, x = scene
    name, solver = cell
    controller = make_controller(name, scenario, solver=solver)
    controller.reset(scenario)
    u, info = controller.control(0.0, x)
    assert np.all(np.isfinite(u))
    assert np.max(np.abs(u)) <= 2.0 + 1e-12
    if info.qp_status is QPStatus.OPTIMAL:
        assert info.violation <= 1e-5  # piqp's default tolerance; cdf_exact is exact
