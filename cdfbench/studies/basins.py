"""Basin maps: a grid of initial states, each run to its outcome, for each controller.

The paper claims QP-CDF drives almost every start to the target (Theorem 1); CLF-CBF-QP is
known to have stable equilibria on the safe-set boundary (Reis, Aguiar, Tabuada 2021). A
map of outcomes over a grid of starts measures both. On the single integrator, the Duffing
oscillator or the car with circle obstacles, QP-CDF (``cdf_exact``), CLF-CBF-QP (the exact
solver of :mod:`cdfbench.solvers.cbf_exact`) and grad rho run batched
(:mod:`cdfbench.sim.batch`); every other case runs one start at a time. A command's maps
run side by side on its workers (:mod:`cdfbench.studies.piece_runner`), one map a task.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
import pandas as pd

from cdfbench.bench import provenance
from cdfbench.controllers import make_controller
from cdfbench.model.systems import DoubleIntegrator
from cdfbench.report.stats import wilson_interval
from cdfbench.sim.metrics import RUN_METRICS
from cdfbench.studies.defaults import default_region, default_solver, runs_batched

if TYPE_CHECKING:
    from cdfbench.studies.piece_runner import Workers

OUTCOME_COLOURS = {
    "reached": "#4daf4a",
    "collision": "#e41a1c",
    "stalled": "#ff7f00",
    "timeout": "#984ea3",
    "diverged": "#000000",
    "error": "#a65628",
    "inside": "#bbbbbb",
}


HEADINGS = ("goal", "random")  # the car's initial headings on a map


def start_grid(scenario, resolution: int, region=None, headings: str = "goal", seed: int = 0):
    """(states, plane points, inside): a resolution x resolution grid of starts.

    The car starts facing the goal (``headings="goal"``) or at headings drawn uniformly
    from [-pi, pi) by ``numpy.random.default_rng(seed)`` (``"random"``); the double
    integrator at rest.
    """
    if headings not in HEADINGS:
        raise ValueError(f"headings must be one of {HEADINGS}, got {headings!r}")
    (x_lo, x_hi), (y_lo, y_hi) = region or default_region(scenario)
    xs, ys = np.linspace(x_lo, x_hi, resolution), np.linspace(y_lo, y_hi, resolution)
    X, Y = np.meshgrid(xs, ys)
    plane = np.column_stack([X.ravel(), Y.ravel()])
    system = scenario.system
    if system.planar_model is not None:  # the car, the bicycle (its wheels straight)
        if headings == "goal":
            goal = scenario.target
            heading = np.arctan2(goal[1] - plane[:, 1], goal[0] - plane[:, 0])
        else:
            heading = np.random.default_rng(seed).uniform(-np.pi, np.pi, len(plane))
        states = np.column_stack([plane, heading, np.zeros((len(plane), system.n_x - 3))])
    elif isinstance(system, DoubleIntegrator):  # at rest
        states = np.column_stack([plane, np.zeros((len(plane), system.n_x - 2))])
    else:
        states = plane.copy()
    # inside an obstacle grown by the body: refused as a start by every scenario, not run
    grown = scenario.grown_obstacles
    inside = np.array([any(ob.contains(s) for ob in grown) for s in states])
    inside |= scenario.distance_to_goal(states) <= scenario.goal_tolerance
    return states, plane, inside


def _one(args):
    """One start of a map one at a time (:func:`cdfbench.sim.runs.run_one`), on a worker."""
    from cdfbench.sim.runs import run_one

    scenario, name, solver, x0, index = args
    return run_one(scenario, make_controller(name, scenario, solver=solver), x0, index)


def basin_map(
    scenario,
    controller: str,
    *,
    resolution: int = 40,
    solver: str | None = None,
    region=None,
    jobs: int | Workers = 1,
    batched: bool = True,
    headings: str = "goal",
    seed: int = 0,
) -> pd.DataFrame:
    """One row per grid start: x1, x2, the car's initial heading (theta0), status ("inside"
    for starts in an obstacle or at the goal), time (s), the final position, the last 5 s's
    tail statistics and the failure cause (:mod:`cdfbench.sim.causes`).
    ``batched=False`` runs every start one at a time (the qpsolvers path), those and the
    batch's fallback starts on ``jobs`` (a count, or a
    :class:`~cdfbench.studies.piece_runner.Workers`); ``headings`` and ``seed``: see
    :func:`start_grid`."""
    from cdfbench.sim.runs import run_starts
    from cdfbench.studies.piece_runner import run_pieces

    states, plane, inside = start_grid(scenario, resolution, region, headings, seed)
    todo = np.flatnonzero(~inside)

    def on_workers(positions):  # the batch's hand-overs, or every start, on the workers
        args = [(scenario, controller, solver, states[todo[p]], todo[p]) for p in positions]
        return run_pieces(args, _one, jobs=jobs) if args else []

    found, _, _ = run_starts(
        scenario,
        lambda: make_controller(controller, scenario, solver=solver),
        states[todo],
        batched=batched and runs_batched(controller, solver, scenario),
        indices=todo,
        one_at_a_time=on_workers,
    )
    runs = pd.DataFrame(found, index=todo, columns=list(RUN_METRICS))
    status = np.full(len(states), "inside", dtype=object)
    status[todo] = runs["status"].to_numpy(object)
    every = runs.reindex(range(len(states)))  # NaN at the starts inside
    frame = pd.DataFrame(
        {
            "x1": plane[:, 0],
            "x2": plane[:, 1],
            "theta0": states[:, 2] if scenario.system.planar_model is not None else np.nan,
            "status": status,
            "time_s": every["n_steps"].to_numpy(float) * scenario.dt,
            "final_x1": every["final_x1"].to_numpy(float),
            "final_x2": every["final_x2"].to_numpy(float),
            "tail_path": every["tail_path"].to_numpy(float),
            "tail_net": every["tail_net"].to_numpy(float),
            "tail_infeasible": every["tail_infeasible"].to_numpy(float),
        }
    )
    from cdfbench.sim.causes import failure_causes
    from cdfbench.sim.metrics import TAIL_TIME
    from cdfbench.studies.diagnose import design_controller

    frame["failure_cause"] = ""
    failed = frame.index[~frame["status"].isin(["inside", "reached"])]
    if len(failed):
        from cdfbench.controllers import is_applicable

        steps = max(1, round(TAIL_TIME / scenario.dt))
        planar = is_applicable(controller, scenario.design())  # else: no density, P = I
        design = design_controller(scenario, controller) if planar else None
        frame.loc[failed, "failure_cause"] = failure_causes(
            scenario, frame.loc[failed], design, steps
        )
    return frame


def outcome_fractions(frame: pd.DataFrame) -> pd.DataFrame:
    """Fraction of the starts (outside obstacles) in each outcome, with a 95% Wilson CI."""
    runs = frame[frame["status"] != "inside"]
    n = len(runs)
    rows = []
    for status in ("reached", "collision", "stalled", "timeout", "diverged", "error"):
        k = int((runs["status"] == status).sum())
        lo, hi = wilson_interval(k, n)
        rows.append(
            {
                "status": status,
                "count": k,
                "n": n,
                "fraction": k / n if n else math.nan,
                "lo": lo,
                "hi": hi,
            }
        )
    return pd.DataFrame(rows)


def plot_basin(frame: pd.DataFrame, scenario, title: str = "", ax=None, traps=None,
               infeasible=None, legend: bool = True):  # fmt: skip
    """The map coloured by outcome, obstacles and target drawn, stall points marked; the
    density's traps (red X) and QP-CDF's infeasible set (hatched) when given. Its legend
    inside the panel (``legend``), or its handles left on ``ax.basin_handles`` for one
    figure legend outside the panels."""
    from matplotlib.colors import ListedColormap
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch

    from cdfbench.report.plots import draw_obstacles

    fig = None
    if ax is None:
        fig = Figure(figsize=(5.0, 4.4), layout="constrained")
        ax = fig.add_subplot()
    names = list(OUTCOME_COLOURS)
    xs, ys = np.unique(frame["x1"]), np.unique(frame["x2"])
    codes = frame["status"].map({s: i for i, s in enumerate(names)}).to_numpy(float)
    grid = codes.reshape(len(ys), len(xs))
    dx, dy = (
        (xs[1] - xs[0]) / 2 if len(xs) > 1 else 0.5,
        (ys[1] - ys[0]) / 2 if len(ys) > 1 else 0.5,
    )
    ax.imshow(
        grid,
        origin="lower",
        cmap=ListedColormap(list(OUTCOME_COLOURS.values())),
        vmin=-0.5,
        vmax=len(names) - 0.5,
        interpolation="nearest",
        aspect="equal",
        extent=(xs[0] - dx, xs[-1] + dx, ys[0] - dy, ys[-1] + dy),
    )
    draw_obstacles(ax, scenario.obstacles)
    stalls = frame[frame["status"] == "stalled"]
    if len(stalls):
        ax.plot(
            stalls["final_x1"],
            stalls["final_x2"],
            "kx",
            ms=7,
            mew=1.5,
            zorder=8,
            label="stall points",
        )
    ax.plot(*scenario.target[:2], "*", color="yellow", ms=14, mec="k", zorder=9)
    present = [s for s in names if (frame["status"] == s).any()]
    handles = [Patch(color=OUTCOME_COLOURS[s], label=s) for s in present]
    if traps is not None and len(traps):
        ax.scatter(traps[:, 0], traps[:, 1], marker="X", s=70, c="red", edgecolor="white",
                   zorder=10, label="trap of rho")  # fmt: skip
        handles.append(ax.collections[-1])
    if infeasible is not None and np.any(infeasible):
        ax.contourf(xs, ys, infeasible.reshape(len(ys), len(xs)).astype(float), levels=[0.5, 1.5],
                    colors="none", hatches=["////"], zorder=7)  # fmt: skip
        handles.append(Patch(facecolor="none", hatch="////", label="QP-CDF infeasible"))
    if legend:
        ax.legend(handles=handles, fontsize=7, loc="upper left", framealpha=0.8)
    ax.basin_handles = handles
    ax.set_title(title, fontsize=9)
    ax.set(xlabel="$x_1$", ylabel="$x_2$")
    return fig if fig is not None else ax.figure


def solver_label(controller: str, scenario, fast: bool = True) -> str:
    solver = default_solver(controller, fast, scenario)
    batched = fast and runs_batched(controller, solver, scenario)
    return (solver or "closed form") + (", batched" if batched else "")


def _traps_and_infeasible(scenario, maps):
    """The traps of QP-CDF's density (plane points) and, on QP-CDF's map grid, where its
    QP is infeasible; (None, None) for scenes that are not planar or have no QP-CDF map."""
    from cdfbench.model.critical_points import traps as find_traps
    from cdfbench.studies.diagnose import design_controller, infeasible_set

    if scenario.design().system.n_x != 2 or "qp_cdf" not in maps:
        return None, None
    trap_points = find_traps(design_controller(scenario, "qp_cdf").density)
    frame = maps["qp_cdf"][0]
    plane = frame[["x1", "x2"]].to_numpy(float)
    free = (frame["status"] != "inside").to_numpy()
    return trap_points, infeasible_set(scenario, plane, free)


def basin_scenarios(suites=None, scenario_files=(), seed: int = 0) -> list:
    """The scenarios ``basins`` maps: the suites' (random_obstacles: its first
    single-integrator field) and the files'; by default the Duffing scene and field 0."""
    from cdfbench.bench.scenario_files import load_scenario
    from cdfbench.bench.suites import suite_scenarios

    scenarios = []
    for suite in suites or ([] if scenario_files else ["duffing", "random_obstacles"]):
        found = suite_scenarios(suite, seed)
        if suite == "random_obstacles":
            found = [s for s in found if s.system.name == "single_integrator"][:1]
        scenarios += found
    return scenarios + [load_scenario(p) for p in scenario_files]


class MapTask(NamedTuple):
    """One controller's basin map: a task for the command's workers."""

    scenario: object
    controller: str
    resolution: int
    solver: str | None
    region: object
    batched: bool
    headings: str
    seed: int


def _map(task: MapTask, jobs: int | Workers = 1) -> pd.DataFrame:
    """:func:`basin_map` of ``task``, its one-at-a-time starts on ``jobs`` (in this process
    by default: a worker's, when the map is a task of the command's pool)."""
    return basin_map(task.scenario, task.controller, resolution=task.resolution,
                     solver=task.solver, region=task.region, jobs=jobs, batched=task.batched,
                     headings=task.headings, seed=task.seed)  # fmt: skip


def map_label(scenario, headings: str = "goal") -> str:
    """A map's name: the scene's, and ``_random_heading`` for a car's random headings."""
    car = scenario.system.planar_model is not None  # the car, the bicycle
    return scenario.name + ("_random_heading" if car and headings == "random" else "")


def refuse_to_replace(out_dir, labels) -> None:
    """Refuse, before any run, maps that would replace (or, with fewer controllers, delete)
    maps of the same scenes in ``out_dir``: ``basins --suite duffing`` in the repository
    replaced the committed maps without a word (issue 30)."""
    from pathlib import Path

    from cdfbench.controllers import CONTROLLERS
    from cdfbench.exceptions import CdfbenchError

    folder = Path(out_dir) / "basins"
    held = {}
    for label in labels:
        files = sorted(f"{label}_{c}.csv" for c in CONTROLLERS
                       if (folder / f"{label}_{c}.csv").exists())  # fmt: skip
        if files:
            held[label] = files
    if held:
        label, files = next(iter(held.items()))
        more = f" and of {len(held) - 1} more scenes" if len(held) > 1 else ""
        raise CdfbenchError(
            f"{folder} already holds maps of {label} ({', '.join(files[:3])}"
            f"{', ...' if len(files) > 3 else ''}){more}: pass --replace to replace them, "
            "or --out another directory"
        )


def write_basins(
    scenario,
    out_dir,
    *,
    resolution: int,
    controllers=None,
    jobs: int | Workers = 1,
    region=None,
    resolutions: dict | None = None,
    fast: bool = True,
    headings: str = "goal",
    seed: int = 0,
    formats=("png",),
    dpi: int = 150,
    replace: bool = False,
) -> str:
    """Run every applicable controller's basin map of ``scenario``; write the CSVs under
    ``out_dir/basins/``, one figure ``out_dir/figures/basins_<name>.png``, and return the
    markdown section (fractions with 95% CIs). ``fast=False``: qpsolvers, one at a time.
    For the car, ``headings="random"`` maps seeded random initial headings (the map's name
    gets ``_random_heading``). Maps of this scene already in ``out_dir`` are refused
    before any run unless ``replace`` (:func:`refuse_to_replace`)."""
    from pathlib import Path

    from matplotlib.figure import Figure

    from cdfbench.controllers import CONTROLLERS, is_applicable

    out = Path(out_dir)
    label = map_label(scenario, headings)
    if not replace:
        refuse_to_replace(out, [label])
    (out / "basins").mkdir(parents=True, exist_ok=True)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    names = [c for c in (controllers or CONTROLLERS) if is_applicable(c, scenario)]
    car = scenario.system.planar_model is not None  # the car, the bicycle
    for other in set(CONTROLLERS) - set(names):  # a map redone without it: no stale CSV
        (out / "basins" / f"{label}_{other}.csv").unlink(missing_ok=True)
    from cdfbench.studies.piece_runner import Workers, run_pieces

    resolution_of = {name: (resolutions or {}).get(name, resolution) for name in names}
    tasks = [
        MapTask(
            scenario,
            name,
            resolution_of[name],
            default_solver(name, fast, scenario),
            region,
            fast,
            headings,
            seed,
        )  # fmt: skip
        for name in names
    ]
    if len(tasks) >= Workers.of(jobs).jobs:  # a map a task: every worker has one
        frames = run_pieces(tasks, _map, jobs=jobs)
    else:  # fewer maps than workers: one after another, their starts spread instead
        frames = [_map(task, jobs) for task in tasks]
    maps = {}
    for name, frame in zip(names, frames):
        frame.to_csv(out / "basins" / f"{label}_{name}.csv", index=False)
        provenance.record(out / "basins" / f"{label}_{name}.csv")
        maps[name] = (frame, resolution_of[name])
    from cdfbench.report.plots import MAX_COLUMNS, panel_grid

    cols = min(MAX_COLUMNS, len(maps))
    fig = Figure(figsize=(4.2 * cols, 3.9 * -(-len(maps) // cols) + 0.5), layout="constrained")
    axes = panel_grid(fig, len(maps))
    start_note = {
        "goal": "the car starts facing the goal",
        "random": f"the car's initial headings uniform in [-pi, pi), seed {seed}",
    }
    lines = [
        f"### {label}",
        "",
        *([f"Initial headings: {start_note[headings]}.", ""] if car else []),
        "| controller | solver | grid | starts | reached | stalled | collision | timeout | "
        "failures by cause |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    traps, infeasible = _traps_and_infeasible(scenario, maps)
    for ax, (name, (frame, res)) in zip(axes, maps.items()):
        solver = solver_label(name, scenario, fast)
        plot_basin(frame, scenario, f"{name} ({solver})", ax=ax, traps=traps,
                   infeasible=infeasible if name == "qp_cdf" else None,
                   legend=False)  # fmt: skip
        fr = outcome_fractions(frame).set_index("status")
        causes = frame.loc[frame["failure_cause"] != "", "failure_cause"].value_counts()
        by_cause = ", ".join(f"{c.replace('_', ' ')} {n}" for c, n in causes.items()) or "-"

        def cell(status, fr=fr):
            r = fr.loc[status]
            return f"{r['fraction']:.1%} ({r['lo']:.1%}-{r['hi']:.1%})"

        lines.append(
            f"| {name} | {solver} | {res} x {res} | "
            f"{int(fr['n'].iloc[0])} | {cell('reached')} | {cell('stalled')} | "
            f"{cell('collision')} | {cell('timeout')} | {by_cause} |"
        )
    from cdfbench.report.plots import save_figure

    handles = {h.get_label(): h for ax in axes for h in ax.basin_handles}
    fig.legend(list(handles.values()), list(handles), loc="outside lower center",
               ncols=len(handles), fontsize=8, frameon=False)  # fmt: skip
    figure = save_figure(fig, out / "figures", f"basins_{label}", formats, dpi)
    lines += ["", f"![basins {label}](figures/{figure})", ""]
    return "\n".join(lines)


BASINS_INTRO = (
    "Each start of a grid over the scenario's region run to its outcome "
    "(`python -m cdfbench basins`; grey: inside an obstacle; x: where stalled "
    "runs stopped). Fractions are of the starts outside the obstacles, with "
    "95% Wilson intervals."
)


def merge_sections(path, sections) -> str:
    """Write ``sections`` (each opening with ``### label``) into the report section
    ``path`` (basins.md): a section whose label the file holds replaces it in place, a new
    one is appended, and the file's other maps stay (``basins --suite duffing`` must not
    drop the others)."""
    from pathlib import Path

    from cdfbench.report.sections import body_of, write_section

    def label(section: str) -> str:
        return section.split("\n", 1)[0].strip()

    path = Path(path)
    kept = {}
    if path.exists():
        for part in ("\n" + body_of(path)).split("\n### ")[1:]:
            kept[label("### " + part)] = "### " + part.strip("\n") + "\n"
    for section in sections:
        kept[label(section)] = section.strip("\n") + "\n"
    text = "\n".join(kept.values())
    write_section(path, BASINS_INTRO + "\n\n" + text, title="Basin maps", summary="",
                  place="grid", order=10)  # fmt: skip
    return text
