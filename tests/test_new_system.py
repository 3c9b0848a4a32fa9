"""A system is its class and its name in ``SYSTEMS`` (docs/extending.md): one defined here,
registered and nothing else edited, gets random-field scenes, is listed, and runs through
the study into its tables."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from cdfbench.model import systems
from cdfbench.model.systems import ControlAffineSystem
from cdfbench.studies.study import StudySize, run_study, study_scenes, study_systems


class SlowIntegrator(ControlAffineSystem):
    """x' = u / 2: a planar integrator at half gain, whose position is its whole state."""

    name = "slow_integrator"
    n_x = n_u = 2
    goal_is_position = True
    in_study = True

    def f(self, x):
        return np.zeros(2)

    def g(self, x):
        return 0.5 * np.eye(2)

    def batched_plant(self, input_gain):  # the built-in integrator's record, at half gain
        from cdfbench.model.systems import plants

        return plants.plant(plants.SINGLE_INTEGRATOR, 0.5 * input_gain)


@pytest.fixture
def registered(monkeypatch):
    monkeypatch.setitem(systems.SYSTEMS, SlowIntegrator.name, SlowIntegrator)


def test_a_registered_system_is_a_study_row_on_the_random_fields(registered):
    assert study_systems()[-1] == "slow_integrator"
    scenes = study_scenes("slow_integrator", 100, 2, 3)
    plain = study_scenes("single_integrator", 100, 2, 3)
    assert [type(s.system) for s in scenes] == [SlowIntegrator, SlowIntegrator]
    for mine, reference in zip(scenes, plain):  # the same fields and starts
        assert np.array_equal(np.array(mine.initial_states), np.array(reference.initial_states))
        assert [ob.center.tolist() for ob in mine.obstacles] == [
            ob.center.tolist() for ob in reference.obstacles
        ]
        assert tuple(mine.target) == tuple(reference.target)


def test_a_registered_system_runs_through_the_study(registered, tmp_path):
    size = StudySize(fields=2, starts=2, train_fields=2, train_starts=2, budget=2)
    run_study(tmp_path, systems=["slow_integrator"], controllers=["clf_cbf_qp", "nominal"],
              size=size, tune=False, progress=False, log=lambda m: None)  # fmt: skip
    runs = pd.read_csv(tmp_path / "results" / "study" / "runs.csv")
    assert set(runs["system"]) == {"slow_integrator"}
    assert set(runs["controller"]) == {"clf_cbf_qp", "nominal"}
    assert "error" not in set(runs["status"])
    assert "slow_integrator" in (tmp_path / "reports" / "study.md").read_text()
