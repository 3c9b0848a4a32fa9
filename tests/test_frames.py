"""Frame invariance: the scene mapped by an orthogonal frame change gives the same runs."""

from __future__ import annotations

import numpy as np
import pytest

from cdfbench import make_controller, rollout
from cdfbench.bench.suites.random_obstacles import random_scenarios
from cdfbench.model.obstacles import Ellipse
from cdfbench.sim.metrics import trajectory_metrics
from cdfbench.studies.frames import (
    BOX_FRAMES,
    FRAMES,
    frame_runs,
    frame_spread,
    frames_markdown,
    rotation,
    transform,
)

SOLVER = {"qp_cdf": "cdf_exact", "clf_cbf_qp": "cbf_exact", "grad_rho": None}


REFERENCE: dict = {}  # the unmoved scene's runs, shared by the frames


def reference_outcomes(scenario, name):
    key = (scenario.name, name)
    if key not in REFERENCE:
        REFERENCE[key] = outcomes(scenario, name)
    return REFERENCE[key]


def outcomes(scenario, name):
    runs = []
    for x0 in scenario.initial_states:
        traj = rollout(scenario, make_controller(name, scenario, solver=SOLVER[name]), x0)
        m = trajectory_metrics(traj, scenario)
        runs.append((m["status"], m["n_steps"], m["min_clearance"]))
    return runs


@pytest.fixture(scope="module", params=["single_integrator", "dubins_random_heading"])
def field(request):
    return random_scenarios(0, n_fields=1, systems=(request.param,))[0]


@pytest.mark.parametrize("name", SOLVER)
@pytest.mark.parametrize("frame", BOX_FRAMES)
def test_runs_are_invariant_under_the_box_symmetries(field, name, frame):
    """Rotations by multiples of 90 degrees and reflections keep the input box: outcome,
    time to goal (1e-6 relative) and clearance are those of the unmoved scene. QP-CDF's
    clearance moves by O(eps) where the frame reverses an axis: Algorithm 1's forward
    differences z_j = x + eps e_j become backward ones (decision F1; on field 0, 6e-4 per
    reversed axis at eps = 1e-3, 7e-6 at 1e-5)."""
    reference = reference_outcomes(field, name)
    moved = outcomes(transform(field, BOX_FRAMES[frame], frame), name)
    reversed_axes = {"swap": 0, "flip_x": 1, "rot90": 1, "rot270": 1, "rot180": 2}[frame]
    tolerance = 1e-3 * reversed_axes if name == "qp_cdf" else 1e-6  # eps = 1e-3 per axis
    tolerance = max(tolerance, 1e-6)
    for (status, steps, clearance), (status_m, steps_m, clearance_m) in zip(reference, moved):
        assert status_m == status
        assert steps_m == pytest.approx(steps, rel=1e-6)
        assert clearance_m == pytest.approx(clearance, abs=tolerance)


def test_qp_cdfs_frame_dependence_is_its_forward_difference():
    """The clearance moved by a reflection shrinks with eps: it is the difference scheme."""
    field = random_scenarios(0, n_fields=1, systems=("single_integrator",))[0]
    flipped = transform(field, BOX_FRAMES["flip_x"], "flip_x")
    gaps = []
    for eps in (1e-3, 1e-5):
        a, b = (
            trajectory_metrics(
                rollout(s, make_controller("qp_cdf", s, "cdf_exact", eps=eps), s.initial_states[0]),
                s,
            )["min_clearance"]
            for s in (field, flipped)
        )
        gaps.append(abs(a - b))
    assert gaps[0] > 1e-4 and gaps[1] < gaps[0] / 30


@pytest.mark.parametrize("name", SOLVER)
def test_outcomes_survive_an_arbitrary_rotation(field, name):
    """30 degrees: the box turns with the frame, so times move; on this field the outcomes
    stay (other fields show QP-CDF's do not always: the report's frame table)."""
    reference = reference_outcomes(field, name)
    moved = outcomes(transform(field, rotation(30), "rot30"), name)
    assert [s for s, _, _ in moved] == [s for s, _, _ in reference]


def test_transform_maps_every_obstacle_function_and_heading(rng):
    ellipse = Ellipse((1.0, -0.5), (1.2, 0.4), angle=0.3, sensing_margin=0.2)
    car = random_scenarios(0, n_fields=1, systems=("dubins_random_heading",))[0]
    scene = car.__class__(**{**car.__dict__, "obstacles": (*car.obstacles, ellipse)})
    points = rng.uniform(-3.0, 8.0, (200, 2))
    for name, M in FRAMES.items():
        moved = transform(scene, M, name)
        for ob, ob_m in zip(scene.obstacles, moved.obstacles):
            assert type(ob_m) is type(ob)
            assert np.allclose(ob_m.c(points @ M.T), ob.c(points), atol=1e-12)
            assert np.allclose(ob_m.b(points @ M.T), ob.b(points), atol=1e-12)
        assert np.allclose(moved.target, M @ scene.target)
        for x0, x0_m in zip(scene.initial_states, moved.initial_states):
            heading = np.array([np.cos(x0[2]), np.sin(x0[2])])
            assert np.allclose([np.cos(x0_m[2]), np.sin(x0_m[2])], M @ heading)


def test_the_spread_table_counts_changed_outcomes():
    scene = random_scenarios(0, n_fields=1, n_starts=2, systems=("single_integrator",))[0]
    variants = {"grad_rho": ("grad_rho", {}, {})}
    runs = frame_runs([scene], variants)
    assert len(runs) == 2 * len(FRAMES)
    spread = frame_spread(runs)
    assert spread.loc[0, "starts"] == 2 and spread.loc[0, "box_changed"] == 0
    runs.loc[(runs["frame"] == "rot30") & (runs["start_index"] == 1), "status"] = "stalled"
    changed = frame_spread(runs)
    assert changed.loc[0, "turned_changed"] == 1 and changed.loc[0, "box_changed"] == 0
    assert "| random_single_integrator | grad_rho | 2 | 0 | 1 |" in frames_markdown(changed)
