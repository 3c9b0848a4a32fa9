"""The extension architecture, proven by a plugin: the example package of ``examples/plugin``
(one module and its entry point), installed with pip, is listed, runs, is tuned and appears
in the study's tables with its own line style, with no edit to ``cdfbench/``."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from cdfbench.sim.metrics import OUTCOMES

PLUGIN = Path(__file__).resolve().parents[1] / "examples" / "plugin"


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """The plugin installed by pip into a directory of its own (offline: the build uses
    this environment's setuptools and wheel), so the test environment is left as it was."""
    root = tmp_path_factory.mktemp("plugin")
    shutil.copytree(PLUGIN, root / "src")  # the build writes beside the sources
    pip = [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-index",
           "--no-build-isolation", "--target", str(root / "site"), str(root / "src")]  # fmt: skip
    done = subprocess.run(pip, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return root / "site"


def _cli(args, site, cwd):
    env = {**os.environ, "PYTHONPATH": str(site)}
    return subprocess.run([sys.executable, "-m", "cdfbench", *args], capture_output=True,
                          text=True, cwd=cwd, env=env)  # fmt: skip


def test_the_installed_plugin_is_listed_with_its_parameters(site, tmp_path):
    listed = _cli(["list", "controllers"], site, tmp_path)
    assert listed.returncode == 0, listed.stderr
    lines = listed.stdout.splitlines()
    at = lines.index("vortex (plugin: cdfbench_vortex)")
    assert lines[at + 1 : at + 3] == ["  swirl = 2.0", "  push = 0.5"]


def test_the_installed_plugin_is_tuned_and_compared_in_the_study(site, tmp_path):
    study = _cli(["study", "--systems", "single_integrator", "--controllers",
                  "qp_cdf,clf_cbf_qp,vortex", "--fields", "3", "--starts", "2",
                  "--train-fields", "2", "--train-starts", "2", "--budget", "3",
                  "--jobs", "2", "--out", "o", "--no-progress"], site, tmp_path)  # fmt: skip
    assert study.returncode == 0, study.stderr
    runs = pd.read_csv(tmp_path / "o" / "results" / "study" / "runs.csv")
    vortex = runs[runs["controller"] == "vortex"]
    assert set(vortex["setting"]) == {"defaults", "tuned"} and len(vortex) == 2 * 6
    assert set(vortex["status"]) <= set(OUTCOMES) - {"error"}
    tuning = pd.read_csv(tmp_path / "o" / "results" / "study" / "tuning.csv")
    assert len(tuning[tuning["controller"] == "vortex"]) == 3  # the same budget as the others
    board = pd.read_csv(tmp_path / "o" / "reports" / "leaderboard.csv")
    assert "vortex" in set(board["controller"])
    report = (tmp_path / "o" / "reports" / "study.md").read_text()
    assert "| vortex |" in report and "figures/study_pareto.png" in report


def test_the_plugin_joins_the_default_study_with_its_own_line(site):
    code = ("from cdfbench.controllers.registry import load_entry_points\n"
            "from cdfbench.report.plots import controller_style\n"
            "from cdfbench.studies.study import default_controllers\n"
            "load_entry_points()\n"
            "print(default_controllers()[-1], *controller_style('vortex'))")  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(site)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split()[:2] == ["vortex", "#117733"]


def test_the_plugin_runs_batched_as_one_at_a_time(site):
    """Its compiled law, registered in its own module, runs in the batched loop, with the
    outcomes of its control() one start at a time."""
    code = ("import numpy as np\n"
            "from cdfbench.bench.suites.random_obstacles import random_scenarios\n"
            "from cdfbench.controllers import make_controller\n"
            "from cdfbench.controllers.registry import load_entry_points\n"
            "from cdfbench.sim.batch import rollout_batch\n"
            "from cdfbench.sim.rollout import rollout\n"
            "from cdfbench.studies.defaults import runs_batched\n"
            "load_entry_points()\n"
            "scene = random_scenarios(2, n_fields=1, n_starts=4)[0]\n"
            "print(runs_batched('vortex', None, scene))\n"
            "batch = rollout_batch(scene, scene.initial_states, make_controller('vortex', scene))\n"
            "for i, x0 in enumerate(scene.initial_states):\n"
            "    one = rollout(scene, make_controller('vortex', scene), x0)\n"
            "    print(batch['status'][i] == one.status, batch['n_steps'][i] == len(one.t) - 1,\n"
            "          np.array_equal(batch['final_state'][i], one.x[-1]))\n")  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(site)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.split("\n")
    assert lines[0] == "True"
    assert lines[1:5] == ["True True True"] * 4
    # numba's cache of cdfbench holds no type of the plugin: a process without it loads it
    # (the directory import cdfbench chose, decision T2; the plugin's own functions are there)
    indexes = list(Path(os.environ["NUMBA_CACHE_DIR"]).rglob("*.nbi"))
    ours = [path for path in indexes if not path.name.startswith("cdfbench_vortex.")]
    assert ours and len(ours) < len(indexes)  # the loop's own and the plugin's step, at least
    assert [p.name for p in ours if b"cdfbench_vortex" in p.read_bytes()] == []
