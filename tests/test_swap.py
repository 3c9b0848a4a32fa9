"""The multi-agent position swap (issue 33, decision H24)."""

from __future__ import annotations

import numpy as np
import pytest

from cdfbench.controllers import make_controller
from cdfbench.exceptions import ScenarioError
from cdfbench.sim.swap import BODY, CIRCLE, pair_clearance, run_swap, swap_positions


@pytest.mark.parametrize("n", [2, 4, 8, 16])
def test_the_agents_start_on_the_circle_apart_and_go_to_the_antipodes(n):
    starts, targets = swap_positions(n, seed=3)
    np.testing.assert_allclose(np.linalg.norm(starts, axis=1), CIRCLE)
    np.testing.assert_allclose(targets, -starts)
    assert pair_clearance(starts, starts) > 0  # no two bodies touch at the start
    again, _ = swap_positions(n, seed=3)
    np.testing.assert_array_equal(starts, again)
    assert not np.array_equal(starts, swap_positions(n, seed=4)[0])


@pytest.mark.parametrize("n", [1, 17, 4.0])
def test_a_bad_agent_count_is_refused(n):
    with pytest.raises(ScenarioError, match="2..16 agents"):
        swap_positions(n)


def test_the_contact_test_between_two_moving_agents_is_exact():
    """Against 20,001 instants of the step, including pairs that pass through each other
    between two clear samples."""
    rng = np.random.default_rng(5)
    s = np.linspace(0.0, 1.0, 20001)[:, None, None]
    passed_through = 0
    for _ in range(40):
        x0 = rng.uniform(-2, 2, (3, 2))
        x1 = x0 + rng.uniform(-3, 3, (3, 2))
        path = x0 + s * (x1 - x0)  # every agent's position at each instant
        gaps = [np.linalg.norm(path[:, i] - path[:, j], axis=1).min() - 2 * BODY
                for i in range(3) for j in range(i + 1, 3)]  # fmt: skip
        assert pair_clearance(x0, x1) == pytest.approx(min(gaps), abs=1e-6)
        ends = min(pair_clearance(x0, x0), pair_clearance(x1, x1))
        passed_through += ends > 0 and min(gaps) <= 0
    assert passed_through >= 1


def _maker(name, **params):
    solver = {"qp_cdf": "cdf_exact", "qp_cdf_tv": "cdf_exact", "clf_cbf_qp_tv": "cbf_exact"}
    return lambda scene: make_controller(name, scene, solver.get(name), **params)


def test_the_nominal_agents_collide_and_qp_cdf_agents_swap():
    nominal = run_swap(_maker("nominal"), 4)
    assert nominal.status == "collision" and nominal.min_clearance <= 0
    swapped = run_swap(_maker("qp_cdf"), 4)
    assert swapped.status == "reached" and swapped.reached == 4 and swapped.min_clearance > 0
    final = swapped.paths[-1]
    _, targets = swap_positions(4)
    assert np.all(np.linalg.norm(final - targets, axis=1) <= 0.05)
    assert swapped.time == pytest.approx((len(swapped.paths) - 1) * 0.01)


def test_an_agent_with_the_time_term_sees_the_others_moving_at_their_last_velocities():
    seen = []

    def make(scene):
        controller = make_controller("clf_cbf_qp_tv", scene, "cbf_exact")
        follow = controller.follow

        def recording(snapshot):
            seen.append((snapshot.obstacles[0].center.copy(), snapshot.obstacle_velocities[0]))
            follow(snapshot)

        controller.follow = recording
        return controller

    run = run_swap(make, 2)
    # agent 0 sees agent 1: at step k its position and the velocity of step k - 1
    steps = len(run.paths) - 1
    k = steps // 2
    position, velocity = seen[2 * k]  # two agents a step, agent 0 first
    np.testing.assert_allclose(position, run.paths[k][1])
    np.testing.assert_allclose(velocity, (run.paths[k][1] - run.paths[k - 1][1]) / 0.01)
