"""Every metric on hand-made trajectories with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cdfbench import Scenario, SingleIntegrator, Sphere
from cdfbench.controllers.base import QPStatus, StepInfo
from cdfbench.report.stats import shifted_geometric_mean, wilson_interval
from cdfbench.sim.metrics import trajectory_metrics
from cdfbench.sim.rollout import Trajectory


def plane(target, start, sphere, dt):
    """A single-integrator scene with one circle (centre, radius, sensing radius)."""
    centre, radius, sensing = sphere
    return Scenario(
        name="m",
        system=SingleIntegrator(2),
        target=target,
        initial_states=(start,),
        obstacles=(Sphere(centre, radius, sensing),),
        dt=dt,
        horizon=10.0,
    )


def test_metrics_of_a_straight_run():
    scenario = plane(target=(4.0, 0.0), start=(0.0, 0.0), sphere=((2.0, 2.0), 1.0, 1.5), dt=0.5)
    x = np.array([[0, 0], [1, 0], [2, 0], [3, 0], [4, 0]], dtype=float)
    u = np.array([[2, 0], [2, 0], [2, 0], [2, 0]], dtype=float)
    infos = [
        StepInfo(QPStatus.OPTIMAL, "piqp", build_time=1e-6, solve_time=s * 1e-6)
        for s in (10, 20, 30, 40)
    ]
    infos[1] = StepInfo(
        QPStatus.INFEASIBLE, "piqp", solve_time=20e-6, relaxation=0.3, fallback_used=True
    )
    traj = Trajectory(t=0.5 * np.arange(5), x=x, u=u, infos=infos, status="reached")
    m = trajectory_metrics(traj, scenario)
    assert m["status"] == "reached" and m["success"] and not m["collided"]
    assert m["time_to_goal"] == 2.0
    assert m["path_length"] == pytest.approx(4.0)
    assert m["final_distance"] == 0.0
    assert m["min_clearance"] == pytest.approx(1.0)  # at (2, 0): distance 2 to the centre
    assert m["control_effort"] == pytest.approx(4 * 4 * 0.5)
    assert m["max_abs_u"] == 2.0 and m["smoothness"] == 0.0
    # (1, 0) and (3, 0) are sqrt(5) = 2.24 > 1.5 from the centre; (2, 0) is 2 > 1.5: none inside
    assert m["time_in_sensing"] == 0.0
    assert m["qp_steps"] == 4 and m["qp_infeasible_steps"] == 1 and m["fallback_steps"] == 1
    assert m["max_relaxation"] == 0.3
    assert m["solve_time_median_us"] == pytest.approx(25.0)
    assert m["solve_time_max_us"] == pytest.approx(40.0)


def test_metrics_of_a_collision_and_sensing_time():
    scenario = plane(target=(4.0, 0.0), start=(0.0, 0.0), sphere=((2.0, 0.0), 0.5, 1.2), dt=1.0)
    x = np.array([[0, 0], [1, 0], [1.6, 0]], dtype=float)
    u = np.array([[1, 0], [0.6, 0]])
    infos = [StepInfo(QPStatus.NO_QP, mode="closed_form")] * 2
    m = trajectory_metrics(Trajectory(np.arange(3.0), x, u, infos, "collision"), scenario)
    assert m["collided"] and m["status"] == "collision"
    assert m["min_clearance"] == pytest.approx(-0.1)
    assert math.isnan(m["time_to_goal"])
    assert m["time_in_sensing"] == 1.0  # (1, 0) is in the ring; (1.6, 0) is inside
    assert m["smoothness"] == pytest.approx(0.16)
    assert m["qp_steps"] == 0 and math.isnan(m["solve_time_median_us"])


def test_time_in_sensing_counts_each_sample_held_for_dt():
    """A start inside the ring, then out: the first sample counts dt, the last none."""
    scenario = plane(target=(-4.0, 0.0), start=(1.0, 0.0), sphere=((2.0, 0.0), 0.5, 1.2), dt=0.5)
    x = np.array([[1.0, 0], [0.9, 0], [0.5, 0], [0.0, 0]])  # in, in, out, out
    u = np.array([[-0.2, 0], [-0.8, 0], [-1.0, 0]])
    infos = [StepInfo(QPStatus.NO_QP, mode="closed_form")] * 3
    m = trajectory_metrics(Trajectory(0.5 * np.arange(4), x, u, infos, "timeout"), scenario)
    assert m["time_in_sensing"] == 2 * 0.5
    back = np.array([[0.0, 0], [0.5, 0], [0.9, 0], [1.0, 0]])  # out, out, in, in
    m = trajectory_metrics(Trajectory(0.5 * np.arange(4), back, -u, infos, "timeout"), scenario)
    assert m["time_in_sensing"] == 1 * 0.5  # the last sample is not held
    assert m["mean_clearance"] == pytest.approx(
        np.mean(np.linalg.norm(back - [2, 0], axis=1)) - 0.5
    )


def test_wilson_interval():
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.2775, abs=1e-3)
    lo, hi = wilson_interval(10, 10)
    assert hi == pytest.approx(1.0) and lo == pytest.approx(0.7225, abs=1e-3)
    lo, hi = wilson_interval(5, 10)
    assert lo == pytest.approx(0.2366, abs=1e-3) and hi == pytest.approx(0.7634, abs=1e-3)


@pytest.mark.parametrize("k,n", [(0, 1), (3, 7), (50, 100), (999, 1000), (1000, 1000)])
def test_wilson_interval_equals_the_score_formula(k, n):
    """scipy's interval against the Wilson score formula written out (z = Phi^-1(0.975))."""
    z = 1.959963984540054
    p = k / n
    centre = (p + z**2 / (2 * n)) / (1 + z**2 / n)
    half = z * math.sqrt(p * (1 - p) / n + z**2 / (4 * n**2)) / (1 + z**2 / n)
    lo, hi = wilson_interval(k, n)
    assert lo == pytest.approx(max(0.0, centre - half), abs=1e-12)
    assert hi == pytest.approx(min(1.0, centre + half), abs=1e-12)


def test_shifted_geometric_mean():
    assert shifted_geometric_mean([5.0, 5.0]) == pytest.approx(5.0)
    assert shifted_geometric_mean([0.0, 30.0]) == pytest.approx(math.sqrt(10 * 40) - 10)


def test_path_length_follows_the_path_not_the_displacement():
    scenario = plane(target=(1.0, 1.0), start=(0.0, 0.0), sphere=((5.0, 5.0), 0.5, 1.0), dt=1.0)
    x = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])  # an L: length 2, displacement 1.41
    u = np.array([[1.0, 0.0], [0.0, 1.0]])
    infos = [StepInfo(QPStatus.NO_QP, mode="closed_form")] * 2
    m = trajectory_metrics(Trajectory(np.arange(3.0), x, u, infos, "reached"), scenario)
    assert m["path_length"] == pytest.approx(2.0)
    assert m["control_effort"] == pytest.approx(2.0)  # sum ||u||^2 dt


def test_qp_columns_count_what_they_say():
    """Solver failures, infeasible steps, the largest violation and the solve and build
    time quantiles, each from steps made to tell them apart."""
    scenario = plane(target=(9.0, 0.0), start=(0.0, 0.0), sphere=((5.0, 5.0), 0.5, 1.0), dt=1.0)
    statuses = [QPStatus.OPTIMAL] * 6 + [QPStatus.INFEASIBLE] * 3 + [QPStatus.SOLVER_ERROR]
    solve_us = [1, 2, 3, 4, 5, 6, 7, 8, 9, 100]
    build_us = [10, 20, 30, 40, 50, 60, 70, 80, 90, 1000]
    violations = [0.0, 1e-9, 3e-7, 2e-8, 0.0, 1e-10, math.nan, math.nan, math.nan, math.nan]
    infos = [
        StepInfo(
            status,
            "piqp",
            build_time=b * 1e-6,
            solve_time=s * 1e-6,
            violation=v,
            fallback_used=status is not QPStatus.OPTIMAL,
        )  # fmt: skip
        for status, s, b, v in zip(statuses, solve_us, build_us, violations)
    ]
    x = np.column_stack([np.arange(11.0), np.zeros(11)])
    u = np.ones((10, 2))
    m = trajectory_metrics(Trajectory(np.arange(11.0), x, u, infos, "timeout"), scenario)
    assert m["qp_steps"] == 10 and m["qp_infeasible_steps"] == 3 and m["solver_failures"] == 1
    assert m["fallback_steps"] == 4
    assert m["max_violation"] == 3e-7
    assert m["solve_time_median_us"] == pytest.approx(5.5)
    assert m["solve_time_p95_us"] == pytest.approx(9 + 0.55 * (100 - 9))  # linear, as numpy
    assert m["solve_time_max_us"] == pytest.approx(100.0)
    assert m["build_time_median_us"] == pytest.approx(55.0)
    assert m["build_time_p95_us"] == pytest.approx(90 + 0.55 * (1000 - 90))
