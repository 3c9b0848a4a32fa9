"""Perturbed runs: noise, disturbance, model error, zero-order hold and delay, in both the
one-at-a-time rollout and the batched compiled loop."""

from __future__ import annotations

import functools
import math
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest
from test_batch import assert_same_run

from cdfbench import (
    Controller,
    Perturbation,
    QPStatus,
    StepInfo,
    duffing_scenario,
    make_controller,
    rollout,
)
from cdfbench.bench.scenario_files import parse_scenario
from cdfbench.bench.suites.dubins import dubins_scenario
from cdfbench.bench.suites.random_obstacles import random_scenarios
from cdfbench.exceptions import ScenarioError
from cdfbench.model.obstacles import Circle
from cdfbench.model.scenario import Scenario
from cdfbench.model.systems import SingleIntegrator
from cdfbench.sim.batch import rollout_batch

SOLVER = {"qp_cdf": "cdf_exact", "clf_cbf_qp": "cbf_exact"}
PERTURBED = {
    "noise": Perturbation(noise="gaussian", noise_scale=0.05, seed=4),
    "uniform noise": Perturbation(noise="uniform", noise_scale=(0.05, 0.02)),
    "disturbance": Perturbation(disturbance="gaussian", disturbance_scale=0.5),
    "bias": Perturbation(disturbance="bias", disturbance_scale=(0.0, 0.3)),
    "input gain": Perturbation(input_gain=0.7),
    "hold": Perturbation(control_period=0.05),
    "delay": Perturbation(control_delay=0.03),
    "everything": Perturbation(
        noise="gaussian",
        noise_scale=0.02,
        disturbance="uniform",
        disturbance_scale=0.2,
        input_gain=1.2,
        control_period=0.02,
        control_delay=0.04,
    ),  # fmt: skip
}


def controller(name, scenario):
    return make_controller(name, scenario, solver=SOLVER.get(name))


def field(perturbation=None):
    scene = random_scenarios(0, n_fields=1, n_starts=3, systems=("single_integrator",))[0]
    return replace(scene, perturbation=perturbation) if perturbation else scene


def test_a_zero_perturbation_reproduces_the_nominal_run_exactly():
    """sigma = 0 noise and disturbance, gain 1, period dt, no delay: every state equal."""
    zero = Perturbation(noise="gaussian", noise_scale=0.0, disturbance="gaussian",
                        disturbance_scale=0.0, control_period=0.01, seed=9)  # fmt: skip
    nominal, perturbed = field(), field(zero)
    assert perturbed.control_step == nominal.dt
    for name in ("qp_cdf", "clf_cbf_qp", "apf"):
        a = rollout(nominal, controller(name, nominal), nominal.initial_states[0])
        b = rollout(perturbed, controller(name, perturbed), perturbed.initial_states[0])
        assert a.status == b.status and np.array_equal(a.x, b.x) and np.array_equal(a.u, b.u)
        x0s = np.array(nominal.initial_states)
        one = rollout_batch(nominal, x0s, controller(name, nominal))
        two = rollout_batch(perturbed, x0s, controller(name, perturbed))
        for key in ("status", "n_steps", "final_state", "min_clearance", "control_effort"):
            assert np.array_equal(one[key], two[key]), key


def test_a_batch_drawn_a_chunk_at_a_time_equals_one_drawn_whole(monkeypatch):
    """Issue 30: a batch held every start's noise at once (160 MB a start at dt 5e-6). Its
    streams are drawn a chunk of starts at a time now (sim.batch.STREAM_BYTES); each
    start's are its own, so one start a chunk gives the same runs bit for bit."""
    from cdfbench.sim import batch

    scene = field(PERTURBED["everything"])
    x0s = np.array(scene.initial_states)
    whole = rollout_batch(scene, x0s, controller("qp_cdf", scene))
    monkeypatch.setattr(batch, "STREAM_BYTES", 1)  # one start a chunk
    assert batch._chunks(scene, len(x0s)) == [(0, 1), (1, 2), (2, 3)]
    chunked = rollout_batch(scene, x0s, controller("qp_cdf", scene))
    for key, value in whole.items():
        if key not in ("wall_time_s", "cpu_time_s"):
            assert np.array_equal(value, chunked[key], equal_nan=value.dtype.kind == "f"), key


def test_a_nominal_scenario_keeps_its_fingerprint():
    """Results stored before perturbations existed still match their scenarios."""
    scene = field()
    assert "measurement_noise" not in scene.spec() and "control_period" not in scene.spec()
    assert replace(scene, perturbation=Perturbation()).fingerprint() == scene.fingerprint()
    noisy = replace(scene, perturbation=PERTURBED["noise"])
    assert noisy.fingerprint() != scene.fingerprint()


@pytest.mark.parametrize("case", sorted(PERTURBED))
@pytest.mark.parametrize("name", ["qp_cdf", "clf_cbf_qp", "apf"])
def test_batched_perturbed_runs_equal_one_at_a_time(case, name):
    scene = field(PERTURBED[case])
    x0s = np.array(scene.initial_states)
    batch = rollout_batch(scene, x0s, controller(name, scene))
    for i, x0 in enumerate(x0s):
        traj = rollout(scene, controller(name, scene), x0, start_index=i)
        assert_same_run(batch, i, scene, traj)


@pytest.mark.parametrize("case", ["noise", "hold", "delay", "input gain", "disturbance"])
def test_batched_perturbed_car_and_duffing_equal_one_at_a_time(case):
    for scene in (dubins_scenario(), duffing_scenario()):
        scene = replace(scene, perturbation=PERTURBED[case], horizon=8.0)
        x0s = np.array(scene.initial_states)
        batch = rollout_batch(scene, x0s, controller("qp_cdf", scene))
        for i, x0 in enumerate(x0s):
            traj = rollout(scene, controller("qp_cdf", scene), x0, start_index=i)
            assert_same_run(batch, i, scene, traj)


def test_batched_duffing_with_model_error_equals_one_at_a_time():
    scene = replace(duffing_scenario(), perturbation=Perturbation(damping=3.0), horizon=8.0)
    x0s = np.array(scene.initial_states)
    for name in ("qp_cdf", "clf_cbf_qp"):
        batch = rollout_batch(scene, x0s, controller(name, scene))
        for i, x0 in enumerate(x0s):
            assert_same_run(batch, i, scene, rollout(scene, controller(name, scene), x0))


def test_streams_are_keyed_by_scene_and_start_and_scale_with_sigma():
    small = Perturbation(noise="gaussian", noise_scale=0.01, seed=3)
    large = replace(small, noise_scale=(0.04,))
    a, _ = small.streams("field_0", 2, 50, 2)
    b, _ = large.streams("field_0", 2, 50, 2)
    assert np.allclose(b, 4 * a)  # common random numbers along a sweep
    assert np.array_equal(a, small.streams("field_0", 2, 50, 2)[0])  # deterministic
    assert not np.allclose(a, small.streams("field_0", 3, 50, 2)[0])  # another start
    assert not np.allclose(a, small.streams("field_1", 2, 50, 2)[0])  # another scene
    assert not np.allclose(a, replace(small, seed=4).streams("field_0", 2, 50, 2)[0])
    noise, disturbance = Perturbation(noise="uniform", noise_scale=(0.1, 0.2)).streams(
        "s", 0, 2000, 2
    )
    assert disturbance is None
    assert np.all(np.abs(noise) <= [0.1, 0.2]) and np.all(np.abs(noise).max(axis=0) > [0.09, 0.18])
    gaussian, _ = Perturbation(noise="gaussian", noise_scale=0.5).streams("s", 0, 20000, 1)
    assert gaussian.std() == pytest.approx(0.5, rel=0.03)


class Clock(Controller):
    """u(t) = (t, -t): what it computes depends on the time only."""

    name = "clock"

    def reset(self, scenario):
        self.calls = []

    def control(self, t, x):
        self.calls.append(t)
        return np.array([t, -t]), StepInfo(QPStatus.NO_QP, mode="closed_form")


def open_plane(perturbation):
    return Scenario(
        name="open",
        system=SingleIntegrator(2),
        target=[100.0, 0.0],
        initial_states=[[0.0, 0.0]],
        horizon=1.0,
        perturbation=perturbation,
    )


def test_the_hold_updates_every_period_and_the_delay_shifts_the_input():
    held = rollout(open_plane(Perturbation(control_period=0.05)), Clock(), [0.0, 0.0])
    t = held.t[:-1]
    assert np.allclose(held.u[:, 0], np.floor(t / 0.05 + 1e-9) * 0.05)
    assert sum(info.mode == "held" for info in held.infos) == len(t) - len(t[::5])
    late = rollout(open_plane(Perturbation(control_delay=0.03)), Clock(), [0.0, 0.0])
    t = late.t[:-1]
    assert np.array_equal(late.u[:3], np.zeros((3, 2)))  # nothing has arrived yet
    assert np.allclose(late.u[3:, 0], t[3:] - 0.03)
    both = rollout(open_plane(Perturbation(control_period=0.02, control_delay=0.03)), Clock(),
                   [0.0, 0.0])  # fmt: skip
    t = both.t[:-1]
    expected = np.where(t >= 0.03 - 1e-9, np.floor((t - 0.03) / 0.02 + 1e-9) * 0.02, 0.0)
    assert np.allclose(both.u[:, 0], expected)


def test_the_controller_sees_noise_and_the_plant_keeps_the_true_state():
    seen = []

    class Recorder(Clock):
        def control(self, t, x):
            seen.append(np.array(x))
            return np.zeros(2), StepInfo(QPStatus.NO_QP, mode="closed_form")

    perturbation = Perturbation(noise="gaussian", noise_scale=0.1, seed=1)
    traj = rollout(open_plane(perturbation), Recorder(), [0.0, 0.0], start_index=5)
    assert np.array_equal(traj.x, np.zeros_like(traj.x))  # u = 0: the plant does not move
    noise, _ = perturbation.streams("open", 5, 100, 2)
    assert np.array_equal(np.array(seen), noise)


def test_model_error_designs_on_the_wrong_damping_and_steps_the_true_one():
    scene = replace(duffing_scenario(), perturbation=Perturbation(damping=3.0), horizon=3.0)
    assert scene.as_modelled().system.damping == pytest.approx(0.3)
    assert scene.system.damping == pytest.approx(0.1)
    qp = controller("qp_cdf", scene)
    traj = rollout(scene, qp, scene.initial_states[0])
    assert qp.system.damping == pytest.approx(0.3)  # what the controller was reset on
    x, u = traj.x[:-1], traj.u[:, 0]  # the plant: Euler with the true damping
    expected = x + 0.01 * np.column_stack([x[:, 1], x[:, 0] - x[:, 0] ** 3 - 0.1 * x[:, 1] + u])
    assert np.allclose(traj.x[1:], expected, rtol=0, atol=1e-12)
    with pytest.raises(ScenarioError, match="has no damping"):
        replace(field(), perturbation=Perturbation(damping=2.0))


def test_input_gain_scales_what_the_plant_applies():
    traj = rollout(open_plane(Perturbation(input_gain=0.5)), Clock(), [0.0, 0.0])
    assert np.allclose(np.diff(traj.x[:, 0]), 0.01 * 0.5 * traj.u[:, 0])


def test_a_disturbance_towards_the_obstacle_makes_the_run_collide():
    """A bias of 4 pushing up, at a circle of radius 5 one unit above the start: the best
    escape the box [-2, 2] allows, u = (+-2, -2), still moves along slope 1, a line 4.24
    from the centre, inside the radius; so no safety filter can hold it off, and each run
    that reached unperturbed now collides."""
    scene = Scenario(
        name="pushed",
        system=SingleIntegrator(2),
        target=[8.0, 0.0],
        initial_states=[[0.0, 0.0]],
        obstacles=[Circle([0.0, 6.0], 5.0, 5.5)],
        horizon=10.0,
    )
    pushed = replace(scene, perturbation=Perturbation(disturbance="bias",
                                                      disturbance_scale=(0.0, 4.0)))  # fmt: skip
    for name in ("qp_cdf", "clf_cbf_qp", "apf"):
        assert rollout(scene, controller(name, scene), [0.0, 0.0]).status == "reached"
        assert rollout(pushed, controller(name, pushed), [0.0, 0.0]).status == "collision"
        batch = rollout_batch(pushed, np.zeros((1, 2)), controller(name, pushed))
        assert batch["status"][0] == "collision"


def test_the_same_seed_gives_the_same_runs_on_every_executor(tmp_path):
    from cdfbench.studies.piece_runner import Piece, run_pieces
    from cdfbench.studies.pieces import run_scene, stored_piece

    scene = field(Perturbation(noise="gaussian", noise_scale=0.05, control_period=0.02, seed=2))
    batched = run_scene(scene, "qp_cdf", {}, fast=True)
    serial = run_scene(scene, "qp_cdf", {}, fast=False)
    one_at_a_time = functools.partial(stored_piece, tmp_path / "store", False)
    (processes,) = run_pieces([Piece([scene], "qp_cdf", {})], one_at_a_time, jobs=2)
    for other in (serial, processes):
        assert list(other["status"]) == list(batched["status"])
        assert np.allclose(other["final_x1"], batched["final_x1"], rtol=0, atol=1e-9)


def test_scenario_files_take_the_perturbation_keys():
    base = {
        "schema_version": 1,
        "name": "f",
        "target": [0.0, 0.0],
        "initial_states": [[-4.0, 0.5]],
        "system": {"name": "single_integrator"},
    }
    good = base | {
        "measurement_noise": {"kind": "gaussian", "sigma": [0.01, 0.02]},
        "disturbance": {"kind": "bias", "bias": [0.0, 0.3]},
        "model_error": {"input_gain": 0.8},
        "control_period": 0.05,
        "control_delay": 0.02,
        "perturbation_seed": 7,
    }
    scene = parse_scenario(good, "f.toml")
    assert scene.perturbation == Perturbation(
        noise="gaussian", noise_scale=(0.01, 0.02), disturbance="bias",
        disturbance_scale=(0.0, 0.3), input_gain=0.8, control_period=0.05,
        control_delay=0.02, seed=7,
    )  # fmt: skip
    again = parse_scenario(base | {k: v for k, v in scene.spec().items() if k in good}, "g")
    assert again.perturbation == scene.perturbation  # spec() is the file's form
    bad = {
        "measurement_noise": {"kind": "laplace", "sigma": 0.1},
        "disturbance": {"kind": "gaussian", "bound": 0.1},
        "model_error": {"input_gain": -1.0, "stiffness": 2.0},
        "control_period": -0.05,
        "perturbation_seed": 1.5,
    }
    with pytest.raises(ScenarioError) as info:
        parse_scenario(base | bad, "bad.toml")
    text = str(info.value)
    for expected in (
        "measurement_noise.kind must be one of ['gaussian', 'uniform']",
        "disturbance.bound is not a known key",
        "disturbance.sigma is missing",
        "model_error.input_gain must be > 0",
        "model_error.stiffness is not a known key",
        "control_period must be >= 0",
        "perturbation_seed must be an integer >= 0",
    ):
        assert expected in text
    with pytest.raises(ScenarioError, match=r"control_period = 0.015 s is not a whole number"):
        parse_scenario(base | {"control_period": 0.015}, "p.toml")
    with pytest.raises(ScenarioError, match="control_delay = 60 s is over the horizon"):
        parse_scenario(base | {"control_delay": 60.0}, "d.toml")
    with pytest.raises(ScenarioError, match="perturbation_seed must be an integer >= 0"):
        Perturbation(seed=-1)
    with pytest.raises(ScenarioError, match="noise_scale: has 3 entries"):
        parse_scenario(base | {"measurement_noise": {"kind": "gaussian", "sigma": [1, 2, 3]}})


def test_heading_law_differences_over_the_control_period():
    """The car's heading reference rate is taken over the hold, not dt."""
    scene = replace(dubins_scenario(), perturbation=Perturbation(control_period=0.05))
    assert scene.control_step == pytest.approx(0.05)
    law = controller("qp_cdf", scene)
    law.reset(scene)
    assert law.dt == pytest.approx(0.05)
    assert math.isclose(replace(dubins_scenario()).control_step, 0.01)


NOISY_FILE = """
schema_version = 1
name = "noisy_field"
target = [0.0, 0.0]
initial_states = [[-5.0, 0.4], [-5.0, -1.2], [-4.0, 2.5]]
horizon = 4.0  # past the obstacle, not to the goal: the noise acts, the executors agree
control_period = 0.02
[system]
name = "single_integrator"
[[obstacles]]
shape = "circle"
center = [-2.5, 0.0]
radius = 1.0
sensing_radius = 1.5
[measurement_noise]
kind = "gaussian"
sigma = 0.04
[disturbance]
kind = "uniform"
bound = 0.3
"""


def test_the_grid_gives_the_same_perturbed_runs_on_every_executor(tmp_path):
    """Each cell draws its start's streams, wherever it runs."""
    pytest.importorskip("distributed")
    from cdfbench.bench.grid import build_grid, run_grid
    from cdfbench.bench.results import REPRODUCIBLE_COLUMNS

    path = tmp_path / "noisy.toml"
    path.write_text(NOISY_FILE)
    cells = build_grid(suites=(), scenario_files=[str(path)],  # the file, not the suites
                       controllers=["qp_cdf", "clf_cbf_qp"],
                       solvers=["cdf_exact", "cbf_exact"])  # fmt: skip
    frames = {
        executor: pd.read_csv(
            run_grid(cells, tmp_path / executor, executor=executor, jobs=2, progress=False)
        )  # fmt: skip
        for executor in ("serial", "processes", "dask")
    }
    assert set(frames["serial"]["status"]) - {"not_applicable"}
    for executor in ("processes", "dask"):
        pd.testing.assert_frame_equal(
            frames["serial"][REPRODUCIBLE_COLUMNS].sort_index(),
            frames[executor][REPRODUCIBLE_COLUMNS].sort_index(),
            check_exact=True,
        )
    nominal = tmp_path / "nominal.toml"
    nominal.write_text(NOISY_FILE.split("[measurement_noise]")[0])
    plain = build_grid(suites=(), scenario_files=[str(nominal)], controllers=["qp_cdf"],
                       solvers=["cdf_exact"])  # fmt: skip
    rows = pd.read_csv(run_grid(plain, tmp_path / "plain", executor="serial", progress=False))
    noisy = frames["serial"][frames["serial"]["controller"] == "qp_cdf"]
    assert not np.allclose(rows["min_clearance"], noisy["min_clearance"])  # the noise acts
