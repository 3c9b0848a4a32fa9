"""The robustness study: levels applied to scenes, its tables, and the mechanism its
report gives for QP-CDF's noisy collisions."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from cdfbench import Circle, Scenario, make_controller
from cdfbench.exceptions import CdfbenchError
from cdfbench.model.perturbation import NOMINAL
from cdfbench.model.systems import SingleIntegrator
from cdfbench.report.robustness_tables import first_crossing, paired_against, summarise
from cdfbench.studies.robustness import check_sweep, perturbed, robustness_scenes, run_sweeps
from cdfbench.studies.study import study_scenes


def test_the_default_scenes_are_the_study_evaluation_scenes():
    mine = robustness_scenes("single_integrator", 100, 3, 4)
    theirs = study_scenes("single_integrator", 100, 3, 4)
    assert [s.fingerprint() for s in mine] == [s.fingerprint() for s in theirs]
    corridor = robustness_scenes("corridor", 0, 2, 3)
    assert len(corridor) == 2 and len(corridor[0].initial_states) == 3


def test_levels_map_onto_the_scenario():
    scene = study_scenes("single_integrator", 100, 1, 2)[0]
    assert perturbed(scene, {"measurement_noise.sigma": 0.0}, seed=5).perturbation == NOMINAL
    assert perturbed(scene, {"control_period": 0.0}).fingerprint() == scene.fingerprint()
    noisy = perturbed(scene, {"measurement_noise.sigma": 0.02}, seed=5).perturbation
    assert (noisy.noise, noisy.noise_scale, noisy.seed) == ("gaussian", (0.02,), 5)
    pushed = perturbed(scene, {"disturbance.bias": 0.3, "control_delay": 0.05}).perturbation
    assert (pushed.disturbance, pushed.disturbance_scale, pushed.control_delay) == (
        "bias", (0.3,), 0.05)  # fmt: skip
    assert pushed.seed == 0  # a bias draws nothing
    coarse = perturbed(scene, {"dt": 0.02, "integrator": "rk4"})
    assert (coarse.dt, coarse.integrator, coarse.horizon) == (0.02, "rk4", scene.horizon)
    for bad, message in (
        ({"noise.sigma": [0.1]}, "no parameter 'noise.sigma'"),
        ({"dt": ["x"]}, "takes numbers"),
        ({"integrator": ["heun"]}, "must be 'euler' or 'rk4'"),
        ({"disturbance.sigma": [0.1], "disturbance.bias": [0.1]}, "the same perturbation"),
        ({}, "one or two"),
        ({"dt": [0.01, 0.010]}, "repeats a value"),
    ):
        with pytest.raises(CdfbenchError, match=message):
            check_sweep(bad)


def synthetic_runs():
    """Two controllers, two fields of 50 starts, three noise levels; 'b' collides in 0,
    1 (exactly 1%) and 10 of the 100 starts, 'a' never."""
    rows = []
    for level_index, sigma in enumerate((0.0, 0.01, 0.05)):
        for field in range(2):
            for start in range(50):
                for name in ("a", "b"):
                    if level_index == 2:
                        hit = name == "b" and start < 5
                    else:  # one start of level 1
                        hit = name == "b" and (level_index, field, start) == (1, 0, 0)
                    rows.append({"suite": "s", "controller": name, "measurement_noise.sigma": sigma,
                                 "scene": f"f{field}", "field": field, "start": start,
                                 "status": "collision" if hit else "reached",
                                 "time_to_goal": math.nan if hit else 5.0,
                                 "min_clearance": -0.01 if hit else 0.5, "path_length": 1.0,
                                 "control_effort": 1.0, "n_steps": 10, "step_time_us": 1.0,
                                 "solver": "x", "params": "{}"})  # fmt: skip
    runs = pd.DataFrame(rows)
    runs["success"] = runs["status"] == "reached"
    runs["collided"] = runs["status"] == "collision"
    runs["depth"] = np.where(runs["collided"], -runs["min_clearance"], 0.0)
    runs["cluster"] = runs["field"]
    return runs


def test_summary_crossing_and_paired_differences_from_the_runs():
    runs = synthetic_runs()
    summary = summarise(runs)
    b = summary[summary["controller"] == "b"].set_index("measurement_noise.sigma")
    assert list(b["collided"]) == [0.0, 0.01, 0.1] and list(b["n"]) == [100] * 3
    assert b.loc[0.05, "depth_max"] == pytest.approx(0.01)
    crossing = first_crossing(summary).set_index("controller")  # 1% is not past 1%
    assert crossing.loc["b", "level"] == 0.05 and crossing.loc["b", "collided_below"] == 0.01
    assert math.isnan(crossing.loc["a", "level"]) and crossing.loc["a", "highest_tried"] == 0.05
    runs["controller"] = runs["controller"].replace({"a": "qp_cdf"})
    table = paired_against(runs).set_index("measurement_noise.sigma")
    assert table.loc[0.05, "collided"] == pytest.approx(-0.1)  # qp_cdf minus b
    assert table.loc[0.05, "success"] == pytest.approx(0.1)
    assert table.loc[0.05, "p_collided"] < 0.05 and table.loc[0.0, "p_collided"] == 1.0
    assert table.loc[0.05, "p_collided_scenes"] >= 0.5  # two scenes cannot show it


def test_inside_an_obstacle_qp_cdf_applies_its_nominal_and_the_barriers_push_out():
    """The mechanism the report gives for QP-CDF's noisy collisions: a reading inside
    the circle, the goal beyond it; QP-CDF's density and gradient are 0 there, so its QP
    returns the nominal, which points further in; CLF-CBF-QP and APF push out."""
    scene = Scenario(
        name="inside",
        system=SingleIntegrator(2),
        target=[6.0, 0.0],
        initial_states=[[-3.0, 0.0]],
        obstacles=[Circle([0.0, 0.0], 1.0, 1.5)],
    )
    reading = np.array([-0.9, 0.1])
    inward = -reading  # towards the centre
    cases = (("qp_cdf", "cdf_exact", True), ("clf_cbf_qp", "cbf_exact", False),
             ("apf", None, False))  # fmt: skip
    for name, solver, pushes_in in cases:
        controller = make_controller(name, scene, solver=solver)
        controller.reset(scene)
        u, _ = controller.control(0.0, reading)
        assert (float(u @ inward) > 0) is pushes_in, name
    nominal = make_controller("nominal", scene)
    nominal.reset(scene)
    qp = make_controller("qp_cdf", scene, solver="cdf_exact")
    qp.reset(scene)
    assert np.allclose(qp.control(0.0, reading)[0], nominal.control(0.0, reading)[0])


def test_with_tuned_parameters_every_controller_runs_tuned_and_with_its_defaults(tmp_path):
    """Decision V3: the robustness of a tuning shows against the defaults' on the same
    starts (a tuning that bought speed with margin collided more under noise)."""
    from cdfbench.studies.robustness import run_robustness
    from cdfbench.studies.study import write_toml

    (tmp_path / "results").mkdir()
    chosen = {"qp_cdf": {"alpha": 5.0}, "apf": {"k_att": 3.0}}
    write_toml(tmp_path / "results" / "tuned.toml", {"single_integrator": chosen})
    runs, _ = run_robustness(tmp_path, params={"measurement_noise.sigma": [0.0, 0.05]},
                             controllers=("qp_cdf", "apf"), fields=2, starts=2,
                             progress=False, log=lambda m: None)  # fmt: skip
    assert runs.groupby(["setting", "controller"]).size().to_dict() == {
        (s, c): 8 for s in ("defaults", "tuned") for c in ("apf", "qp_cdf")
    }  # 2 levels x 2 fields x 2 starts each
    params = runs.groupby(["setting", "controller"])["params"].first().to_dict()
    assert params[("tuned", "qp_cdf")] == '{"alpha": 5.0}' and params[("defaults", "apf")] == "{}"
    spread, _ = run_robustness(tmp_path / "w", params={"measurement_noise.sigma": [0.0, 0.05]},
                               controllers=("qp_cdf", "apf"), fields=2, starts=2, jobs=2,
                               tuned=tmp_path / "results" / "tuned.toml", progress=False,
                               log=lambda m: None)  # fmt: skip
    timing = ["step_time_us"]  # two worker processes: the same rows, in the same order
    pd.testing.assert_frame_equal(runs.drop(columns=timing), spread.drop(columns=timing))
    alone, _ = run_robustness(tmp_path / "none", params={"measurement_noise.sigma": [0.0]},
                              controllers=("qp_cdf",), fields=1, starts=2, tuned=False,
                              progress=False, log=lambda m: None)  # fmt: skip
    assert set(alone["setting"]) == {"defaults"}


def test_a_small_sweep_writes_runs_tables_and_the_collision_replays(tmp_path):
    stem = "single_integrator__measurement_noise.sigma"
    written = run_sweeps(
        tmp_path,
        [{"measurement_noise.sigma": [0.0, 0.2]}],
        tmp_path / "reports" / "robustness.md",
        fields=3,
        starts=5,
        tuned=False,
        progress=False,
        log=lambda m: None,
    )
    runs = pd.read_csv(tmp_path / "results" / "robustness" / f"{stem}.csv")
    assert written.runs == [tmp_path / "results" / "robustness" / f"{stem}.csv"]
    assert len(runs) == 2 * 3 * 15  # levels x controllers x starts
    nominal = runs[runs["measurement_noise.sigma"] == 0.0]
    assert set(nominal.groupby("controller").size()) == {15}
    text = written.report.read_text()
    assert "### single_integrator: measurement_noise.sigma" in text
    assert (tmp_path / "reports" / "figures" / f"robustness_{stem}.png").exists()
    table = pd.read_csv(tmp_path / "results" / "robustness" / f"{stem}.collisions.csv")
    collided = runs[(runs["measurement_noise.sigma"] == 0.2) & (runs["status"] == "collision")]
    assert len(collided)  # sigma = 0.2 makes some collide: the replays are not vacuous
    counts = collided.groupby("controller").size().to_dict()
    assert dict(zip(table["controller"], table["collisions"])) == counts
    assert (table["replayed"] == table["collisions"].clip(upper=30)).all()
    assert "Why they collided at measurement_noise.sigma = 0.2" in text
