"""The paper's two examples at the table's defaults: safe, and at the target in time."""

from __future__ import annotations

import numpy as np
import pytest

from cdfbench import dubins_scenario, duffing_scenario, make_controller, rollout
from cdfbench.controllers.base import QPStatus
from cdfbench.model.obstacles import min_clearance
from cdfbench.studies.paper import paper_setting


@pytest.mark.parametrize("start", range(7))
def test_duffing_every_start_is_safe_and_reaches(start):
    scenario = paper_setting(duffing_scenario())
    x0 = scenario.initial_states[start]
    traj = rollout(scenario, make_controller("qp_cdf", scenario, solver="piqp"), x0)
    assert traj.status == "reached", traj.message
    assert min_clearance(scenario.obstacles, traj.x).min() > 0
    assert traj.t[-1] < scenario.horizon
    modes = {info.mode for info in traj.infos}
    assert modes == {"qp", "local"}  # the LQR took over near the target


def test_dubins_is_safe_and_reaches():
    scenario = paper_setting(dubins_scenario())
    traj = rollout(
        scenario, make_controller("qp_cdf", scenario, solver="piqp"), scenario.initial_states[0]
    )
    assert traj.status == "reached"
    assert min_clearance(scenario.obstacles, traj.x).min() > 0
    assert np.all(np.abs(traj.u[:, 1]) <= 10.0)
    assert all(info.qp_status in (QPStatus.OPTIMAL, QPStatus.NO_QP) for info in traj.infos)
    # the straight line to the goal crosses both obstacles: the car must have turned
    assert np.ptp(traj.x[:, 1]) > 1.0
