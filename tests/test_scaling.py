"""The n-D scaling family: seeded fields whose way is blocked at every n, and the scaling
study's paired runs and per-step costs."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from cdfbench import suite_scenarios
from cdfbench.bench.suites.random_spheres import random_spheres
from cdfbench.exceptions import CdfbenchError, ScenarioError
from cdfbench.studies.defaults import runs_batched
from cdfbench.studies.scaling_study import write_scaling_study
from cdfbench.studies.study import features


@pytest.mark.parametrize("n", [2, 3, 5, 10])
def test_fields_are_seeded_and_keep_the_way_blocked(n):
    scenes = random_spheres(7, n=n, n_fields=6, n_starts=4)
    again = suite_scenarios("random_spheres", 7, n=n, n_fields=6, n_starts=4)
    assert [s.spec() for s in scenes] == [s.spec() for s in again]
    assert random_spheres(8, n=n, n_fields=1)[0].spec() != scenes[0].spec()
    for scene in scenes:
        assert scene.system.n_x == n and scene.target[0] == 10.0 and not scene.target[1:].any()
        for x0 in scene.initial_states:
            assert all(ob.b(x0) > 0 for ob in scene.obstacles)  # outside every sensing sphere
    blocked = features(scenes)["line_blocked"].mean()
    assert blocked >= 0.6, f"n = {n}: only {blocked:.0%} of the starts are blocked"


def test_bad_dimensions_are_refused():
    for n in (1, 11, 2.5, True):
        with pytest.raises(ScenarioError, match="n must be an integer in 2..10"):
            random_spheres(0, n=n)


def test_clf_cbf_qp_runs_one_at_a_time_beyond_two_inputs():
    assert runs_batched("clf_cbf_qp", "cbf_exact", random_spheres(0, n=2, n_fields=1)[0])
    assert not runs_batched("clf_cbf_qp", "daqp", random_spheres(0, n=3, n_fields=1)[0])
    assert runs_batched("qp_cdf", "cdf_exact", random_spheres(0, n=10, n_fields=1)[0])


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("scaling")
    written = write_scaling_study(out, out / "reports", dims=(2, 3), fields=2, starts=2,
                                  tuned=False, progress=False, log=lambda m: None)  # fmt: skip
    assert written.runs == [out / "results" / "scaling" / "runs.csv"]
    return out, written.report


def test_every_controller_runs_the_same_starts_at_each_dimension(study):
    out, _ = study
    runs = pd.read_csv(out / "results" / "scaling" / "runs.csv")
    assert sorted(runs["dimension"].unique()) == [2, 3]
    for _, group in runs.groupby("dimension"):
        pairs = {c: set(zip(g["scene"], g["start"])) for c, g in group.groupby("controller")}
        assert len(pairs) == 5 and len({frozenset(p) for p in pairs.values()}) == 1
        assert len(next(iter(pairs.values()))) == 4


def test_the_costs_and_the_report(study):
    out, report = study
    costs = pd.read_csv(out / "results" / "scaling" / "step_cost.csv")
    assert set(costs["n"]) == {2, 3} and (costs["seconds"] > 0).all()
    text = report.read_text()
    assert "| 3 | 13 | 4 |" in text  # QP-CDF's (n + 1) n + 1 variables, CLF-CBF-QP's n + 1
    runs = pd.read_csv(out / "results" / "scaling" / "runs.csv")
    share = runs[runs["controller"] == "qp_cdf"].groupby("dimension")["line_blocked"].mean()
    assert f"{100 * share[3]:.0f}% at n = 3" in text
    assert np.isfinite(costs["seconds"]).all()


def test_bad_dimensions_in_the_study_are_refused(tmp_path):
    with pytest.raises(CdfbenchError, match="2..10"):
        write_scaling_study(tmp_path, tmp_path, dims=(1,), progress=False, log=lambda m: None)
