"""QP-CDF's nominal: u = u_nom in free space (frames: tests/test_frames.py)."""

from __future__ import annotations

import numpy as np
import pytest

from cdfbench import QPCDF, Scenario, SingleIntegrator, Sphere


def free_space():
    """One far obstacle: its sensing ring never reaches the states tried."""
    return Scenario(
        name="free",
        system=SingleIntegrator(2),
        target=(0.0, 0.0),
        initial_states=((10.0, 0.0),),
        obstacles=(Sphere((50.0, 50.0), 0.5, 1.0),),
    )


PATHS = {  # how the step is solved: compiled, the general exact path, qpsolvers
    "compiled": ("cdf_exact", False),
    "general": ("cdf_exact", True),
    "piqp": ("piqp", False),
    "clarabel": ("clarabel", False),
}
SETTINGS = {
    "piqp": {"eps_abs": 1e-12, "eps_rel": 1e-12},
    "clarabel": {"tol_gap_abs": 1e-12, "tol_gap_rel": 1e-12, "tol_feas": 1e-12},
}


def controller(path, **params):
    solver, general = PATHS[path]
    ctrl = QPCDF(solver, nominal="lqr", eta=0.05, solver_settings=SETTINGS.get(solver), **params)
    ctrl.reset(free_space())
    if general:
        ctrl._law, ctrl._whole_step = None, False
    return ctrl


@pytest.mark.parametrize("path", PATHS)
def test_free_space_control_is_the_nominal(path):
    ctrl = controller(path)
    for x in ([1.0, 0.0], [0.0, -1.0], [-0.6, 0.8], [1.5, 1.2]):
        u, info = ctrl.control(0.0, np.array(x))
        assert info.qp_status.value == "optimal"
        tolerance = 1e-9 if PATHS[path][0] == "cdf_exact" else 1e-6  # interior point: ~1e-8
        assert np.max(np.abs(u - ctrl.lqr(np.array(x)))) < tolerance, (x, u)


def test_first_block_variant_bends_the_nominal():
    """The earlier form (only u^0 tracks u_nom) gives (-0.75, 0.25) one unit from the goal,
    where the LQR asks (-1, 0): the variant is kept, the default is "all"."""
    ctrl = controller("compiled", nominal_blocks="first")
    u, _ = ctrl.control(0.0, np.array([1.0, 0.0]))
    assert u == pytest.approx([-0.75, 0.25], abs=1e-5)
    assert QPCDF("cdf_exact").nominal_blocks == "all"


@pytest.mark.parametrize("path", PATHS)
def test_the_nominal_gain_scales_the_nominal_every_path_tracks(path):
    """Decision V4: u_nom = u_eq - g K (x - x_T) on every path; V keeps the CARE's P."""
    ctrl, plain = controller(path, nominal_gain=0.5), controller(path)
    np.testing.assert_array_equal(ctrl.lqr.K, 0.5 * plain.lqr.K)
    np.testing.assert_array_equal(ctrl.P_V, plain.P_V)
    for x in ([1.0, 0.0], [0.3, -0.9]):
        u, _ = ctrl.control(0.0, np.array(x))
        tolerance = 1e-9 if PATHS[path][0] == "cdf_exact" else 1e-6
        assert np.max(np.abs(u - (-0.5 * np.array(x)))) < tolerance, (x, u)
    assert ctrl.params()["nominal_gain"] == 0.5 and "nominal_gain" not in plain.params()


@pytest.mark.parametrize(
    "name, solver",
    [
        ("qp_cdf", "cdf_exact"),
        ("clf_cbf_qp", "cbf_exact"),
        ("clf_cbf_qp", "piqp"),
        ("hocbf", "cbf_exact"),
    ],
)
def test_a_faster_nominal_is_batched_as_one_at_a_time(name, solver):
    """The gain reaches the compiled batched loop as it reaches ``control``."""
    from cdfbench import make_controller, rollout
    from cdfbench.bench.suites.random_obstacles import random_scenarios
    from cdfbench.sim.batch import rollout_batch

    system = "double_integrator" if name == "hocbf" else "single_integrator"
    scenario = random_scenarios(0, n_fields=1, systems=(system,))[0]
    x0s = np.asarray(scenario.initial_states)
    if solver == "piqp":  # qpsolvers: one at a time only; the gain's effect on the time
        slow, fast = (rollout(scenario, make_controller(name, scenario, solver=solver,
                                                        nominal_gain=g), x0s[0])
                      for g in (1.0, 4.0))  # fmt: skip
        assert fast.status == slow.status == "reached" and len(fast.t) < len(slow.t)
        return
    batch = rollout_batch(scenario, x0s, make_controller(name, scenario, solver=solver,
                                                         nominal_gain=4.0))  # fmt: skip
    for i, x0 in enumerate(x0s):
        traj = rollout(scenario, make_controller(name, scenario, solver=solver, nominal_gain=4.0),
                       x0, start_index=i)  # fmt: skip
        assert batch["status"][i] == traj.status and batch["n_steps"][i] == len(traj.infos)
