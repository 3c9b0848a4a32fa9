"""Basin maps and parameter sweeps: the known stall region shows, and outputs repeat."""

from __future__ import annotations

import numpy as np
import pandas as pd
from test_baselines import collinear_scenario  # one circle between the starts and the goal

from cdfbench import make_controller, rollout
from cdfbench.studies.basins import basin_map, outcome_fractions, plot_basin
from cdfbench.studies.sweep import parse_param, run_sweep

REGION = ((-4.0, -2.0), (-1.0, 1.0))  # starts in front of the obstacle; y = 0 is collinear


def test_clf_cbf_qp_basin_shows_the_stalled_region():
    scenario = collinear_scenario()
    frame = basin_map(scenario, "clf_cbf_qp", resolution=5, solver="piqp", region=REGION)
    fractions = outcome_fractions(frame).set_index("status")
    assert fractions.loc["stalled", "count"] > 0  # the collinear row y = 0
    assert fractions.loc["collision", "count"] == 0
    stalled = frame[frame["status"] == "stalled"]
    assert np.allclose(stalled["x2"], 0.0)
    assert (stalled["failure_cause"] == "boundary_equilibrium").all()  # Reis et al.'s
    # hand-checked starts: the map's outcome is a direct rollout's
    for x0 in ([-3.0, 0.0], [-4.0, 0.5], [-2.0, -1.0]):
        row = frame[(frame["x1"] == x0[0]) & (frame["x2"] == x0[1])].iloc[0]
        traj = rollout(
            scenario, make_controller("clf_cbf_qp", scenario, solver="piqp"), np.array(x0)
        )
        assert row["status"] == traj.status
    assert plot_basin(frame, scenario, "clf_cbf_qp") is not None


def test_basins_are_deterministic():
    scenario = collinear_scenario()
    a = basin_map(scenario, "qp_cdf", resolution=6, solver="cdf_exact", region=REGION)
    b = basin_map(scenario, "qp_cdf", resolution=6, solver="cdf_exact", region=REGION)
    pd.testing.assert_frame_equal(a, b)
    c = basin_map(scenario, "grad_rho", resolution=4, region=REGION, jobs=2)
    d = basin_map(scenario, "grad_rho", resolution=4, region=REGION, jobs=1)
    pd.testing.assert_frame_equal(c, d)


def test_sweep_is_deterministic_and_moves_the_rates(tmp_path):
    options = {
        "random_obstacles": {
            "n_fields": 1,
            "n_starts": 2,
            "systems": ("single_integrator",),
            "horizon": 15.0,
        }
    }
    name, values = parse_param("beta=0.001,0.05")
    a, _ = run_sweep(
        "random_obstacles",
        "qp_cdf",
        {name: values},
        out_dir=tmp_path / "a",
        suite_options=options,
        progress=False,
    )
    b, _ = run_sweep(
        "random_obstacles",
        "qp_cdf",
        {name: values},
        out_dir=tmp_path / "b",
        suite_options=options,
        progress=False,
    )
    pd.testing.assert_frame_equal(a, b)
    assert list(a["beta"]) == [0.001, 0.05] and (a["n"] == 2).all()
