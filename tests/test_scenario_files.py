"""Scenario files: the example loads; each kind of bad input gets its message."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cdfbench.bench.scenario_files import load_scenario, parse_scenario
from cdfbench.exceptions import ScenarioError

EXAMPLE = Path(__file__).parent.parent / "examples" / "dubins_three_obstacles.toml"


def good():
    return {
        "schema_version": 1,
        "name": "s",
        "system": {"name": "single_integrator", "n": 2},
        "target": [5.0, 0.0],
        "initial_states": [[0.0, 0.0]],
        "obstacles": [
            {"shape": "circle", "center": [2.5, 0.3], "radius": 0.5, "sensing_radius": 0.8}
        ],
    }


def test_example_file_loads():
    scenario = load_scenario(EXAMPLE)
    assert scenario.name == "dubins_three_obstacles"
    assert len(scenario.initial_states) == 2 and len(scenario.obstacles) == 2
    assert scenario.controllers["qp_cdf"]["nominal"] == "lqr"
    assert scenario.heading["k"] == 10.0


def test_good_dict_parses():
    assert parse_scenario(good()).system.n_x == 2


def mutate(path, value):
    data = good()
    target = data
    *parents, last = path
    for key in parents:
        target = target[key]
    if value is KeyError:
        del target[last]
    else:
        target[last] = value
    return data


CASES = [
    (("schema_version",), 2, "schema_version must be 1"),
    (("schema_version",), KeyError, "schema_version is missing"),
    (("name",), KeyError, "name is missing"),
    (("name",), "", "name must be a non-empty string"),
    (("targte",), [1, 2], "targte is not a known key (did you mean 'target'?)"),
    (("system", "name"), "dubin", "did you mean 'dubins'?"),
    (("system", "n"), 0, "system.n must be an integer >= 1"),
    (("system", "mass"), 1.0, "system.mass is not a known key"),
    (("target",), [1.0, 2.0, 3.0], "target must have 2 entries"),
    (("target",), "origin", "target must be a non-empty list"),
    (("initial_states",), [[0.0, 0.0, 0.0]], "initial_states[0] must have 2 entries"),
    (("initial_states",), [], "initial_states must be a non-empty list"),
    (("initial_states",), [[0.0, float("nan")]], "initial_states[0][1] must be finite"),
    (("initial_states",), [[2.5, 0.3]], "initial_states[0] is inside obstacles[0]"),
    (("target",), [2.6, 0.3], "the target is inside obstacles[0]"),
    (("dt",), -0.01, "dt must be > 0"),
    (("dt",), "fast", "dt must be a number"),
    (("horizon",), float("inf"), "horizon must be finite"),
    (("integrator",), "rk45", "integrator must be 'euler' or 'rk4'"),
    (("obstacles", 0, "radius"), -0.5, "obstacles[0].radius must be > 0"),
    (("obstacles", 0, "radius"), 0.0, "obstacles[0].radius must be > 0"),
    (("obstacles", 0, "sensing_radius"), 0.4, "obstacles[0].sensing_radius must be > radius"),
    (("obstacles", 0, "shape"), "square", "obstacles[0].shape must be one of"),
    (("obstacles", 0, "center"), [1.0], "obstacles[0].center must have 2 entries"),
    (("obstacles", 0, "radious"), 1.0, "did you mean 'radius'?"),
    (("controllers",), {"qp_cfd": {"alpha": 0.1}}, "controllers.qp_cfd is not a known controller"),
    (("measurement_noise",), {"kind": "laplace", "sigma": 0.1}, "measurement_noise.kind must be"),
    (("measurement_noise",), {"kind": "gaussian", "sigma": -0.1}, "sigma must be >= 0"),
    (("measurement_noise",), {"kind": "uniform", "bound": [0.1] * 3}, "noise_scale: has 3 entries"),
    (("disturbance",), {"kind": "gaussian"}, "disturbance.sigma is missing"),
    (("disturbance",), {"kind": "bias", "bias": 1.0, "sigma": 1.0}, "sigma is not a known key"),
    (("disturbance",), 0.3, "disturbance must be a table"),
    (("model_error",), {"damping": 2.0}, "model_error.damping: single_integrator has no damping"),
    (("model_error",), {"input_gain": 0.0}, "model_error.input_gain must be > 0"),
    (("model_error",), {"stifness": 2.0}, "model_error.stifness is not a known key"),
    (("control_period",), 0.015, "control_period = 0.015 s is not a whole number of steps"),
    (("control_delay",), -0.01, "control_delay must be >= 0"),
    (("perturbation_seed",), -1, "perturbation_seed must be an integer >= 0"),
    (("name",), "../../../../../ESCAPED", "a scenario's name must be 1-100 letters"),
    (("name",), "a/b", "a scenario's name must be 1-100 letters"),
]


@pytest.mark.parametrize("path, value, message", CASES, ids=[c[2][:40] for c in CASES])
def test_bad_input_message(path, value, message):
    with pytest.raises(ScenarioError) as excinfo:
        parse_scenario(mutate(path, value), "bad.toml")
    text = str(excinfo.value)
    assert message in text
    assert text.startswith("bad.toml: ")


def test_a_nan_ellipse_angle_names_its_key():
    data = good()
    data["obstacles"][0] = {"shape": "ellipse", "center": [2.5, 0.3], "axes": [1.0, 0.5],
                            "angle": float("nan"), "sensing_margin": 0.5}  # fmt: skip
    with pytest.raises(ScenarioError, match=r"obstacles\[0\]\.angle must be finite"):
        parse_scenario(data, "bad.toml")


def test_every_problem_is_reported():
    data = good()
    data["dt"] = -1
    data["nme"] = "x"
    data["obstacles"][0]["radius"] = -2
    with pytest.raises(ScenarioError) as excinfo:
        parse_scenario(data, "bad.toml")
    lines = str(excinfo.value).splitlines()
    assert len(lines) == 3 and all(line.startswith("bad.toml: ") for line in lines)


def test_malformed_toml(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text("name = [unclosed\n")
    with pytest.raises(ScenarioError, match="broken.toml: is not valid TOML"):
        load_scenario(path)


def test_missing_file(tmp_path):
    with pytest.raises(ScenarioError, match="cannot be read"):
        load_scenario(tmp_path / "nope.toml")


def test_a_generator_table_draws_the_suites_scene(tmp_path):
    from cdfbench import suite_scenarios

    path = tmp_path / "forest.toml"
    path.write_text('schema_version = 1\nname = "f"\ndt = 0.02\n[system]\nname = "bicycle"\n'
                    '[generator]\nsuite = "poisson_forest"\nseed = 3\nfield = 1\nstarts = 4\n'
                    'intensity = 0.3\n')  # fmt: skip
    scene = load_scenario(path)
    want = suite_scenarios("poisson_forest", 3, n_fields=2, n_starts=4, intensity=0.3,
                           systems=("bicycle",))[1]  # fmt: skip
    assert scene.system.name == "bicycle" and scene.dt == 0.02 and want.dt == 0.01
    assert [ob.spec() for ob in scene.obstacles] == [ob.spec() for ob in want.obstacles]
    assert all(np.array_equal(a, b) for a, b in zip(scene.initial_states, want.initial_states))
    assert np.array_equal(scene.target, want.target) and dict(scene.heading) == dict(want.heading)


@pytest.mark.parametrize(
    "generator,extra,message",
    [
        ('suite = "poison_forest"', "", "did you mean 'poisson_forest'"),
        ('suite = "corridor"\nwid = 2.0', "", "generator.wid is not a known key"),
        ('suite = "corridor"\ngap = 9.0', "", "gap must be in"),
        ('suite = "corridor"\nfield = -1', "", "generator.field must be an integer >= 0"),
        ('suite = "corridor"', "target = [1.0, 2.0]\n", "target is set by [generator]"),
        ('suite = "corridor"\ngap = true', "", "generator.gap must be a number"),
        ('suite = "random_obstacles"\noverlap = 1', "", "generator.overlap must be true or false"),
        ('suite = "random_spheres"', '[system]\nname = "dubins"\n', "must be 'single_integrator'"),
        ('suite = "random_spheres"', 'system = "single_integrator"\n', "system must be a table"),
    ],
)
def test_bad_generator_tables_say_so(tmp_path, generator, extra, message):
    path = tmp_path / "g.toml"
    path.write_text(f'schema_version = 1\nname = "g"\n{extra}[generator]\n{generator}\n')
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert message in str(info.value) and "is missing" not in str(info.value)


def test_the_bicycles_keys():
    data = {"schema_version": 1, "name": "b", "target": [10.0, 0.0],
            "initial_states": [[0.0, 0.0, 0.0, 0.0]],
            "system": {"name": "bicycle", "wheelbase": 0.5, "max_steer": 0.4},
            "heading": {"steer_gain": 10.0, "creep_speed": 0.2}}  # fmt: skip
    scene = parse_scenario(data)
    assert scene.system.wheelbase == 0.5 and scene.system.max_steer == 0.4
    data["heading"] = {"steer_gian": 1.0}
    with pytest.raises(ScenarioError, match="did you mean 'steer_gain'"):
        parse_scenario(data)


def test_a_system_added_to_the_model_is_read_from_files_with_no_schema_edit(monkeypatch):
    """The [system] keys come from the class's constructor (a hand-kept copy raised a bare
    KeyError for a system it did not list)."""
    from cdfbench.model import systems

    class Scaled(systems.SingleIntegrator):
        def __init__(self, n: int = 2, gain: float = 1.0):
            super().__init__(n)
            self.gain = gain

    monkeypatch.setitem(systems.SYSTEMS, "scaled", Scaled)
    data = good()
    data["system"] = {"name": "scaled", "gain": 3.0}
    assert parse_scenario(data).system.gain == 3.0
    data["system"] = {"name": "scaled", "gian": 3.0}
    with pytest.raises(ScenarioError, match="did you mean 'gain'"):
        parse_scenario(data)


def test_a_generator_takes_the_field_it_names_on_one_system(tmp_path):
    """random_obstacles builds three systems per field; the file's field is that field, on
    the plane unless [system] says otherwise, and random_spheres takes n from [system]."""
    from cdfbench.bench.suites.random_obstacles import random_scenarios

    path = tmp_path / "r.toml"
    path.write_text('schema_version = 1\nname = "r"\n[generator]\nsuite = "random_obstacles"\n'
                    "field = 1\n")  # fmt: skip
    want = random_scenarios(0, n_fields=2, systems=("single_integrator",))[1]
    scene = load_scenario(path)
    assert scene.system.name == "single_integrator"
    assert [ob.spec() for ob in scene.obstacles] == [ob.spec() for ob in want.obstacles]
    path.write_text('schema_version = 1\nname = "s"\n[system]\nname = "single_integrator"\n'
                    'n = 5\n[generator]\nsuite = "random_spheres"\n')  # fmt: skip
    assert load_scenario(path).system.n_x == 5


def test_the_obstacle_and_heading_keys_are_the_model_constructors(monkeypatch):
    """The [[obstacles]] and [heading] schema is read from the model's constructors (issue
    27 item 7): a parameter a shape's class gains is a key the file accepts with no edit of
    the reader, checked as a number under its own name, and a required one is missing."""
    from cdfbench.bench import scenario_files
    from cdfbench.model.obstacles import Sphere

    class SoftCircle(Sphere):
        def __init__(self, center, radius: float, sensing_radius: float, dims=None,
                     softness: float = 0.0):  # fmt: skip
            super().__init__(center, radius, sensing_radius, dims)
            self.softness = softness

    monkeypatch.setitem(scenario_files.SHAPES, "soft_circle", SoftCircle)
    data = good()
    data["obstacles"][0] |= {"shape": "soft_circle", "softness": 0.25}
    (made,) = parse_scenario(data).obstacles
    assert type(made) is SoftCircle and made.softness == 0.25 and made.radius == 0.5
    data["obstacles"][0]["softness"] = float("inf")
    with pytest.raises(ScenarioError, match=r"obstacles\[0\]\.softness must be finite"):
        parse_scenario(data, "bad.toml")
    del data["obstacles"][0]["radius"]
    data["obstacles"][0]["softness"] = 0.1
    with pytest.raises(ScenarioError, match=r"obstacles\[0\]\.radius is missing"):
        parse_scenario(data, "bad.toml")
    from cdfbench.model.systems import KinematicBicycle

    heading = scenario_files.heading_keys(KinematicBicycle())
    assert {"k", "omega_max", "steer_gain", "creep_speed"} <= heading and "inner" not in heading
