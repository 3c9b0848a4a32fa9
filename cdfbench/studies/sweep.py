"""Parameter sensitivity: a suite run for every value (or pair of values) of controller
parameters, with success, stall and collision rates and the median time to goal."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pandas as pd

from cdfbench.exceptions import CdfbenchError, ParameterError, did_you_mean


def parse_param(text: str) -> tuple[str, list]:
    """'beta=0.001,0.01' -> ('beta', [0.001, 0.01]); values are numbers or strings."""
    if "=" not in text:
        raise CdfbenchError(f"--param must look like name=v1,v2,...; got {text!r}")
    name, values = text.split("=", 1)
    out = []
    for v in values.split(","):
        v = v.strip()
        try:
            out.append(float(v) if any(c in v for c in ".e") else int(v))
        except ValueError:
            out.append(v)
    if not name or not out:
        raise CdfbenchError(f"--param needs a name and at least one value; got {text!r}")
    return name.strip(), out


def run_sweep(
    suite: str,
    controller: str,
    params: dict,
    *,
    solver=None,
    out_dir="reports/sweep",
    seeds=(0,),
    suite_options=None,
    jobs: int = 1,
    progress: bool = True,
    rerun: bool = False,
):
    """Run the grid for every combination of ``params`` ({name: [values]}) and summarise.

    Returns:
        (summary DataFrame with one row per combination, the sweep's rows of the results
        CSV).
    """
    from cdfbench.bench.grid import build_grid, run_grid
    from cdfbench.controllers.registry import controller_class, controller_defaults
    from cdfbench.studies.basins import default_solver

    if not 1 <= len(params) <= 2:
        raise CdfbenchError("sweep over one or two parameters")
    known = controller_defaults(controller_class(controller))  # UnknownName for a bad name
    for name in params:
        if name not in known:
            raise ParameterError(
                f"{controller} has no parameter '{name}'{did_you_mean(name, known)}; its "
                f"parameters: {', '.join(known)}"
            )
    solver = solver or default_solver(controller)
    names = list(params)
    combos = [dict(zip(names, values)) for values in itertools.product(*params.values())]
    cells = []
    for combo in combos:
        cells += build_grid(
            suites=[suite],
            controllers=[controller],
            solvers=[solver] if solver else None,
            seeds=seeds,
            suite_options=suite_options,
            controller_params={controller: combo},
        )
    _check_values(controller, solver, combos, cells[0].scenario)
    out = Path(out_dir)
    csv = run_grid(cells, out, jobs=jobs, progress=progress, rerun=rerun)
    frame = pd.read_csv(csv)
    frame = frame[frame["run_id"].isin({c.run_id for c in cells})]
    by_id = {c.run_id: c.params for c in cells}
    rows = []
    for combo in combos:
        ids = {rid for rid, p in by_id.items() if p == combo}
        g = frame[frame["run_id"].isin(ids) & (frame["status"] != "not_applicable")]
        n = len(g)
        reached = g[g["status"] == "reached"]
        rows.append(
            {
                **combo,
                "n": n,
                "success_rate": (g["status"] == "reached").mean() if n else np.nan,
                "stall_rate": (g["status"] == "stalled").mean() if n else np.nan,
                "collision_rate": (g["status"] == "collision").mean() if n else np.nan,
                "timeout_rate": (g["status"] == "timeout").mean() if n else np.nan,
                "error_rate": (g["status"] == "error").mean() if n else np.nan,
                "time_to_goal_median": reached["time_to_goal"].median(),
            }
        )
    summary = pd.DataFrame(rows)
    summary.to_csv(out / f"sweep_{controller}.csv", index=False)
    return summary, frame


def _check_values(controller: str, solver, combos, scenario) -> None:
    """Build and reset the controller with every combination before any run: a value it
    refuses (alpha = -1, beta = nan) is bad input, not a table of errors."""
    from cdfbench.controllers import make_controller

    for combo in combos:
        try:
            make_controller(controller, scenario, solver=solver, **combo).reset(scenario)
        except (CdfbenchError, TypeError, ValueError) as exc:
            shown = ", ".join(f"{k}={v}" for k, v in combo.items())
            raise ParameterError(f"--param {shown}: {exc}") from None


def plot_sweep(summary: pd.DataFrame, names: list[str], title: str = ""):
    """Rates against one parameter (lines, log x if positive), or heat maps for two."""
    from matplotlib.figure import Figure

    rates = ["success_rate", "stall_rate", "collision_rate", "timeout_rate", "error_rate"]
    metrics = rates[:3] + ["time_to_goal_median"]
    if len(names) == 1:
        fig = Figure(figsize=(9.0, 3.4), layout="constrained")
        ax_rate, ax_time = fig.subplots(1, 2)
        x = summary[names[0]]
        for m in rates:
            ax_rate.plot(x, summary[m], "o-", label=m.replace("_", " "))
        ax_time.plot(x, summary["time_to_goal_median"], "o-", color="k")
        for ax in (ax_rate, ax_time):
            ax.set_xlabel(names[0])
            if np.all(np.asarray(x, dtype=float) > 0):
                ax.set_xscale("log")
            ax.grid(alpha=0.3)
        ax_rate.set(ylabel="rate", ylim=(-0.05, 1.05))
        ax_rate.legend(fontsize=8)
        ax_time.set(ylabel="median time to goal [s]")
    else:
        fig = Figure(figsize=(13.0, 3.4), layout="constrained")
        axes = fig.subplots(1, 4)
        a, b = names
        for ax, m in zip(axes, metrics):
            table = summary.pivot(index=b, columns=a, values=m)
            im = ax.imshow(table.to_numpy(float), origin="lower", aspect="auto", cmap="viridis")
            ax.set_xticks(range(table.shape[1]), [f"{v:g}" for v in table.columns])
            ax.set_yticks(range(table.shape[0]), [f"{v:g}" for v in table.index])
            ax.set(xlabel=a, ylabel=b, title=m.replace("_", " "))
            fig.colorbar(im, ax=ax, shrink=0.8)
    fig.suptitle(title, fontsize=9)
    return fig


def sweep_markdown(summary: pd.DataFrame, names: list[str]) -> str:
    head = " | ".join(names)
    lines = [
        f"| {head} | n | success | stall | collision | timeout | error | median time to goal [s] |",
        "|" + "---|" * (len(names) + 7),
    ]
    for r in summary.to_dict("records"):
        vals = " | ".join(
            f"{r[n]:g}" if isinstance(r[n], int | float) else str(r[n]) for n in names
        )
        lines.append(
            f"| {vals} | {r['n']} | {r['success_rate']:.0%} | {r['stall_rate']:.0%} | "
            f"{r['collision_rate']:.0%} | {r['timeout_rate']:.0%} | {r['error_rate']:.0%} | "
            f"{r['time_to_goal_median']:.2f} |"
        )
    return "\n".join(lines)


def write_sweep(summary, names, out_dir, controller: str, suite: str) -> str:
    """Write ``sweep_<controller>.md`` and its figure under ``out_dir``; return the table."""
    out = Path(out_dir)
    figure = out / f"sweep_{controller}.png"
    plot_sweep(summary, names, f"{controller} on {suite}").savefig(figure, dpi=110)
    text = sweep_markdown(summary, names)
    (out / f"sweep_{controller}.md").write_text(text + f"\n\n![sweep]({figure.name})\n")
    return text


__all__ = ["parse_param", "plot_sweep", "run_sweep", "sweep_markdown", "write_sweep"]
