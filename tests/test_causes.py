"""Failure causes: the collinear CLF-CBF-QP stall is a boundary equilibrium, a run that
stops at a trap of rho is a trap, and the tail rules tell a cycle from travel."""

from __future__ import annotations

import pandas as pd
from test_baselines import collinear_scenario

from cdfbench.bench.suites import suite_scenarios
from cdfbench.controllers import make_controller
from cdfbench.model.critical_points import traps
from cdfbench.sim.batch import rollout_batch
from cdfbench.sim.causes import failure_causes
from cdfbench.studies.diagnose import design_controller


def _rows(status, final, tail=(0.0, 0.0, 0)):
    return pd.DataFrame(
        [{"status": status, "final_x1": final[0], "final_x2": final[1], "tail_path": tail[0],
          "tail_net": tail[1], "tail_infeasible": tail[2]}]
    )  # fmt: skip


def test_the_collinear_clf_cbf_qp_stall_is_a_boundary_equilibrium():
    scenario = collinear_scenario()
    controller = make_controller("clf_cbf_qp", scenario, solver="cbf_exact")
    out = rollout_batch(scenario, [(-3.0, 0.0)], controller)
    assert out["status"][0] == "stalled"
    rows = _rows("stalled", out["final_state"][0])
    cause = failure_causes(scenario, rows, design_controller(scenario, "clf_cbf_qp"))
    assert cause == ["boundary_equilibrium"]
    # the same place off the line, where the pulls are not opposed, is not one
    assert failure_causes(scenario, _rows("stalled", (-1.0, 1.2))) == ["stopped_elsewhere"]


def test_a_stall_at_a_trap_of_rho_is_a_trap():
    scene = suite_scenarios("random_obstacles", 0)[0]  # field 0: traps where rings overlap
    controller = design_controller(scene, "qp_cdf")
    trap = traps(controller.density)[0]
    assert failure_causes(scene, _rows("stalled", trap + 0.05), controller) == ["trap"]
    assert failure_causes(scene, _rows("stalled", (0.0, 3.0)), controller) == ["stopped_elsewhere"]


def test_tail_rules():
    scene = collinear_scenario()
    far = (-3.0, 2.5)
    assert failure_causes(scene, _rows("timeout", far, (4.0, 0.1, 0))) == ["periodic_tail"]
    assert failure_causes(scene, _rows("timeout", far, (4.0, 3.0, 0))) == ["moving_at_horizon"]
    assert failure_causes(scene, _rows("timeout", far, (4.0, 3.0, 400))) == ["infeasible_sliding"]
    assert failure_causes(scene, _rows("reached", far)) == [""]
    assert failure_causes(scene, _rows("collision", far)) == ["collision"]


def test_creeping_solver_failures_and_density_controllers_on_an_edge():
    scene = collinear_scenario()
    far = (-3.0, 2.5)
    # 0.02 in 5 s: 0.004 units/s, below the creeping speed, not a cycle (net ~ path)
    assert failure_causes(scene, _rows("timeout", far, (0.021, 0.02, 0))) == ["creeping"]
    rows = _rows("stalled", far)
    rows["tail_solver_failures"] = 200  # the stall window: 2 s of failures
    assert failure_causes(scene, rows) == ["solver_failure"]
    # grad rho stopped on the obstacle's edge in front of it: rho ~ 0 there, no CLF, so
    # not Reis et al.'s equilibrium (the same place is one for CLF-CBF-QP)
    edge = _rows("stalled", (-1.0, 0.0))
    assert failure_causes(scene, edge, design_controller(scene, "grad_rho")) != [
        "boundary_equilibrium"
    ]
    assert failure_causes(scene, edge, design_controller(scene, "clf_cbf_qp")) == [
        "boundary_equilibrium"
    ]
