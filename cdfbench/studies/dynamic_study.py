"""Moving obstacles in the study (issue 33): every planar controller on the crossing,
oncoming and crowd classes, with the obstacles' speed swept from 0 (the static reading of
the same scenes) to twice the robot's speed bound, and the multi-agent position swap.

Each controller treats the obstacles as static where they are at each step (the frozen
reading, decision H22), and each one with a time term (``spec.time_term_of``) runs beside
its parent with the parent's parameters, so the pair differs by the term alone (H23):
what the term buys is the paired difference on the same starts. Parameters are those each
chose on the study's static random training fields (``results/tuned.toml``), as for the
static classes (SC6): nothing is tuned on moving scenes. Finished pieces are stored by
content key under ``results/dynamic/parts/``; the runs go to ``results/dynamic/runs.csv``.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import pandas as pd

from cdfbench.exceptions import CdfbenchError
from cdfbench.studies.pieces import StudyOutput

if TYPE_CHECKING:
    from cdfbench.studies.piece_runner import Workers

CLASSES = ("crossing", "oncoming", "crowd")
SPEEDS = (0.0, 0.5, 1.0, 2.0)  # times the robot's speed bound; 0: the class's static reading
# the planar controllers, each frozen one beside its time term
CONTROLLERS = ("qp_cdf", "qp_cdf_tv", "clf_cbf_qp", "clf_cbf_qp_tv", "clf_cbf_qp_rotated",
               "mpc_cbf", "mpc_cbf_tv",
               "grad_rho", "grad_rho_tv", "apf", "nav_fn", "social_force", "nominal",
               "planner")  # fmt: skip
FIELDS, STARTS = 10, 4  # per class and speed, the command's default


def _stderr(message: str) -> None:
    print(f"cdfbench: {message}", file=sys.stderr)


def run_dynamic_study(
    out: str | Path | None = None,
    *,
    classes: Sequence[str] = CLASSES,
    controllers: Sequence[str] = CONTROLLERS,
    speeds: Sequence[float] = SPEEDS,
    fields: int = FIELDS,
    starts: int = STARTS,
    seed: int | None = None,
    tuned: bool | str | Path | None = True,
    jobs: int | Workers = 1,
    rerun: bool = False,
    progress: bool = True,
    log: Callable[[str], None] = _stderr,
) -> list[Path]:
    """The runs, one row per (controller, class, speed, scene, start), in
    ``results/dynamic/runs.csv`` (columns ``scene_class``, ``speed``, ``reading``: "frozen",
    "time term" or "own law", and ``pair``: the frozen controller a row is read against)."""
    from cdfbench.bench.suites import suite_scenarios
    from cdfbench.controllers.registry import controller_class
    from cdfbench.exceptions import did_you_mean
    from cdfbench.studies.defaults import applicable_planar
    from cdfbench.studies.piece_runner import Piece
    from cdfbench.studies.pieces import PartStore, run_stored
    from cdfbench.studies.robustness import piece_rows, tuned_parameters, write_runs
    from cdfbench.studies.study import EVAL_SEED, with_features

    for name in classes:
        if name not in CLASSES:
            raise CdfbenchError(f"no moving scene class '{name}'{did_you_mean(name, CLASSES)}; "
                                f"the classes: {', '.join(CLASSES)}")  # fmt: skip
    for speed in speeds:  # the classes refuse a bad speed too, but before any run
        suite_scenarios(classes[0], 0, n_fields=1, n_starts=1, speed=speed)
    classes_of = {name: controller_class(name) for name in controllers}
    probe = suite_scenarios(classes[0], 0, n_fields=1, n_starts=1)[0]
    controllers = applicable_planar(controllers, probe, "moving obstacles", log)
    seed = EVAL_SEED if seed is None else seed
    results = Path(out) / "results" if out else Path("results")
    chosen, where = tuned_parameters(results, tuned, "single_integrator")
    directory = results / "dynamic"
    directory.mkdir(parents=True, exist_ok=True)
    store = PartStore(directory / "parts")
    plan = [(name, float(speed)) for name in classes for speed in speeds]
    log(f"moving obstacles: {', '.join(classes)} at speeds {', '.join(f'{s:g}' for s in speeds)}"
        f", {fields} x {starts} starts each (seed {seed}); controllers with the parameters "
        f"of {where}")  # fmt: skip
    clock = time.perf_counter()
    scene_sets = [suite_scenarios(name, seed, n_fields=fields, n_starts=starts, speed=speed)
                  for name, speed in plan]  # fmt: skip
    pieces = [Piece(scenes, c, dict(chosen.get(c, {}))) for scenes in scene_sets
              for c in controllers]  # fmt: skip
    done = iter(run_stored(pieces, store, jobs=jobs, refresh=rerun, progress=progress))
    parts = []
    for (name, speed), scenes in zip(plan, scene_sets):
        level = {"scene_class": name, "speed": speed}
        runs = pd.concat([piece_rows(next(done), c, dict(chosen.get(c, {})), level)
                          for c in controllers], ignore_index=True)  # fmt: skip
        parts.append(with_features(runs, scenes))
    frame = pd.concat(parts, ignore_index=True)
    frame["reading"] = [_reading(classes_of[c]) for c in frame["controller"]]
    frame["pair"] = [classes_of[c].spec.time_term_of or c for c in frame["controller"]]
    # each scene is one field of one class at one speed: the intervals resample them
    path = write_runs(frame, "dynamic", "scene", directory / "runs.csv")
    log(f"moving obstacles: {len(frame)} runs in {time.perf_counter() - clock:.1f} s")
    return [path]


# the multi-agent swap (cdfbench.sim.swap): every planar controller but the planner (a
# replan a step for each agent) on 4, 8 and 16 agents, a few seeded circles each
SWAP_CONTROLLERS = ("qp_cdf", "qp_cdf_tv", "clf_cbf_qp", "clf_cbf_qp_tv", "clf_cbf_qp_rotated",
                    "mpc_cbf", "mpc_cbf_tv",
                    "grad_rho", "grad_rho_tv", "apf", "nav_fn", "social_force",
                    "nominal")  # fmt: skip
SWAP_AGENTS = (4, 8, 16)
SWAP_INSTANCES = 4


def _swap_row(job) -> dict:
    """One swap run as a row (a worker's task: module level, so it pickles)."""
    from cdfbench.controllers import make_controller
    from cdfbench.sim.swap import run_swap
    from cdfbench.studies.defaults import default_solver

    name, params, n_agents, seed = job

    def make(scene):
        return make_controller(name, scene, default_solver(name, True, scene), **params)

    run = run_swap(make, n_agents, seed)
    return {"controller": name, "agents": n_agents, "instance": seed, "status": run.status,
            "time": run.time, "reached": run.reached, "min_clearance": run.min_clearance,
            "step_time_us": run.step_time_us, "error_msg": run.message,
            "params": json.dumps(params, sort_keys=True)}  # fmt: skip


def run_swap_study(
    out: str | Path | None = None,
    *,
    controllers: Sequence[str] = SWAP_CONTROLLERS,
    agents: Sequence[int] = SWAP_AGENTS,
    instances: int = SWAP_INSTANCES,
    tuned: bool | str | Path | None = True,
    jobs: int | Workers = 1,
    progress: bool = True,
    log: Callable[[str], None] = _stderr,
) -> Path:
    """Every controller on the swap of each number of ``agents``, ``instances`` seeded
    circles each (the same for every controller), into ``results/dynamic/swap.csv``."""
    from concurrent.futures import ProcessPoolExecutor

    from tqdm import tqdm

    from cdfbench.bench import provenance
    from cdfbench.controllers import is_applicable
    from cdfbench.controllers.registry import controller_class
    from cdfbench.sim.swap import agent_scene, swap_positions
    from cdfbench.studies.piece_runner import Workers
    from cdfbench.studies.robustness import tuned_parameters

    for name in controllers:
        controller_class(name)
    probe = agent_scene(0, *swap_positions(4))
    controllers = [c for c in controllers if is_applicable(c, probe)]
    results = Path(out) / "results" if out else Path("results")
    chosen, where = tuned_parameters(results, tuned, "single_integrator")
    plan = [(c, dict(chosen.get(c, {})), n, seed) for n in agents for seed in range(instances)
            for c in controllers]  # fmt: skip
    log(f"multi-agent swap: {', '.join(map(str, agents))} agents, {instances} circles each, "
        f"{len(controllers)} controllers with the parameters of {where}")  # fmt: skip
    clock = time.perf_counter()
    workers = Workers.of(jobs).jobs
    bar = tqdm(total=len(plan), unit="swap", disable=not progress, file=sys.stderr)
    rows = []
    with ProcessPoolExecutor(max_workers=workers) if workers > 1 else _InProcess() as pool:
        for row in pool.map(_swap_row, plan):
            rows.append(row)
            bar.update()
    bar.close()
    directory = results / "dynamic"
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / "swap.csv"
    tmp = path.with_suffix(".csv.tmp")
    pd.DataFrame(rows).to_csv(tmp, index=False)
    tmp.replace(path)
    provenance.record(path)
    log(f"multi-agent swap: {len(rows)} runs in {time.perf_counter() - clock:.1f} s")
    return path


class _InProcess:
    """``map`` in this process (one job), as the pool's context manager."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def map(self, function, items):
        return map(function, items)


SHOWN = ("qp_cdf", "qp_cdf_tv", "clf_cbf_qp", "clf_cbf_qp_tv")  # the figures' runs
SHOWN_SPEED = 1.0  # the figures' obstacle speed (the highest swept below it if not swept)


def replay_runs(runs_csv: Path, *, seed: int | None = None):
    """Per class: (scenario, [(controller, Trajectory)]) of the figures: field 0, start 0 at
    :data:`SHOWN_SPEED`, each of :data:`SHOWN` that ran, with the parameters of its rows,
    run again one at a time (the same runs as the table's: the rollout is deterministic)."""
    import json

    from cdfbench.bench.suites import suite_scenarios
    from cdfbench.controllers import make_controller
    from cdfbench.sim.rollout import rollout
    from cdfbench.studies.defaults import default_solver
    from cdfbench.studies.study import EVAL_SEED

    runs = pd.read_csv(runs_csv)
    speeds = sorted(runs["speed"].unique())
    speed = max([s for s in speeds if s <= SHOWN_SPEED] or speeds[-1:])
    shown = {}
    for name, group in runs.groupby("scene_class", sort=False):
        scenario = suite_scenarios(name, EVAL_SEED if seed is None else seed, n_fields=1,
                                   n_starts=1, speed=float(speed))[0]  # fmt: skip
        params = group.groupby("controller")["params"].first()
        pairs = []
        for controller in [c for c in SHOWN if c in params.index]:
            made = make_controller(controller, scenario, default_solver(controller, True, scenario),
                                   **json.loads(params[controller]))  # fmt: skip
            pairs.append((controller, rollout(scenario, made, scenario.initial_states[0])))
        if pairs:
            shown[name] = (scenario, pairs, speed)
    return shown


def _reading(cls) -> str:
    """ "time term" (a frozen parent's variant), "own law" (reads the motion with no frozen
    twin: the social force) or "frozen"."""
    if cls.spec.time_term_of:
        return "time term"
    return "own law" if cls.time_term else "frozen"


def write_dynamic_section(runs_csv, swap_csv, reports_dir, *, seed=None, formats=("png",),
                          dpi=150, animate=True) -> Path:  # fmt: skip
    """``reports_dir/dynamic.md`` from the study's CSVs, with the paths and tracks figure
    (and, with ``animate``, a GIF) of one run per class, replayed."""
    from cdfbench.report.dynamic_figures import animate_runs, plot_tracks
    from cdfbench.report.dynamic_tables import write_dynamic_report
    from cdfbench.report.plots import save_figure

    fig_dir = Path(reports_dir) / "figures"
    figures = []
    for name, (scenario, pairs, speed) in replay_runs(runs_csv, seed=seed).items():
        what = f"{name} at speed {speed:g}: field 0, start 0"
        fig = plot_tracks(scenario, pairs, f"{what}; marks every second")
        stem = save_figure(fig, fig_dir, f"dynamic_{name}_tracks", formats, dpi)
        figures.append((f"Paths and tracks, {what}", stem))
        if animate:
            gif = animate_runs(scenario, pairs, fig_dir / f"dynamic_{name}.gif")
            figures.append((f"Animation, {what}", gif.name))
    return write_dynamic_report(runs_csv, Path(reports_dir) / "dynamic.md", figures=figures,
                                swap=swap_csv, formats=formats, dpi=dpi)  # fmt: skip


def write_dynamic_study(out, reports_dir, *, formats=("png",), dpi=150, animate=True,
                        **options) -> StudyOutput:  # fmt: skip
    """Run :func:`run_dynamic_study` and write its report section, ``reports_dir/dynamic.md``,
    with its figures: the paths with the obstacles' tracks and, with ``animate``, one GIF of
    the same runs per class."""
    swap = options.pop("swap", True)
    swap_options = {k: options[k] for k in ("tuned", "jobs", "progress", "log") if k in options}
    swap_options["agents"] = options.pop("swap_agents", SWAP_AGENTS)
    if "controllers" in options:  # the planner replans each step for every agent: not here
        swap_options["controllers"] = [c for c in options["controllers"] if c != "planner"]
    swap_options["instances"] = options.pop("swap_instances", SWAP_INSTANCES)
    paths = run_dynamic_study(out, **options)
    swap_path = run_swap_study(out, **swap_options) if swap else None
    report = write_dynamic_section(paths[0], swap_path, reports_dir, seed=options.get("seed"),
                                   formats=formats, dpi=dpi, animate=animate)  # fmt: skip
    return StudyOutput(report, [*paths, *([swap_path] if swap_path else [])])


__all__ = [
    "CLASSES",
    "CONTROLLERS",
    "SPEEDS",
    "run_dynamic_study",
    "run_swap_study",
    "write_dynamic_section",
    "write_dynamic_study",
]
