"""Reproduce the paper's examples: run them and draw Figs. 1-3 under ``reports/figures``."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from cdfbench.bench.suites.dubins import dubins_scenario
from cdfbench.bench.suites.duffing import duffing_scenario
from cdfbench.controllers import make_controller
from cdfbench.model.systems import DubinsCar
from cdfbench.report.plots import plot_density, plot_dubins_figure, plot_duffing_figure
from cdfbench.sim.metrics import trajectory_metrics
from cdfbench.sim.rollout import rollout

FIGURES = ("fig1_density.png", "fig2_duffing.png", "fig3_dubins.png")


def summarise(trajectory, scenario) -> dict:
    """The numbers docs/reproduction.md reports for one trajectory."""
    m = trajectory_metrics(trajectory, scenario)
    return {
        "start": [float(v) for v in trajectory.x[0]],
        "status": trajectory.status,
        "time_s": float(trajectory.t[-1]),
        "min_clearance": m["min_clearance"],
        "steps": m["n_steps"],
        "relaxed_steps": m["qp_infeasible_steps"],
        "solver_errors": m["solver_failures"],
        "max_relaxation": m["max_relaxation"],
    }


def paper_setting(scenario):
    """The paper's examples as the paper ran them: the Duffing with Algorithm 1's minimum-norm
    cost (no nominal), the car with the LQR nominal (decision C2) and the paper's heading law
    (v = ||u||). The benchmark's defaults differ (docs/decisions.md D8, C6); this keeps the
    reproduction faithful."""
    if isinstance(scenario.system, DubinsCar):
        return dataclasses.replace(scenario, heading={**scenario.heading, "speed": "paper"})
    return dataclasses.replace(scenario, controllers={"qp_cdf": {"nominal": "none"}})


def reproduce_paper(out_dir="reports/figures", solver: str = "cdf_exact") -> dict:
    """Run the Duffing (7 starts) and Dubins examples with QP-CDF; save the three figures.

    Returns:
        {"duffing": [summary per start], "dubins": [summary], "figures": [paths]}.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    duffing = paper_setting(duffing_scenario())
    duffing_runs = [
        rollout(duffing, make_controller("qp_cdf", duffing, solver=solver), x0)
        for x0 in duffing.initial_states
    ]
    dubins = paper_setting(dubins_scenario())
    car_run = rollout(
        dubins, make_controller("qp_cdf", dubins, solver=solver), dubins.initial_states[0]
    )

    density_duffing = make_controller("qp_cdf", duffing, solver=solver)
    density_duffing.reset(duffing)
    fig1 = plot_density(
        density_duffing.density, (-2, 2), (-2, 2), title=r"Duffing density $\rho(x)$, target (1, 0)"
    )
    labels = [f"({x0[0]:g}, {x0[1]:g})" for x0 in duffing.initial_states]
    fig2 = plot_duffing_figure(duffing_runs, duffing, labels)
    fig3 = plot_dubins_figure(car_run, dubins)
    paths = []
    for fig, name in zip((fig1, fig2, fig3), FIGURES):
        path = out / name
        fig.savefig(path, dpi=130)
        paths.append(str(path))
    return {
        "duffing": [summarise(t, duffing) for t in duffing_runs],
        "dubins": [summarise(car_run, dubins)],
        "figures": paths,
    }
