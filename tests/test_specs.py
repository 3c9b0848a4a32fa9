"""One place per controller: each class carries its spec, every per-controller table is read
from the specs, built-ins load by name, and a malformed controller is told what is wrong."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from baselines.potential_field import PotentialField
from cdfbench.controllers import (
    CONTROLLERS,
    ControllerSpec,
    StepInfo,
    check_controller,
    register_controller,
    spec_of,
)
from cdfbench.controllers.base import QPStatus
from cdfbench.controllers.registry import BUILTINS, definition_problems
from cdfbench.exceptions import CdfbenchError
from cdfbench.model.obstacles import Circle
from cdfbench.model.scenario import Scenario
from cdfbench.model.systems import DoubleIntegrator, DubinsCar, SingleIntegrator


def _scene(system):
    start = [-4.0, 0.5] + [0.0] * (system.n_x - 2)
    target = [4.0, 0.0] + [0.0] * (len(system.goal_dims) - 2)
    return Scenario(name="check", system=system, target=target,
                    initial_states=[start], obstacles=[Circle([0.0, 0.0], 1.0, 1.5)])  # fmt: skip


@pytest.mark.parametrize("name", list(BUILTINS))
def test_every_builtin_declares_its_own_spec_and_passes_the_check(name):
    cls = CONTROLLERS[name]
    assert cls.name == name and "spec" in vars(cls)
    assert definition_problems(cls) == []
    spec = spec_of(name)
    assert spec.colour is not None and spec.tuning is not None
    scene = next(s for s in map(_scene, (SingleIntegrator(2), DoubleIntegrator(2), DubinsCar()))
                 if cls.applies_to(s.system))  # fmt: skip
    check_controller(cls, scene)


def test_the_tables_read_from_the_specs_hold_the_values_the_studies_ran_with():
    """The values the committed results were produced with (before the specs held them)."""
    from cdfbench.studies.benchmark import default_basin_points
    from cdfbench.studies.defaults import runs_batched
    from cdfbench.studies.study import default_controllers, default_only_on
    from cdfbench.studies.tuning import search_spaces

    spaces = search_spaces()
    assert spaces["qp_cdf"] == {"alpha": (0.05, 20.0), "beta": (1e-4, 1e-1),
                                "nominal_gain": (0.5, 20.0)}  # fmt: skip
    filters = ("qp_cdf", "qp_cdf_position", "clf_cbf_qp", "clf_cbf_qp_rotated", "hocbf")
    assert {spaces[n]["nominal_gain"] for n in filters} == {(0.5, 20.0)}  # the same for all (V4)
    assert spaces["nominal"] == {} and spaces["nav_fn"] == {"kappa": (1.0, 30.0),
                                                            "gain": (10.0, 1e9)}  # fmt: skip
    assert set(spaces) == set(BUILTINS)
    # moving scenes only: on static ones they are their parents
    time_terms = {"qp_cdf_tv", "clf_cbf_qp_tv", "hocbf_tv", "mpc_cbf_tv", "grad_rho_tv"}
    assert {n for n in BUILTINS if spec_of(n).time_term_of} == time_terms
    assert set(default_controllers()) == set(BUILTINS) - time_terms - {"social_force"}
    assert default_only_on() == {}
    points = default_basin_points()
    assert points["mpc_cbf"] == 30 and points["cbf_qp_native"] == 30 and points["qp_cdf"] == 30
    field = _scene(SingleIntegrator(2))
    batched = {n for n in BUILTINS if runs_batched(n, "piqp", field)}
    assert batched == {"clf_cbf_qp", "clf_cbf_qp_rotated", "hocbf", "grad_rho", "apf", "nav_fn",
                       "nominal", "planner", "clf_cbf_qp_tv", "hocbf_tv",
                       "grad_rho_tv"}  # fmt: skip
    assert runs_batched("qp_cdf", "cdf_exact", field) and not runs_batched("qp_cdf", "piqp", field)
    assert runs_batched("mpc_cbf", "mpc_exact", field) and not runs_batched(
        "mpc_cbf", "piqp", field
    )


def test_the_registry_imports_no_baseline_until_one_is_read():
    code = ("import sys; from cdfbench.controllers.registry import CONTROLLERS\n"
            "names = sorted(CONTROLLERS); loaded = 'baselines' in sys.modules\n"
            "CONTROLLERS['apf']\n"
            "print(len(names), loaded, 'baselines.potential_field' in sys.modules)")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == [str(len(BUILTINS)), "False", "True"]


class Hold(PotentialField):
    spec = ControllerSpec(tuning={"k_att": (1.0, 10.0)}, in_study=True)


def test_a_registered_controller_joins_the_study_with_a_spare_style():
    from cdfbench.report.plots import controller_style
    from cdfbench.studies.study import default_controllers

    register_controller("hold", Hold)
    register_controller("hold", Hold)  # the same class again: nothing to refuse
    assert default_controllers()[-1] == "hold"
    assert controller_style("hold") not in {controller_style(n) for n in BUILTINS}


def test_a_taken_name_is_refused():
    with pytest.raises(CdfbenchError, match="'qp_cdf' is already registered"):
        register_controller("qp_cdf", Hold)
    with pytest.raises(CdfbenchError, match="identifier"):
        register_controller("../escape", Hold)


def test_a_malformed_spec_is_refused_with_every_problem():
    class Bad(PotentialField):
        spec = ControllerSpec(tuning={"k_att": (5.0, 1.0), "nope": (1.0, 2.0)},
                              colour="not-a-colour", family="wizard")  # fmt: skip

    with pytest.raises(CdfbenchError) as error:
        register_controller("bad", Bad)
    message = str(error.value)
    for part in ("spec.family", "spec.tuning['k_att']", "'nope'", "matplotlib colour"):
        assert part in message
    assert "bad" not in CONTROLLERS


def test_a_batched_spec_needs_a_law_the_batched_path_has():
    class Replaced(PotentialField):
        spec = ControllerSpec(batched="any solver")

        def control(self, t, x):
            return super().control(t, x)

    class Retuned(PotentialField):  # the APF's own law, other defaults: batched as the APF
        spec = ControllerSpec(batched="any solver")

    class Paired(Replaced):  # a law of its own beside its control(): batched as itself
        def batched_law(self, scenario):
            return super().batched_law(scenario)

    assert "no batched_law() of its own beside its control()" in " ".join(
        definition_problems(Replaced)
    )
    assert definition_problems(Retuned) == []
    assert definition_problems(Paired) == []


def test_check_controller_runs_it_and_names_what_is_wrong():
    class NoControl(PotentialField):
        control = None

    class Wrong(PotentialField):
        def control(self, t, x):
            return np.array([np.nan, 0.0, 1.0]), StepInfo(QPStatus.NO_QP)

    class Raises(PotentialField):
        def reset(self, scenario):
            raise RuntimeError("boom")

    with pytest.raises(CdfbenchError, match="2 finite numbers"):
        check_controller(Wrong)
    with pytest.raises(CdfbenchError, match="RuntimeError: boom"):
        check_controller(Raises)
    with pytest.raises(CdfbenchError, match="not a subclass"):
        check_controller(object)
    assert definition_problems(NoControl) == []  # overridden, if badly: the run finds it
    with pytest.raises(CdfbenchError, match="building and running it failed"):
        check_controller(NoControl)
    check_controller(PotentialField)  # the real one passes
