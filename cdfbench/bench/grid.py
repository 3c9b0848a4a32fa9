"""The run grid: scenarios x starts x controllers x solvers x seeds, one independent run per
cell, executed serially or in processes, each result written the moment it arrives."""

from __future__ import annotations

import functools
import hashlib
import json
import math
import os
import platform
import sys
import traceback
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path

import numpy as np
import qpsolvers

from cdfbench.bench import provenance
from cdfbench.bench.executors import execute
from cdfbench.bench.results import ResultsFile
from cdfbench.bench.suites import SEEDED, suite_scenarios
from cdfbench.controllers import (
    CONTROLLERS,
    make_controller,
    names_where,
    solver_applies,
    why_not_applicable,
)
from cdfbench.exceptions import CdfbenchError, ResultsError, UnknownName
from cdfbench.sim.metrics import trajectory_metrics
from cdfbench.sim.rollout import rollout

DEFAULT_SOLVERS = ("piqp", "osqp", "clarabel")
PATH_POINTS = 400  # points kept of each run's path for the report's figures
SOLVER_PACKAGES = {
    "cdf_exact": "numba",  # QP-CDF's own solver, compiled by numba
    "cbf_exact": "numba",  # CLF-CBF-QP's own solver, compiled by numba
    "mpc_exact": "numba",  # MPC-CBF's own solver, compiled by numba
    "piqp": "piqp",
    "osqp": "osqp",
    "clarabel": "clarabel",
    "daqp": "daqp",
    "quadprog": "quadprog",
    "proxqp": "proxsuite",
    "highs": "highspy",
    "cvxopt": "cvxopt",
    "ecos": "ecos",
    "scs": "scs",
    "qpalm": "qpalm",
}


@dataclass(frozen=True)
class Cell:
    """One run: a start of a scenario, under one controller and solver."""

    suite: str
    scenario: object
    start_index: int
    controller: str
    solver: str  # "none" for controllers without a QP
    seed: int
    settings: str = "default"  # a name in cdfbench.solvers.qp.SETTINGS_PRESETS
    params: dict = field(default_factory=dict)

    @property
    def run_id(self) -> str:
        controller_params = {
            **dict(self.scenario.controllers.get(self.controller, {})),
            **self.params,
        }
        from cdfbench._version import __version__

        spec = dict(_spec(self.scenario))  # the whole scenario's, once: then per start
        spec["initial_states"] = spec["initial_states"][self.start_index]  # this start only
        key = [spec, self.controller, controller_params, self.solver, self.settings, self.seed,
               __version__]  # fmt: skip
        plugin = plugin_fingerprint(self.controller)
        if plugin is not None:  # a user's edited controller never reuses its old rows
            key.append(plugin)
        text = json.dumps(key, sort_keys=True, default=repr)
        return hashlib.sha1(text.encode()).hexdigest()[:16]


def _spec(scenario) -> dict:
    """``scenario.spec()``, kept on the scenario: a run id of each of 10,000 starts had
    serialised all 10,000 (the cost of a grid grew with the square of its starts)."""
    cached = scenario.__dict__.get("_run_spec")
    if cached is None:
        cached = scenario.spec()
        object.__setattr__(scenario, "_run_spec", cached)  # frozen: not one of its fields
    return cached


@functools.cache
def plugin_fingerprint(controller: str) -> str | None:
    """A hash of the source of a controller's module when it is not cdfbench's own (a
    plugin's, a test's): None for a built-in, whose code the version stands for. Taken once
    per process."""
    import inspect
    import sys

    from cdfbench.controllers.registry import controller_class

    module = sys.modules.get(controller_class(controller).__module__)
    if module is None or module.__name__.partition(".")[0] in ("cdfbench", "baselines"):
        return None
    try:
        source = inspect.getsource(module)
    except (OSError, TypeError):  # defined where no source is kept (an interactive session)
        return "no source"
    return hashlib.sha256(source.encode()).hexdigest()[:16]


def own_solvers() -> list[str]:
    """Solvers that controllers bring themselves (QP-CDF's, CLF-CBF-QP's and MPC-CBF's
    exact solvers)."""
    return sorted({s for cls in CONTROLLERS.values() for s in getattr(cls, "extra_solvers", ())})


def main_solver(cls, usable: Sequence[str]) -> str:
    """The solver a QP controller runs on every start: its own (fast, exact) solver if
    it has one among ``usable``, else the first of them."""
    own = [s for s in usable if s in getattr(cls, "extra_solvers", ())]
    return own[0] if own else usable[0]


def installed_solvers(wanted: Sequence[str] | None = None) -> list[str]:
    """The solvers to run: ``wanted`` (checked), or the installed ones of piqp, osqp and
    clarabel plus the controllers' own (``cdf_exact``)."""
    if wanted is None:
        return [s for s in DEFAULT_SOLVERS if s in qpsolvers.available_solvers] + own_solvers()
    for name in wanted:
        if name in qpsolvers.available_solvers or name in own_solvers():
            continue
        if name in SOLVER_PACKAGES:
            raise CdfbenchError(
                f"solver '{name}' is not installed; pip install 'qpsolvers[{name}]' installs "
                f"it (installed: {sorted(qpsolvers.available_solvers)})"
            )
        raise UnknownName("solver", name, qpsolvers.available_solvers)
    return list(wanted)


def build_grid(
    suites: Iterable[str] = ("duffing", "dubins", "random_obstacles"),
    controllers: Sequence[str] | None = None,
    solvers: Sequence[str] | None = None,
    seeds: Sequence[int] = (0,),
    scenario_files: Sequence[str] = (),
    suite_options: dict | None = None,
    controller_params: dict | None = None,
    settings: Sequence[str] = ("default",),
    scenarios: Sequence = (),
    study_starts: int | None = None,
) -> list[Cell]:
    """Every cell of the grid, in a fixed order (the order of the final results file).

    A QP controller runs with each solver it can use (qpsolvers' and its own) and each
    settings preset; the others run once, with solver "none". With ``study_starts`` = k,
    only a QP controller's main solver (:func:`main_solver`) runs on every start; its other
    solvers run on the first k starts of each scenario (the solver study).
    """
    from cdfbench.bench.scenario_files import check_controllers, load_scenario
    from cdfbench.solvers.qp import SETTINGS_PRESETS

    controllers = list(controllers or names_where(in_grid=True))  # --controllers: any
    for name in controllers:
        if name not in CONTROLLERS:
            raise UnknownName("controller", name, CONTROLLERS)
    solvers = installed_solvers(solvers)
    for preset in settings:
        if preset not in SETTINGS_PRESETS:
            raise UnknownName("settings preset", preset, SETTINGS_PRESETS)
    sources = []
    for suite in suites:
        for seed in seeds if suite in SEEDED else (0,):
            options = (suite_options or {}).get(suite, {})
            for scenario in suite_scenarios(suite, seed, **options):
                sources.append((suite, seed, scenario))
    for path in scenario_files:
        scenario = load_scenario(path)
        check_controllers(scenario, str(path))  # a bad parameter stops the grid before a run
        sources.append((str(path), 0, scenario))
    for scenario in scenarios:  # Scenario objects built in Python
        sources.append(("custom", 0, scenario))
    cells = []
    for suite, seed, scenario in sources:
        for start in range(len(scenario.initial_states)):
            for name in controllers:
                cls = CONTROLLERS[name]
                params = (controller_params or {}).get(name, {})
                if not cls.uses_qp:
                    cells.append(Cell(suite, scenario, start, name, "none", seed, params=params))
                    continue
                usable = [
                    s
                    for s in solvers
                    if s in qpsolvers.available_solvers or s in getattr(cls, "extra_solvers", ())
                ]
                applicable = [s for s in usable if solver_applies(name, s, scenario)]
                if applicable:  # the main solver first: it leads the report's tables
                    main = main_solver(cls, applicable)
                    study = study_starts is None or start < study_starts
                    usable = [main] + ([s for s in usable if s != main] if study else [])
                for solver in usable:
                    for preset in settings if solver in qpsolvers.available_solvers else ["exact"]:
                        cells.append(
                            Cell(suite, scenario, start, name, solver, seed, preset, params)
                        )
    if not cells:  # before any file is written: an empty grid would leave a header-only file
        raise CdfbenchError(f"the grid has no run: {_why_empty(sources, controllers, solvers)}")
    return cells


def _why_empty(sources, controllers, solvers) -> str:
    if not any(len(scenario.initial_states) for _, _, scenario in sources):
        return "its suites and scenario files give no start"
    for name in controllers:
        cls = CONTROLLERS[name]
        own = tuple(getattr(cls, "extra_solvers", ()))
        takes = [s for s in solvers if s in qpsolvers.available_solvers or s in own]
        if cls.uses_qp and not takes:
            offered = [*sorted(qpsolvers.available_solvers), *own]
            return (f"{name} takes none of the solvers asked ({', '.join(solvers) or 'none'}); "
                    f"it takes {', '.join(offered)}")  # fmt: skip
    return "no controller asked takes a solver asked"


def _versions(solver: str) -> dict:
    def version(package):
        try:
            return metadata.version(package)
        except metadata.PackageNotFoundError:
            return ""

    from cdfbench._version import __version__

    return {
        "cdfbench_version": __version__,
        "qpsolvers_version": version("qpsolvers"),
        "solver_version": version(SOLVER_PACKAGES.get(solver, solver)) if solver != "none" else "",
        "python": platform.python_version(),
    }


def _row_head(cell: Cell) -> dict:
    """What every row of ``cell`` says before its run: which run it is, and the software."""
    scenario = cell.scenario
    return {
        "run_id": cell.run_id,
        "suite": cell.suite,
        "scenario": scenario.name,
        "scenario_hash": scenario.fingerprint(),
        "system": scenario.system.name,
        "controller": cell.controller,
        "solver": cell.solver,
        "settings": cell.settings,
        "seed": cell.seed,
        "start_index": cell.start_index,
        "initial_state": json.dumps(scenario.initial_states[cell.start_index].tolist()),
        "body_radius": scenario.body_radius,
        **_versions(cell.solver),
    }


def run_cell(cell: Cell, traces_dir: str | None = None) -> tuple[dict, np.ndarray | None]:
    """Run one cell; every failure becomes a row (status "error"), never an exception.

    Returns:
        (row, path): the result row and the run's path (subsampled), or None.
    """
    scenario = cell.scenario
    row = _row_head(cell)
    reason = why_not_applicable(cell.controller, scenario, cell.solver)
    if reason:
        row.update(status="not_applicable", success=False, collided=False, error_msg=reason)
        return row, None
    try:
        from cdfbench.solvers.qp import preset_settings

        solver = None if cell.solver == "none" else cell.solver
        params = dict(cell.params)
        if solver is not None and cell.settings not in ("default", "exact"):
            params["solver_settings"] = preset_settings(cell.settings, solver)
        controller = make_controller(cell.controller, scenario, solver=solver, **params)
        row["params"] = json.dumps(controller.params(), sort_keys=True, default=repr)
        traj = rollout(
            scenario,
            controller,
            scenario.initial_states[cell.start_index],
            start_index=cell.start_index,
        )
        # after the reset: the parameters that depend on the scenario are resolved
        row["params"] = json.dumps(controller.params(), sort_keys=True, default=repr)
        row["handover_radius"] = handover_of(controller)
    except Exception as exc:  # a broken cell is a result; the grid goes on
        row.update(
            status="error",
            success=False,
            collided=False,
            error_type=type(exc).__name__,
            error_msg=f"{exc}".strip() or traceback.format_exc(limit=1),
        )
        return row, None
    row.update(trajectory_metrics(traj, scenario))
    row["failure_cause"] = run_cause(traj, scenario, controller)
    if traj.status == "error":
        row["error_type"] = traj.message.split(":", 1)[0]
    if traces_dir is not None:
        write_trace(Path(traces_dir) / f"{cell.run_id}.npz", traj)
    dims = list(scenario.system.position_dims)
    stride = max(1, int(np.ceil(len(traj.x) / PATH_POINTS)))
    path = np.vstack([traj.x[::stride], traj.x[-1:]])[:, dims[:2]].astype(np.float32)
    return row, path


def crash_row(cell: Cell, reason: str) -> dict:
    """The error row of a cell whose run killed its worker process (a native crash, the
    kernel's OOM killer): the grid goes on, and a resume runs it again (H19)."""
    return {**_row_head(cell), "status": "error", "success": False, "collided": False,
            "error_type": "WorkerDied", "error_msg": f"the run ended when {reason}"}  # fmt: skip


def run_cause(traj, scenario, controller) -> str:
    """The failure cause of one run (:mod:`cdfbench.sim.causes`); "" if it reached or
    errored. The car's planar controller (its density, its P) is the heading law's inner."""
    import pandas as pd

    from cdfbench.sim.causes import failure_causes
    from cdfbench.sim.metrics import TAIL_TIME, tail_stats

    if traj.status in ("reached", "error"):
        return ""
    final = traj.x[-1][list(scenario.system.position_dims)]
    row = {"status": traj.status, "final_x1": final[0], "final_x2": final[1],
           **tail_stats(traj, scenario, TAIL_TIME)}  # fmt: skip
    planar = getattr(controller, "inner", controller)
    steps = max(1, round(TAIL_TIME / scenario.dt))
    return failure_causes(scenario, pd.DataFrame([row]), planar, steps)[0]


def _set_aside_mixed_rows(results: ResultsFile, cells, rerun: bool) -> None:
    """Rows the report would pool with this grid's but that are not the same runs: a
    scenario of the grid whose content changed since, or another cdfbench version. Refused
    before any run, or with ``rerun`` moved to ``results.csv.stale`` (never deleted)."""
    from cdfbench._version import __version__

    frame = results.read()
    if not len(frame):
        return
    current = {(c.suite, c.scenario.name): c.scenario.fingerprint() for c in cells}
    key = list(zip(frame["suite"].astype(str), frame["scenario"].astype(str)))
    known = [k in current for k in key]
    changed = [k in current and current[k] != h for k, h in zip(key, frame["scenario_hash"])]
    other_version = frame["cdfbench_version"].astype(str) != __version__
    mixed = np.array(changed) | (np.array(known) & other_version.to_numpy())
    if not mixed.any():
        return
    names = sorted({k[1] for k, m in zip(key, mixed) if m})
    what = (
        f"{int(mixed.sum())} rows of {', '.join(names[:5])}{' ...' if len(names) > 5 else ''} "
        "from a changed scenario or another cdfbench version"
    )
    if not rerun:
        raise ResultsError(
            f"{results.path} holds {what}; they would be pooled with this grid's runs. "
            f"--rerun sets them aside in {results.path.name}.stale, or give another --out"
        )
    stale = results.path.with_name(results.path.name + ".stale")
    header = not stale.exists()
    frame[mixed].to_csv(stale, mode="a", header=header, index=False)
    results.rewrite(frame[~mixed])


def handover_of(controller) -> float:
    """The radius within which ``controller`` (or the planar controller the heading law
    wraps) applies the LQR; NaN for a controller without a hand-over."""
    inner = getattr(controller, "inner", controller)
    for name in ("eta", "goal_radius"):
        value = getattr(inner, name, None)
        if isinstance(value, int | float):
            return float(value)
    return math.nan


def write_path(path: Path, points: np.ndarray) -> None:
    """``points`` to ``path`` atomically; a failed write (a full disk) leaves no partial
    file and says which file it was."""
    tmp = path.with_name(f"{path.stem}.{os.getpid()}.tmp.npy")
    try:
        np.save(tmp, points)
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise CdfbenchError(f"cannot write {path}: {exc.strerror or exc}; the runs written "
                            "so far are kept, and the same command resumes") from None  # fmt: skip


def write_trace(path: Path, traj) -> None:
    """Per-step time, state, control and step record of one run (NPZ; docs/results.md)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    infos = traj.infos
    np.savez_compressed(
        path,
        t=traj.t,
        x=traj.x,
        u=traj.u,
        qp_status=np.array([i.qp_status.value for i in infos], dtype="U12"),
        mode=np.array([i.mode for i in infos], dtype="U12"),
        build_time=np.array([i.build_time for i in infos]),
        solve_time=np.array([i.solve_time for i in infos]),
        relaxation=np.array([i.relaxation for i in infos]),
        fallback_used=np.array([i.fallback_used for i in infos]),
        violation=np.array([i.violation for i in infos]),
        status=np.array(traj.status),
    )


class _Progress:
    def __init__(self, total: int, enabled: bool):
        self.bar = None
        if enabled and total:
            from tqdm import tqdm

            self.bar = tqdm(total=total, unit="run", dynamic_ncols=True, file=sys.stderr)

    def update(self, status: str):
        if self.bar is not None:
            self.bar.set_postfix_str(status, refresh=False)
            self.bar.update(1)

    def close(self):
        if self.bar is not None:
            self.bar.close()


def run_grid(
    cells: Sequence[Cell],
    out_dir="results",
    *,
    jobs: int = 1,
    rerun: bool = False,
    traces: bool = False,
    progress: bool = True,
    executor: str = "processes",
    scheduler: str | None = None,
    log: Callable[[str], None] | None = None,
) -> Path:
    """Run every cell not already in ``out_dir/results.csv`` and return the CSV's path.

    Each row is appended (and fsynced) as its run finishes, so an interrupted grid loses
    at most the runs in flight; running again resumes. At the end the file is rewritten
    in grid order, atomically, so a resumed grid gives the same file as an uninterrupted one.

    Args:
        executor: "serial", "processes" (``jobs`` local processes) or "dask" (a local
            cluster of ``jobs`` workers, or the scheduler at ``scheduler``).
    """
    out = Path(out_dir)
    results = ResultsFile(out / "results.csv")
    created = not results.path.exists()  # removed again if no run gets written
    results.start(replace_stale=rerun)
    _set_aside_mixed_rows(results, cells, rerun)
    paths_dir = out / "paths"
    paths_dir.mkdir(parents=True, exist_ok=True)
    traces_dir = str(out / "traces") if traces else None
    done, errored = (set(), set()) if rerun else results.resume_ids()
    todo = [c for c in cells if c.run_id not in done]
    reused = len(cells) - len(todo)
    retried = len({c.run_id for c in todo} & errored)
    if log is not None:
        if retried:
            log(f"running again {retried} runs that ended in error in {results.path}")
        if reused:
            log(
                f"reused {reused} of {len(cells)} runs from {results.path} (same scenario "
                "content, parameters and cdfbench version); --rerun runs them again"
            )
            was = provenance.recorded(results.path)
            changed = provenance.differences(was, provenance.running_versions())
            if changed:
                log(f"warning: the {reused} reused runs were written by other software "
                    f"({'; '.join(changed) if was else 'its versions not recorded'}); "
                    "--rerun runs them again with this one")  # fmt: skip
        if traces and reused:
            log(f"no traces for the {reused} reused runs: --rerun --traces writes them")
    bar = _Progress(len(todo), progress)
    written: set[str] = set()
    try:
        runs = execute(run_cell, todo, traces_dir, executor, jobs, scheduler, crash_row)
        for run_id, row, path in runs:
            if run_id in written:  # a retried cell whose first run also came back
                continue
            written.add(run_id)
            if path is not None:  # before its row: a row never lacks its path
                write_path(paths_dir / f"{run_id}.npy", path)
            results.append(row)
            bar.update(f"{row['scenario']} {row['controller']} {row['solver']}: {row['status']}")
    except BaseException:  # e.g. an unreachable scheduler: no header-only file left behind
        if created and not written:
            results.path.unlink(missing_ok=True)
            if paths_dir.is_dir() and not any(paths_dir.iterdir()):
                paths_dir.rmdir()
        raise
    finally:
        bar.close()
    frame = results.read()
    order = {c.run_id: i for i, c in enumerate(cells)}
    frame["_order"] = frame["run_id"].map(order)
    frame = frame.sort_values("_order", na_position="last", kind="stable").drop(columns="_order")
    results.rewrite(frame)
    provenance.record(results.path)
    return results.path
