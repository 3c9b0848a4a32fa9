"""One hand-over for every controller: inside the scenario's radius, the LQR (unfiltered)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from cdfbench import make_controller
from cdfbench.bench.suites.dubins import dubins_scenario
from cdfbench.bench.suites.random_obstacles import random_scenarios
from cdfbench.controllers.base import QPStatus
from cdfbench.controllers.registry import CONTROLLERS

CASES = [  # controller, solver, scene
    ("qp_cdf", "cdf_exact", "planar"),
    ("qp_cdf", "piqp", "planar"),
    ("clf_cbf_qp", "cbf_exact", "planar"),
    ("clf_cbf_qp", "piqp", "planar"),
    ("grad_rho", None, "planar"),
    ("cbf_qp_native", "piqp", "car"),
    ("clf_cbf_qp_rotated", "cbf_exact", "planar"),
    ("apf", None, "planar"),
    ("nav_fn", None, "planar"),
    ("mpc_cbf", "piqp", "planar"),
    ("hocbf", "cbf_exact", "double"),
    ("qp_cdf", "cdf_exact", "double"),
    ("qp_cdf_position", "cdf_exact", "double"),
    ("planner", None, "planar"),
    ("qp_cdf_tv", "cdf_exact", "planar"),  # the time term's variants: their parents' hand-over
    ("clf_cbf_qp_tv", "cbf_exact", "planar"),
    ("hocbf_tv", "cbf_exact", "double"),
    ("mpc_cbf_tv", "piqp", "planar"),
    ("grad_rho_tv", None, "planar"),
    ("social_force", None, "planar"),
]
HAS_NO_HANDOVER = {"nominal"}  # the LQR everywhere: there is nothing to hand over


def scene(kind, radius):
    if kind == "car":
        return replace(dubins_scenario(), handover_radius=radius)
    system = "double_integrator" if kind == "double" else "single_integrator"
    field = random_scenarios(0, n_fields=1, systems=(system,))[0]
    return replace(field, handover_radius=radius)


def test_every_registered_controller_is_covered():
    assert {c for c, _, _ in CASES} | HAS_NO_HANDOVER == set(CONTROLLERS)


@pytest.mark.parametrize("name,solver,kind", CASES)
@pytest.mark.parametrize("radius", [0.05, 0.3])
def test_inside_the_radius_every_controller_applies_the_lqr(name, solver, kind, radius):
    scenario = scene(kind, radius)
    ctrl = make_controller(name, scenario, solver=solver)
    ctrl.reset(scenario)
    target = scenario.target
    offset = np.zeros(target.size)
    offset[:2] = [-0.6, 0.8]  # a unit vector (at rest for the double integrator)
    inside = target + 0.9 * radius * offset
    outside = target + 1.2 * radius * offset
    if kind == "car":
        heading = np.arctan2(*(target - inside)[::-1])
        inside, outside = np.append(inside, heading), np.append(outside, heading)
    _, info_in = ctrl.control(0.0, inside)
    assert info_in.qp_status is QPStatus.NO_QP and info_in.mode == "local"
    assert ctrl.params().get("eta", ctrl.params().get("goal_radius")) == radius
    fresh = make_controller(name, scenario, solver=solver)
    fresh.reset(scenario)
    _, info_out = fresh.control(0.0, outside)
    assert info_out.mode != "local"
    if kind == "planar":  # the unfiltered LQR (within the bounds at these distances)
        control, _ = ctrl.control(0.0, inside)
        assert control == pytest.approx(ctrl.lqr(inside), abs=1e-12)


def test_a_controller_parameter_overrides_the_scenarios_radius():
    scenario = scene("planar", 0.05)
    ctrl = make_controller("clf_cbf_qp", scenario, solver="cbf_exact", eta=0.0)
    ctrl.reset(scenario)
    _, info = ctrl.control(0.0, scenario.target + [0.01, 0.0])
    assert info.mode != "local" and ctrl.eta == 0.0


def test_the_report_reads_no_hand_over_as_none_not_as_uneven():
    import pandas as pd

    from cdfbench.report.markdown import handover_statement

    rows = pd.DataFrame({"suite": "s", "scenario": "a", "controller": ["qp_cdf", "apf", "nominal"],
                         "handover_radius": [0.05, 0.05, float("nan")]})  # fmt: skip
    text = handover_statement(rows)
    assert "UNEVEN" not in text and "no hand-over: nominal" in text
    rows.loc[1, "handover_radius"] = 0.01
    assert handover_statement(rows).startswith("UNEVEN")
