"""The default benchmark, as ``python -m cdfbench run`` runs it: the grid, the solver-accuracy
table, the comparison study, the basin maps and the report, each phase timed."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import NamedTuple

from cdfbench.bench import provenance
from cdfbench.exceptions import CdfbenchError
from cdfbench.studies.piece_runner import Workers

DEFAULT_SUITES = ("duffing", "dubins", "random_obstacles")
QUICK_SUITES = ("dubins", "random_obstacles")
QUICK_OPTIONS = {"random_obstacles": {"n_fields": 1, "n_starts": 1}}
QUICK_SOLVERS = ("piqp", "cdf_exact")
# the quick run's grid and studies: the two methods the benchmark compares, the studies on
# two systems. On a fresh clone numba compiles each batched law's loop (decision P12) and
# the grid's one-at-a-time laws: with every controller, --quick took 203 s there (H20)
QUICK_STUDY = {"systems": ("single_integrator", "duffing"), "controllers": ("qp_cdf", "clf_cbf_qp")}


def default_basin_points() -> dict[str, int]:
    """Grid points per axis of each controller's default basin maps (its
    ``spec.basin_points``; 30 for every built-in, all of them batched)."""
    from cdfbench.controllers.registry import CONTROLLERS, spec_of

    return {name: spec_of(name).basin_points for name in CONTROLLERS}


def default_basin_controllers(study_system: str) -> list[str]:
    """The controllers of a default basin map: the study's default controllers where the
    default study runs them (decision M6: since P2 and P7 every one where it applies)."""
    from cdfbench.studies.study import default_controllers, default_only_on

    only_on = default_only_on()
    return [c for c in default_controllers() if study_system in only_on.get(c, (study_system,))]


def _stderr(message: str) -> None:
    print(f"cdfbench: {message}", file=sys.stderr)


def grid_solvers(solvers, *, quick: bool = False, qpsolvers_only: bool = False):
    """The solvers of the grid: those asked for, else the defaults (``None``: every installed
    one of piqp, osqp, clarabel and the controllers' own); ``qpsolvers_only`` drops the
    controllers' own exact solvers, so every QP goes through qpsolvers."""
    import qpsolvers

    from cdfbench.bench.grid import DEFAULT_SOLVERS, own_solvers

    chosen = list(solvers) if solvers else (list(QUICK_SOLVERS) if quick else None)
    if not qpsolvers_only:
        return chosen
    own = own_solvers()
    if solvers and set(solvers) & set(own):
        raise CdfbenchError(f"--qpsolvers-only excludes the solvers {own}")
    base = chosen or DEFAULT_SOLVERS
    return [s for s in base if s not in own and s in qpsolvers.available_solvers]


def write_default_basins(
    reports_dir,
    jobs: int | Workers,
    fast: bool = True,
    log=_stderr,
    formats=("png",),
    dpi: int = 150,
) -> Path:
    """The default report's basin maps, 30 x 30, of the study's
    controllers where the study runs them (M6): the Duffing scene, random field 0, field 0
    for the car facing the goal and at random headings, and field 0 for the double
    integrator (starts at rest)."""
    from cdfbench.bench.suites import suite_scenarios
    from cdfbench.bench.suites.random_obstacles import random_scenarios
    from cdfbench.studies.basins import merge_sections, write_basins

    duffing = suite_scenarios("duffing")[0]
    fields = suite_scenarios("random_obstacles", 0)
    field = next(s for s in fields if s.system.name == "single_integrator")
    car = next(s for s in fields if s.system.name == "dubins")
    double = random_scenarios(0, n_fields=1, systems=("double_integrator",))[0]
    sections = []
    scenes = (
        (duffing, "goal", "duffing"),
        (field, "goal", "single_integrator"),
        (car, "goal", "dubins"),
        (car, "random", "dubins_random_heading"),
        (double, "goal", "double_integrator"),
    )
    for scenario, headings, study_system in scenes:
        log(
            f"basin maps of {scenario.name}"
            + (" at random headings" if headings == "random" else "")
        )
        sections.append(
            write_basins(
                scenario,
                reports_dir,
                resolution=10,
                controllers=default_basin_controllers(study_system),
                jobs=jobs,
                resolutions=default_basin_points(),
                fast=fast,
                headings=headings,
                formats=formats,
                dpi=dpi,
                replace=True,  # the default run's maps are the report's own
            )
        )
    path = Path(reports_dir) / "basins.md"
    merge_sections(path, sections)
    return path


class BenchmarkOutput(NamedTuple):
    """What the default run wrote: the grid's results, its report, the studies' run tables
    (the command's exit status counts the error rows of both)."""

    results: Path
    report: Path
    study_runs: list[Path]


def run_benchmark(
    out: str | Path | None = None,
    *,
    suites: Sequence[str] | None = None,
    scenario_files: Sequence[str] = (),
    controllers: Sequence[str] | None = None,
    solvers: Sequence[str] | None = None,
    seeds: Sequence[int] = (0,),
    fields: int | None = None,
    starts: int | None = None,
    settings: Sequence[str] = ("default",),
    study_starts: int | None = 1,
    jobs: int = 1,
    executor: str = "processes",
    scheduler: str | None = None,
    rerun: bool = False,
    traces: bool = False,
    progress: bool = True,
    quick: bool = False,
    qpsolvers_only: bool = False,
    accuracy: bool = True,
    basins: bool = True,
    study: bool = True,
    formats: Sequence[str] = ("png",),
    dpi: int = 150,
    log: Callable[[str], None] = _stderr,
) -> BenchmarkOutput:
    """Run the benchmark into ``out/results`` and ``out/reports`` (``results/`` and
    ``reports/`` without ``out``) and return the results CSV's and the report's paths and
    the studies' run tables.

    With no suite and no scenario file, every suite runs and the report gets the comparison
    study and the basin maps (``quick``: a small grid and study, no maps). Finished runs stay
    in the results file if the run is interrupted, and the same call resumes. The grid runs
    on ``executor``; the studies, the maps and the frames share one pool of the same kind
    (``jobs`` workers, or the Dask ``scheduler``'s).
    """
    from cdfbench.bench.grid import build_grid, run_grid
    from cdfbench.report.markdown import write_report

    results_dir = Path(out) / "results" if out else Path("results")
    reports_dir = Path(out) / "reports" if out else Path("reports")
    default_grid = not suites and not scenario_files
    if not suites:
        suites = () if scenario_files else (QUICK_SUITES if quick else DEFAULT_SUITES)
    if quick and controllers is None:  # the quick run's controllers throughout (H20)
        controllers = QUICK_STUDY["controllers"]
    cells = build_grid(
        suites=suites,
        controllers=controllers,
        solvers=grid_solvers(solvers, quick=quick, qpsolvers_only=qpsolvers_only),
        seeds=seeds,
        scenario_files=scenario_files,
        suite_options=_suite_options(quick, fields, starts),
        settings=settings,
        study_starts=study_starts,
    )
    log(f"{len(cells)} runs in the grid; results in {results_dir}/results.csv")
    if study and default_grid:  # compile the other kernels (quick: its loops) beside the grid
        from cdfbench.studies.warm_cache import start_quick_warmers, start_warming

        start_quick_warmers(QUICK_STUDY["controllers"]) if quick else start_warming()
    workers = Workers(jobs, executor, scheduler)  # a scheduler implies dask (Workers.of)
    phase = _Phases(log)
    csv_path = run_grid(
        cells,
        results_dir,
        jobs=1 if quick and study and default_grid else jobs,  # the warmers have the cores
        rerun=rerun,
        traces=traces,
        progress=progress,
        executor="dask" if scheduler else executor,
        scheduler=scheduler,
        log=log,
    )
    phase("grid")
    if accuracy:
        from cdfbench.report.accuracy_table import write_accuracy_section
        from cdfbench.studies.accuracy import measure_accuracy

        table = measure_accuracy(states_per_scenario=20 if quick else 100)
        table.to_csv(results_dir / "accuracy.csv", index=False)
        provenance.record(results_dir / "accuracy.csv")
        write_accuracy_section(results_dir / "accuracy.csv", reports_dir)
        phase("accuracy table")
    study_runs: list[Path] = []
    if study and default_grid and qpsolvers_only:
        log("no comparison study: it runs through the batched paths, which --qpsolvers-only "
            "turns off (`python -m cdfbench study` runs it)")  # fmt: skip
    elif study and default_grid:
        # what every study phase takes alike
        shared = dict(
            jobs=workers, rerun=rerun, progress=progress, formats=formats, dpi=dpi, log=log
        )
        study_runs = _studies(out, reports_dir, quick, shared, phase)
    if basins and default_grid and not quick:
        _maps(results_dir, reports_dir, workers, qpsolvers_only, (formats, dpi), log, phase)
    report = write_report(csv_path, reports_dir, formats=formats, dpi=dpi)
    phase("report")
    return BenchmarkOutput(csv_path, report, study_runs)


def _suite_options(quick: bool, fields: int | None, starts: int | None) -> dict:
    """Each suite's options: the quick run's, and ``fields`` and ``starts`` on every seeded
    suite (they all take n_fields and n_starts)."""
    options = dict(QUICK_OPTIONS) if quick else {}
    if fields or starts:
        from cdfbench.bench.suites import SEEDED

        for suite in SEEDED:
            sized = dict(options.get(suite, {}))
            sized.update({k: v for k, v in (("n_fields", fields), ("n_starts", starts)) if v})
            options[suite] = sized
    return options


class _Phases:
    """Logs each phase of the run with the time since the last one."""

    def __init__(self, log: Callable[[str], None]):
        self.log, self.clock = log, time.perf_counter()

    def __call__(self, name: str) -> None:
        now = time.perf_counter()
        self.log(f"{name} done in {now - self.clock:.1f} s")
        self.clock = now


def _studies(out, reports_dir: Path, quick: bool, shared: dict, phase: _Phases) -> list[Path]:
    """The comparison study, robustness, the scene classes and the n-D scaling; their run
    tables."""
    from cdfbench.studies import scaling_study, scene_study
    from cdfbench.studies.robustness import DEFAULT_SWEEPS, QUICK_SWEEPS, run_sweeps
    from cdfbench.studies.study import DEFAULT_SIZE, QUICK_SIZE, run_study

    scope = QUICK_STUDY if quick else {}
    only = {"controllers": QUICK_STUDY["controllers"]} if quick else {}  # the other studies'
    run_study(
        out,
        size=QUICK_SIZE if quick else DEFAULT_SIZE,
        replace_existing=not quick,  # the default run is the study results/ holds
        **scope,
        **shared,
    )
    phase("comparison study")
    runs = [Path(out or ".") / "results" / "study" / "runs.csv"]
    robustness = run_sweeps(
        out,
        QUICK_SWEEPS if quick else DEFAULT_SWEEPS,
        reports_dir / "robustness.md",
        fields=4 if quick else None,
        starts=5 if quick else None,
        **only,
        **shared,
    )
    phase("robustness")
    scenes = scene_study.write_scene_study(
        out,
        reports_dir,
        fields=scene_study.QUICK_FIELDS if quick else scene_study.RUN_FIELDS,
        starts=scene_study.QUICK_STARTS if quick else scene_study.RUN_STARTS,
        sweeps=not quick,
        **only,
        **shared,
    )
    phase("scene classes")
    scaling = scaling_study.write_scaling_study(
        out,
        reports_dir,
        fields=scaling_study.QUICK_FIELDS if quick else scaling_study.RUN_FIELDS,
        starts=scaling_study.QUICK_STARTS if quick else scaling_study.RUN_STARTS,
        timing_samples=(
            scaling_study.QUICK_TIMING_SAMPLES if quick else scaling_study.TIMING_SAMPLES
        ),
        **only,
        **shared,
    )
    phase("n-D scaling")
    return runs + robustness.runs + scenes.runs + scaling.runs


def _maps(results_dir: Path, reports_dir: Path, workers, qpsolvers_only: bool, figures,
          log, phase: _Phases) -> None:  # fmt: skip
    """The default basin maps, the diagnosis and the frame study (``figures``: formats,
    dpi)."""
    from cdfbench.bench.suites import suite_scenarios
    from cdfbench.studies.diagnose import write_diagnosis
    from cdfbench.studies.frames import write_frames

    formats, dpi = figures
    write_default_basins(
        reports_dir, workers, fast=not qpsolvers_only, log=log, formats=formats, dpi=dpi
    )
    phase("basin maps")
    scenes = suite_scenarios("duffing") + suite_scenarios("random_obstacles", 0)[:1]
    write_diagnosis(scenes, reports_dir, formats=formats, dpi=dpi, log=log)
    phase("diagnosis")
    write_frames(results_dir, reports_dir, jobs=workers)
    phase("frame study")
