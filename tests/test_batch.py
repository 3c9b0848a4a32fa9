"""The batched path gives the one-at-a-time path's outcomes, step for step."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cdfbench import duffing_scenario, make_controller, rollout
from cdfbench.bench.suites.dubins import dubins_scenario
from cdfbench.bench.suites.random_obstacles import random_scenarios
from cdfbench.exceptions import CdfbenchError
from cdfbench.sim.batch import rollout_batch, supports
from cdfbench.sim.metrics import TAIL_TIME, tail_stats, trajectory_metrics

BATCH_COLUMNS = {
    "status", "n_steps", "qp_infeasible_steps", "min_clearance", "path_length",
    "control_effort", "final_state", "time_to_goal", "wall_time_s", "cpu_time_s", "tail_path",
    "tail_net", "tail_infeasible",
}  # fmt: skip


def assert_same_run(batch, i, scenario, traj, final_atol=1e-12, final_rtol=0.0):
    """Every column of the batch against the one-at-a-time run and its result row."""
    assert set(batch) == BATCH_COLUMNS  # a new column gets a comparison here
    assert 0.0 < batch["cpu_time_s"] and 0.0 < batch["wall_time_s"]  # the batch's timings
    row = trajectory_metrics(traj, scenario)
    assert batch["status"][i] == traj.status
    assert batch["n_steps"][i] == row["n_steps"]
    assert batch["qp_infeasible_steps"][i] == row["qp_infeasible_steps"]
    assert batch["min_clearance"][i] == pytest.approx(row["min_clearance"], rel=1e-9, abs=1e-12)
    assert batch["path_length"][i] == pytest.approx(row["path_length"], rel=1e-9, abs=1e-12)
    assert batch["control_effort"][i] == pytest.approx(row["control_effort"], rel=1e-9, abs=1e-12)
    tail = tail_stats(traj, scenario, TAIL_TIME)
    assert batch["tail_path"][i] == pytest.approx(tail["tail_path"], rel=1e-9, abs=1e-12)
    assert batch["tail_net"][i] == pytest.approx(tail["tail_net"], rel=1e-9, abs=1e-12)
    assert batch["tail_infeasible"][i] == tail["tail_infeasible"]
    if traj.status == "reached":
        assert batch["time_to_goal"][i] == pytest.approx(row["time_to_goal"], rel=1e-12)
    else:
        assert np.isnan(batch["time_to_goal"][i]) and np.isnan(row["time_to_goal"])
    if final_atol is not None:
        assert np.allclose(batch["final_state"][i], traj.x[-1], rtol=final_rtol, atol=final_atol)


@pytest.mark.parametrize("case", ["duffing", "random_field", "dubins", "random_car"])
def test_batched_equals_one_at_a_time(case):
    if case in ("duffing", "dubins", "random_car"):
        scenario = {
            "duffing": duffing_scenario,
            "dubins": dubins_scenario,
            "random_car": lambda: random_scenarios(1, n_fields=1, systems=("dubins",))[0],
        }[case]()
        x0s = np.array(scenario.initial_states)
    else:
        scenario = random_scenarios(0, n_fields=1, systems=("single_integrator",))[0]
        x0s = np.vstack([scenario.initial_states, [[0.31327024, 2.47653346]]])  # a stall too
    batch = rollout_batch(scenario, x0s, make_controller("qp_cdf", scenario, solver="cdf_exact"))
    for i, x0 in enumerate(x0s):
        traj = rollout(scenario, make_controller("qp_cdf", scenario, solver="cdf_exact"), x0)
        assert_same_run(batch, i, scenario, traj)
    if case == "random_field":
        assert "stalled" in batch["status"]


def test_unsupported_scenarios_say_so():
    from cdfbench.bench.scenario_files import load_scenario

    scenario = load_scenario(
        Path(__file__).parent.parent / "examples" / "dubins_three_obstacles.toml"
    )
    assert not supports(scenario)  # it has an ellipse
    assert supports(dubins_scenario())
    with pytest.raises(CdfbenchError, match="batched path covers"):
        rollout_batch(
            scenario,
            scenario.initial_states,
            make_controller("qp_cdf", scenario, solver="cdf_exact"),
        )


@pytest.mark.parametrize("case", ["duffing", "random_field", "dubins"])
def test_batched_clf_cbf_qp_equals_one_at_a_time(case):
    scenario = {
        "duffing": duffing_scenario,
        "random_field": lambda: random_scenarios(0, n_fields=1, systems=("single_integrator",))[0],
        "dubins": dubins_scenario,
    }[case]()
    x0s = np.array(scenario.initial_states)[:3]
    if case == "duffing":  # a start whose CLF-CBF QPs go infeasible (82 steps relaxed)
        x0s = np.vstack([x0s, [[-2.5, -2.5]]])
    batch = rollout_batch(scenario, x0s, make_controller("clf_cbf_qp", scenario, solver="daqp"))
    for i, x0 in enumerate(x0s):
        for solver in ("cbf_exact", "daqp"):
            traj = rollout(scenario, make_controller("clf_cbf_qp", scenario, solver=solver), x0)
            assert_same_run(batch, i, scenario, traj, final_atol=1e-9, final_rtol=1e-5)
    if case == "duffing":  # the relaxed QPs are exercised
        assert batch["qp_infeasible_steps"].sum() > 0


def test_small_qp_solver_matches_quadprog():
    import qpsolvers

    from cdfbench.solvers.cbf_exact import cold_start, solve_small_qp

    rng = np.random.default_rng(0)
    infeasible = 0
    for _ in range(1000):
        n, k = int(rng.integers(1, 4)), int(rng.integers(1, 9))
        H = rng.uniform(0.5, 100, size=n)
        q = rng.normal(size=n) * 3
        G = np.vstack([rng.normal(size=(k, n)), np.eye(n), -np.eye(n)])
        h = np.concatenate([rng.normal(size=k), 2 * np.ones(2 * n)])
        w = np.zeros(n)
        found = solve_small_qp(H, q, G, h, w, cold_start())
        ref = qpsolvers.solve_qp(np.diag(H), q, G, h, solver="quadprog")
        warm = cold_start()  # a warm start from a wrong set gives the same answer
        warm[0], warm[1] = 1, int(rng.integers(0, len(h)))
        w2 = np.zeros(n)
        assert solve_small_qp(H, q, G, h, w2, warm) == found
        if found:
            assert np.array_equal(w, w2) or np.max(np.abs(w - w2)) < 1e-12
        assert found == (ref is not None)
        if ref is None:
            infeasible += 1
        else:
            assert np.max(np.abs(w - ref)) < 1e-8
    assert 100 < infeasible < 900


def test_relaxed_small_qp_matches_quadprog():
    """The exact relaxed CLF-CBF QP (slacks on rows 1..K, weight W) against quadprog on the
    QP that cdfbench.solvers.qp.relax_rows builds, on random instances whose hard QP is
    infeasible."""
    import qpsolvers

    from cdfbench.solvers.cbf_exact import cold_start, solve_relaxed_qp, solve_small_qp
    from cdfbench.solvers.qp import relax_rows

    rng = np.random.default_rng(1)
    weight, compared = 1e3, 0
    for _ in range(600):
        n, k = int(rng.integers(1, 4)), int(rng.integers(1, 6))
        H = rng.uniform(0.5, 100, size=n)
        q = rng.normal(size=n) * 3
        clf = np.append(rng.normal(size=n - 1), -1.0)[None, :] if n > 1 else -np.ones((1, 1))
        G = np.vstack([clf, rng.normal(size=(k, n)), np.eye(n), -np.eye(n)])
        h = np.concatenate([rng.normal(size=1 + k) * 2, 2 * np.ones(2 * n)])
        w = np.zeros(n)
        if solve_small_qp(H, q, G, h, w, cold_start()):
            continue
        largest = solve_relaxed_qp(H, q, G, h, 1, k, weight, w)
        problem = qpsolvers.Problem(np.diag(H), q, G, h)
        ref = qpsolvers.solve_problem(relax_rows(problem, np.arange(1, 1 + k), weight), "quadprog")
        if not ref.found:  # the hard rows alone (CLF and box) are infeasible
            assert largest == -1.0
            continue
        compared += 1
        assert np.max(np.abs(w - ref.x[:n])) < 1e-7
        assert largest == pytest.approx(max(ref.x[n:].max(), 0.0), abs=1e-7)
    assert compared > 100


@pytest.mark.parametrize("case", ["random_field", "random_car"])
def test_batched_grad_rho_equals_one_at_a_time(case):
    """grad rho's compiled step (the batched loop's and control()'s) gives the one-at-a-time
    outcomes step for step, timeouts included; off the paths it equals the density's numpy
    gradient, the LQR near the goal and the rescaling (the independent check of the step)."""
    from cdfbench.studies.basins import start_grid

    system = "single_integrator" if case == "random_field" else "dubins"
    scenario = random_scenarios(0, n_fields=1, systems=(system,))[0]
    states, _, inside = start_grid(scenario, 8)
    x0s = states[~inside][::3]
    batch = rollout_batch(scenario, x0s, make_controller("grad_rho", scenario))
    grazing = 0
    for i, x0 in enumerate(x0s):
        traj = rollout(scenario, make_controller("grad_rho", scenario), x0)
        # the car amplifies the last bit of its heading law (numpy's and the compiled one
        # differ by an ulp): to 1e-5 in the end state of a reached run, to 1e-5..1e-2 in one
        # that circles until the timeout (its heading at ~200 rad). For the car the outcome
        # is compared exactly, the clearance to 1e-6 (not after a timeout), and the step
        # count exactly unless the arrival grazes the goal ball (enters it, or passes it
        # before, within GRAZE of its edge): there 1e-5 decides the step
        if case == "random_car":
            assert batch["status"][i] == traj.status
            if batch["n_steps"][i] != len(traj.infos):
                assert traj.status == "reached" and grazes_the_goal(traj, scenario)
                grazing += 1
            if traj.status != "timeout":
                clearance = trajectory_metrics(traj, scenario)["min_clearance"]
                assert batch["min_clearance"][i] == pytest.approx(clearance, abs=1e-6)
        else:  # the same compiled step on both paths: the same floats
            assert_same_run(batch, i, scenario, traj, final_atol=0.0, final_rtol=0.0)
    assert len(set(batch["status"])) > 1  # more than one outcome is exercised
    assert grazing <= 2 < len(x0s) - 10  # a broken law would move far more step counts
    if case == "random_field":
        ctrl = make_controller("grad_rho", scenario)
        ctrl.reset(scenario)
        assert ctrl._compiled is not None
        rng = np.random.default_rng(0)
        near = ctrl.target + rng.uniform(-1, 1, size=(30, 2)) * ctrl.goal_radius
        modes = set()
        for x in np.vstack([rng.uniform([0, -4], [10, 4], size=(300, 2)), near]):
            u, info = ctrl.control(0.0, x)
            expected, reference = ctrl._general_step(x)
            assert info.mode == reference.mode
            modes.add(info.mode)
            assert np.allclose(u, expected, rtol=1e-12, atol=1e-300)
        assert modes == {"local", "closed_form"}


GRAZE = 1e-3  # of a distance to the goal, against goal tolerances of 0.025


def grazes_the_goal(traj, scenario):
    """A run whose distance to the goal came within GRAZE of the tolerance from outside, or
    entered the ball by less than GRAZE: a 1e-5 change of its path can move the arrival."""
    distance = np.array([scenario.distance_to_goal(x) for x in traj.x])
    tol = scenario.goal_tolerance
    missed_by = distance[:-1].min() - tol
    entered_by = tol - distance[-1]
    return missed_by < GRAZE or entered_by < GRAZE


def test_small_qp_solver_on_nearly_degenerate_qps():
    """Rows through the unconstrained optimum's neighbourhood and small costs: the wrong
    active sets then have multipliers just below zero, which must still be refused."""
    import qpsolvers

    from cdfbench.solvers.cbf_exact import cold_start, solve_small_qp

    rng = np.random.default_rng(11)
    compared = 0
    for _ in range(2000):
        n, k = int(rng.integers(2, 4)), int(rng.integers(2, 6))
        H = rng.uniform(0.5, 2.0, size=n)
        q = rng.normal(size=n) * 1e-2
        w_free = -q / H
        G = rng.normal(size=(k, n))
        h = G @ w_free + rng.normal(size=k) * 1e-3  # each row within 1e-3 of the optimum
        w = np.zeros(n)
        found = solve_small_qp(H, q, G, h, w, cold_start())
        ref = qpsolvers.solve_qp(np.diag(H), q, G, h, solver="quadprog")
        assert found == (ref is not None)
        if found:
            assert np.max(np.abs(w - ref)) < 1e-9
            compared += 1
    assert compared > 1500


def test_batched_car_collisions_equal_one_at_a_time():
    """Random headings make the car under QP-CDF collide with the paper's heading law (it
    drives at |u| whatever the heading error): collisions, their clearance and step, as one
    at a time. The aligned law avoids them from the same starts."""
    aligned = random_scenarios(0, n_fields=1, systems=("dubins",))[0]
    scenario = replace(aligned, heading={**aligned.heading, "speed": "paper"})
    x0s = np.array(
        [
            [0.04362499146542287, 2.610434542726609, -1.1126214046256604],
            [0.1855419844806947, 0.9027556576068978, 3.0368815266664138],
            [0.025354322475725888, -1.138548746646266, 2.440953949430197],
            scenario.initial_states[0],
        ]
    )
    batch = rollout_batch(scenario, x0s, make_controller("qp_cdf", scenario, solver="cdf_exact"))
    for i, x0 in enumerate(x0s):
        traj = rollout(scenario, make_controller("qp_cdf", scenario, solver="cdf_exact"), x0)
        assert_same_run(batch, i, scenario, traj)
    assert list(batch["status"][:3]) == ["collision"] * 3
    assert np.all((batch["min_clearance"][:3] < 0) & (batch["min_clearance"][:3] > -0.02))
    safe = rollout_batch(aligned, x0s, make_controller("qp_cdf", aligned, solver="cdf_exact"))
    assert "collision" not in set(safe["status"]) and np.all(safe["min_clearance"] > 0)
    for i, x0 in enumerate(x0s):  # the aligned law, compiled and one at a time
        traj = rollout(aligned, make_controller("qp_cdf", aligned, solver="cdf_exact"), x0)
        assert_same_run(safe, i, aligned, traj, final_atol=1e-9)


@pytest.mark.parametrize("name", ["qp_cdf", "clf_cbf_qp"])
def test_one_row_builder_gives_both_paths_the_same_row(name):
    """sim.runs.run_starts builds the rows of both paths with sim.metrics (one vocabulary,
    RUN_METRICS): batched and one at a time, every start's row has the same columns, the
    same status and step count, and the same numbers to rounding."""
    from cdfbench.sim.metrics import OUTCOMES, RUN_METRICS
    from cdfbench.sim.runs import run_starts

    scenario = random_scenarios(3, n_fields=1, n_starts=6, systems=("single_integrator",))[0]
    solver = "cdf_exact" if name == "qp_cdf" else "daqp"

    def controller():
        return make_controller(name, scenario, solver=solver)

    batched, b_seconds, b_steps = run_starts(scenario, controller, scenario.initial_states,
                                             batched=True)  # fmt: skip
    single, _, s_steps = run_starts(scenario, controller, scenario.initial_states, batched=False)
    assert b_steps == s_steps > 0 and b_seconds > 0
    for b, s in zip(batched, single, strict=True):
        assert tuple(b) == tuple(s) == RUN_METRICS
        assert b["status"] == s["status"] and b["status"] in OUTCOMES
        assert b["n_steps"] == s["n_steps"] and b["tail_infeasible"] == s["tail_infeasible"]
        for key in RUN_METRICS[1:]:
            assert b[key] == pytest.approx(s[key], rel=1e-9, abs=1e-12, nan_ok=True), key
