"""Rollout throughput: one at a time (rollout) and batched (B = 1, 100, 10,000)."""

from __future__ import annotations

import numpy as np
import pytest

from cdfbench import make_controller, rollout
from cdfbench.bench.suites.random_obstacles import START_BOX, random_scenarios
from cdfbench.sim.batch import rollout_batch


def record_rate(benchmark, key: str, count) -> None:
    """Record count / median time; absent under --benchmark-disable, where nothing is timed."""
    if benchmark.stats is not None:
        benchmark.extra_info[key] = float(count) / benchmark.stats["median"]


@pytest.fixture(scope="module")
def field():
    return random_scenarios(0, n_fields=1, systems=("single_integrator",))[0]


@pytest.mark.parametrize("solver", ["cdf_exact", "piqp"])
def test_one_at_a_time(benchmark, field, solver):
    benchmark.group = "rollout-single_integrator"
    ctrl = make_controller("qp_cdf", field, solver=solver)
    traj = benchmark.pedantic(rollout, args=(field, ctrl, field.initial_states[0]), rounds=3)
    assert traj.status == "reached"
    record_rate(benchmark, "steps_per_second", len(traj.infos))


@pytest.mark.parametrize("size", [1, 100, 10_000])
def test_batched(benchmark, field, size):
    benchmark.group = "rollout-single_integrator"
    ctrl = make_controller("qp_cdf", field, solver="cdf_exact")
    rng = np.random.default_rng(size)
    x0s = rng.uniform(
        [START_BOX[0][0], START_BOX[1][0]], [START_BOX[0][1], START_BOX[1][1]], size=(size, 2)
    )
    rollout_batch(field, x0s[:1], ctrl)  # compile
    result = benchmark.pedantic(rollout_batch, args=(field, x0s, ctrl), rounds=3)
    assert len(result["n_steps"]) == size
    record_rate(benchmark, "steps_per_second", result["n_steps"].sum())
