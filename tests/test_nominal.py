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
        ctrl._fast = ctrl._kernel = None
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
