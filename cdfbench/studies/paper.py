"""Reproduce the paper's examples: run them and draw Figs. 1-3 under ``reports/figures``."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

from cdfbench.bench.suites.dubins import dubins_scenario
from cdfbench.bench.suites.duffing import duffing_scenario
from cdfbench.controllers import make_controller
from cdfbench.model.systems import DubinsCar
from cdfbench.report.plots import (
    plot_density,
    plot_dubins_figure,
    plot_duffing_figure,
    save_figure,
)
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


CAR_START_BOX = ((-1.0, 0.0), (-1.5, 1.5))  # x1, x2 of the sampled car starts: left of the rings
SAMPLE_CONTROLLERS = {  # label -> controller, solver (batched where it can), scene setting
    "qp_cdf": ("qp_cdf", "cdf_exact", None),
    "qp_cdf, paper's heading law": ("qp_cdf", "cdf_exact", "paper"),
    "clf_cbf_qp": ("clf_cbf_qp", "cbf_exact", None),
    "grad_rho": ("grad_rho", None, None),
    "cbf_qp_native": ("cbf_qp_native", "piqp", None),
}


def car_start_sample(n_starts: int = 200, seed: int = 0, progress: bool = False) -> list[dict]:
    """The paper's car scene from ``n_starts`` starts drawn uniformly from
    :data:`CAR_START_BOX` at uniform headings (``numpy.random.default_rng(seed)``), the
    same starts for every controller: one row per controller with the outcome counts, their
    95% Wilson intervals, and the median time to goal with a 95% percentile-bootstrap
    interval (``scipy.stats.bootstrap``; times lie on the dt grid, so BCa degenerates),
    over the runs that reached. ``progress``: a bar over the controllers."""
    import numpy as np
    from scipy.stats import bootstrap
    from tqdm import tqdm

    from cdfbench.report.stats import wilson_interval
    from cdfbench.sim.batch import rollout_batch, supports

    rng = np.random.default_rng(seed)
    (x_lo, x_hi), (y_lo, y_hi) = CAR_START_BOX
    starts = np.column_stack(
        [
            rng.uniform(x_lo, x_hi, n_starts),
            rng.uniform(y_lo, y_hi, n_starts),
            rng.uniform(-np.pi, np.pi, n_starts),
        ]
    )
    base = dubins_scenario()
    rows = []
    bar = tqdm(SAMPLE_CONTROLLERS.items(), desc=f"car, {n_starts} starts", unit="controller",
               disable=not progress, file=sys.stderr)  # fmt: skip
    for label, (name, solver, heading) in bar:
        bar.set_postfix_str(label)
        scene = paper_setting(base) if heading == "paper" else base
        if name != "cbf_qp_native" and supports(scene):
            out = rollout_batch(scene, starts, make_controller(name, scene, solver=solver))
            status, ttg = out["status"], out["time_to_goal"]
        else:
            metrics = [
                trajectory_metrics(
                    rollout(scene, make_controller(name, scene, solver=solver), x0), scene
                )
                for x0 in tqdm(
                    starts,
                    desc=f"{label}, one at a time",
                    unit="run",
                    leave=False,
                    disable=not progress,
                    file=sys.stderr,
                )  # fmt: skip
            ]
            status = np.array([m["status"] for m in metrics])
            ttg = np.array([m["time_to_goal"] for m in metrics])
        row = {"controller": label, "n": n_starts}
        for outcome in ("reached", "collision", "stalled", "timeout", "infeasible"):
            k = int(np.sum(status == outcome))
            lo, hi = wilson_interval(k, n_starts)
            row[outcome] = k
            row[f"{outcome}_ci"] = [round(lo, 4), round(hi, 4)]
        reached = ttg[np.isfinite(ttg)]
        row["median_time_to_goal"] = float(np.median(reached)) if len(reached) else None
        if len(reached) > 2:
            ci = bootstrap(
                (reached,), np.median, method="percentile", random_state=seed
            ).confidence_interval
            row["median_time_to_goal_ci"] = [round(float(ci.low), 3), round(float(ci.high), 3)]
        rows.append(row)
    return rows


def write_paper_section(reports_dir, figures) -> Path:
    """grid.md's section of the paper's figures (``reports_dir/paper.md``), as ``paper``
    wrote them into ``reports_dir/figures``."""
    from cdfbench.report.sections import write_section

    body = "\n".join(["Written by `python -m cdfbench paper`; see `docs/reproduction.md`.", "",
                      *[f"![{f}](figures/{f})" for f in figures]])  # fmt: skip
    return write_section(Path(reports_dir) / "paper.md", body, title="The paper's figures",
                         summary="", place="grid", order=60)  # fmt: skip


def reproduce_paper(
    out_dir="reports/figures",
    solver: str = "cdf_exact",
    formats=("png",),
    dpi: int = 150,
    car_sample: bool = False,
    progress: bool = False,
) -> dict:
    """Run the Duffing (7 starts) and Dubins examples with QP-CDF; save the three figures
    in each of ``formats``. ``car_sample`` adds the car scene from 200 sampled starts
    (:func:`car_start_sample`, every controller: minutes, not seconds, so only on request;
    ``python -m cdfbench paper`` asks for it). ``progress``: say each phase on stderr.

    Returns:
        {"duffing": [summary per start], "dubins": [summary], "figures": [paths]}, and
        "dubins_sample" (one row per controller) with ``car_sample``.
    """

    def say(message):
        if progress:
            print(f"cdfbench: paper: {message}", file=sys.stderr, flush=True)

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    duffing = paper_setting(duffing_scenario())
    make_controller("qp_cdf", duffing, solver=solver)  # a bad solver: one message, first
    say(f"the Duffing oscillator from its {len(duffing.initial_states)} starts, and the car")
    duffing_runs = [
        rollout(duffing, make_controller("qp_cdf", duffing, solver=solver), x0)
        for x0 in duffing.initial_states
    ]
    dubins = paper_setting(dubins_scenario())
    car_run = rollout(
        dubins, make_controller("qp_cdf", dubins, solver=solver), dubins.initial_states[0]
    )

    say("the three figures")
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
        stem = Path(name).stem
        save_figure(fig, out, stem, formats, dpi)
        paths += [str(out / f"{stem}.{fmt}") for fmt in formats]
    summary = {
        "duffing": [summarise(t, duffing) for t in duffing_runs],
        "dubins": [summarise(car_run, dubins)],
        "figures": paths,
    }
    if out.name == "figures":  # a report's figures: its section lists them
        write_paper_section(out.parent, [Path(p).name for p in paths if p.endswith(".png")])
    if car_sample:
        say("the car from 200 sampled starts, every controller (minutes)")
        summary["dubins_sample"] = car_start_sample(progress=progress)
    return summary
