"""cdfbench command line: run | study | report | list | check-scenario | paper | basins |
diagnose | frames | sweep | compare | reproduce | perf."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from cdfbench.threads import one_blas_thread

one_blas_thread()  # before anything loads numpy (decision F11)

from cdfbench.exceptions import CdfbenchError  # noqa: E402


def _csv(text: str) -> list[str]:
    return [part.strip() for part in text.split(",") if part.strip()]


def _names(text: str) -> str:
    """An argparse type for a comma-separated list of names: refuses an empty one (which
    would otherwise fall back to every name silently)."""
    if not _csv(text):
        raise argparse.ArgumentTypeError(
            f"expected one or more comma-separated names, got {text!r}"
        )
    return text


def _dims(text: str) -> str:
    """An argparse type for the scaling family's dimensions: integers in 2..10, no repeats."""
    parts = _csv(text)
    if not parts or not all(p.isdigit() and 2 <= int(p) <= 10 for p in parts):
        raise argparse.ArgumentTypeError(
            f"expected dimensions in 2..10, e.g. 2,3,5,10, got {text!r}"
        )
    if len(set(map(int, parts))) < len(parts):
        raise argparse.ArgumentTypeError(f"a dimension is repeated in {text!r}")
    return text


def _seeds(text: str) -> list[int]:
    """'3' -> [3]; '0:4' -> [0, 1, 2, 3]; '1,5' -> [1, 5]."""
    try:
        if ":" in text:
            lo, hi = text.split(":")
            seeds = list(range(int(lo), int(hi)))
        else:
            seeds = [int(v) for v in _csv(text)]
    except ValueError:
        seeds = []
    if not seeds or min(seeds) < 0:
        message = f"seeds must look like 3, 0:10 (start < stop) or 1,5, all >= 0; got {text!r}"
        raise argparse.ArgumentTypeError(message)
    return seeds


def _formats(text: str) -> list[str]:
    """'png,svg' -> ['png', 'svg']: figure formats matplotlib writes here."""
    from cdfbench.report.plots import FORMATS

    chosen = _csv(text)
    bad = [f for f in chosen if f not in FORMATS]
    if not chosen or bad:
        raise argparse.ArgumentTypeError(
            f"figure formats are a comma-separated choice of {', '.join(FORMATS)}; got {text!r}"
        )
    return list(dict.fromkeys(chosen))


def _dpi(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if not 30 <= value <= 1200:
        raise argparse.ArgumentTypeError(f"expected a whole number from 30 to 1200, got {text!r}")
    return value


def _study_starts(text: str) -> int | None:
    if text == "all":
        return None
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a count >= 1 or 'all', got {text!r}")
    return value


QUICK_OUT = "quick"  # run --quick's default --out: never the committed results/, reports/


def cmd_run(args) -> int:
    from cdfbench.studies.benchmark import run_benchmark

    if args.quick and args.out is None:
        args.out = QUICK_OUT
        print(f"cdfbench: --quick writes to {QUICK_OUT}/ (results/ and reports/ stay as they are)",
              file=sys.stderr)  # fmt: skip
    try:
        csv_path, report = run_benchmark(
            args.out,
            suites=[s for name in args.suite or () for s in _csv(name)],
            scenario_files=args.scenario or (),
            controllers=_csv(args.controllers) if args.controllers else None,
            solvers=_csv(args.solvers) if args.solvers else None,
            seeds=args.seeds,
            fields=args.fields,
            starts=args.starts,
            settings=_csv(args.settings),
            study_starts=args.study_starts,
            jobs=args.jobs,
            executor=args.executor,
            scheduler=args.scheduler,
            rerun=args.rerun,
            traces=args.traces,
            progress=not args.no_progress,
            quick=args.quick,
            qpsolvers_only=args.qpsolvers_only,
            accuracy=not args.no_accuracy,
            basins=not args.no_basins,
            study=not args.no_study,
            formats=args.format,
            dpi=args.dpi,
        )
    except KeyboardInterrupt:
        results = Path(args.out or ".") / "results" / "results.csv"
        print(
            f"\ncdfbench: interrupted; finished runs are kept in {results} "
            "and the same command resumes",
            file=sys.stderr,
        )
        return 130
    print(f"cdfbench: wrote {csv_path} and {report}", file=sys.stderr)
    from cdfbench.bench.results import read_results

    errored = int((read_results(csv_path)["status"] == "error").sum())
    if errored and not args.allow_errors:
        print(
            f"cdfbench: {errored} runs ended in error (the report lists them; "
            "--allow-errors accepts them with exit status 0)",
            file=sys.stderr,
        )
        return 1
    return 0


def cmd_study(args) -> int:
    from dataclasses import replace

    from cdfbench.studies.study import DEFAULT_SIZE, QUICK_SIZE, SYSTEMS, run_study

    size = QUICK_SIZE if args.quick else DEFAULT_SIZE
    changes = {
        k: getattr(args, k)
        for k in ("fields", "starts", "train_fields", "train_starts", "budget")
        if getattr(args, k) is not None
    }
    systems = _csv(args.systems) if args.systems else list(SYSTEMS)
    unknown = [s for s in systems if s not in SYSTEMS]
    if unknown:
        from cdfbench.exceptions import did_you_mean

        raise CdfbenchError(
            f"the study has no system '{unknown[0]}'{did_you_mean(unknown[0], SYSTEMS)}; "
            f"its systems: {', '.join(SYSTEMS)}"
        )
    kwargs = {}
    if args.controllers:
        kwargs["controllers"] = _csv(args.controllers)
    try:
        path = run_study(
            args.out,
            systems=systems,
            size=replace(size, **changes),
            eval_seed=args.eval_seed,
            train_seed=args.train_seed,
            tune=not args.no_tune,
            jobs=args.jobs,
            rerun=args.rerun,
            replace_existing=args.replace,
            progress=not args.no_progress,
            formats=args.format,
            dpi=args.dpi,
            **kwargs,
        )
    except KeyboardInterrupt:
        print("\ncdfbench: interrupted; finished pieces are kept and the same command "
              "resumes", file=sys.stderr)  # fmt: skip
        return 130
    print(f"cdfbench: wrote {path}", file=sys.stderr)
    return 0


def cmd_robustness(args) -> int:
    from cdfbench.studies.robustness import DEFAULT_SWEEPS, run_sweeps
    from cdfbench.studies.sweep import parse_param

    params = dict(parse_param(p) for p in args.param) if args.param else DEFAULT_SWEEPS[0]
    if args.param and len(params) != len(args.param):
        raise CdfbenchError("--param names a parameter twice")
    stem = f"{args.suite}__{'__'.join(params)}"
    report = Path(args.out or ".") / "reports" / "robustness" / f"{stem}.md"
    try:
        path = run_sweeps(
            args.out,
            [params],
            report,
            suite=args.suite,
            controllers=_csv(args.controllers),
            seed=args.seed,
            fields=args.fields,
            starts=args.starts,
            noise_seed=args.noise_seed,
            tuned=False if args.defaults else (args.tuned or True),
            jobs=args.jobs,
            rerun=args.rerun,
            progress=not args.no_progress,
            formats=args.format,
            dpi=args.dpi,
        )
    except KeyboardInterrupt:
        print("\ncdfbench: interrupted; finished pieces are kept and the same command "
              "resumes", file=sys.stderr)  # fmt: skip
        return 130
    print(path.read_text())
    print(f"cdfbench: wrote {path}", file=sys.stderr)
    return 0


def _resumable(write, args, **options) -> int:
    """Run a study section writer with the shared options of :func:`_tuned_run_options`;
    an interrupt keeps the finished pieces (exit 130)."""
    try:
        path = write(
            args.out,
            Path(args.out or ".") / "reports",
            tuned=False if args.defaults else (args.tuned or True),
            jobs=args.jobs,
            rerun=args.rerun,
            progress=not args.no_progress,
            formats=args.format,
            dpi=args.dpi,
            **options,
        )
    except KeyboardInterrupt:
        print("\ncdfbench: interrupted; finished pieces are kept and the same command "
              "resumes", file=sys.stderr)  # fmt: skip
        return 130
    print(f"cdfbench: wrote {path}", file=sys.stderr)
    return 0


def cmd_scene_classes(args) -> int:
    from cdfbench.studies.scene_study import write_scene_study

    return _resumable(write_scene_study, args, classes=_csv(args.classes),
                      controllers=_csv(args.controllers), fields=args.fields,
                      starts=args.starts, seed=args.seed, sweeps=not args.no_sweeps)  # fmt: skip


def cmd_scaling(args) -> int:
    from cdfbench.studies.scaling_study import write_scaling_study

    dims = [int(n) for n in _csv(args.dims)]
    return _resumable(write_scaling_study, args, dims=dims, controllers=_csv(args.controllers),
                      fields=args.fields, starts=args.starts, seed=args.seed)  # fmt: skip


def cmd_report(args) -> int:
    from cdfbench.report.markdown import write_report

    results = Path(args.results)
    if results.is_dir():  # a run's --out or its results/ directory
        found = [p for p in (results / "results.csv", results / "results" / "results.csv")]
        found = [p for p in found if p.is_file()]
        if not found:
            raise CdfbenchError(
                f"{results}: a directory without results.csv or results/results.csv"
            )
        results = found[0]
    if not results.exists():
        raise CdfbenchError(f"{results}: no such results file; run `python -m cdfbench run` first")
    out = args.out or results.parent.parent / "reports"
    print(write_report(results, out, formats=args.format, dpi=args.dpi))
    if args.latex is not None:
        from cdfbench.report.latex import write_latex

        for path in write_latex(out, args.latex):
            print(path)
    return 0


def cmd_list(args) -> int:
    import qpsolvers

    from cdfbench.bench.suites import SUITES
    from cdfbench.controllers import CONTROLLERS
    from cdfbench.model.systems import SYSTEMS

    what = args.what
    if what in (None, "suites"):
        print("suites:      " + ", ".join(SUITES))
    if what is None:
        print(
            "controllers: "
            + ", ".join(f"{n}{' (QP)' if c.uses_qp else ''}" for n, c in CONTROLLERS.items())
        )
    if what == "controllers":  # every parameter with its default: suites and files share them
        from cdfbench.controllers import HeadingLaw
        from cdfbench.controllers.registry import Derived, controller_defaults

        entries = [
            (f"{n}{' (QP: takes a solver)' if c.uses_qp else ''}", controller_defaults(c))
            for n, c in CONTROLLERS.items()
        ]
        entries.append(
            (
                "heading law (the car, for every planar controller; scenario table [heading])",
                controller_defaults(HeadingLaw),
            )  # fmt: skip
        )
        for title, defaults in entries:
            print(title)
            for key, value in defaults.items():
                print(f"  {key}: {value}" if isinstance(value, Derived) else f"  {key} = {value!r}")
        print("override per scenario: [controllers.NAME] in a scenario file (docs/scenarios.md)")
    if what in (None, "systems"):
        print("systems:     " + ", ".join(SYSTEMS))
    if what in (None, "solvers"):
        from cdfbench.bench.grid import own_solvers

        print("solvers:     " + ", ".join(qpsolvers.available_solvers))
        print("own solvers: " + ", ".join(own_solvers()) + " (structure-exploiting, exact)")
    return 0


def cmd_check(args) -> int:
    from cdfbench.bench.scenario_files import check_files

    bad = 0
    for path, problem in check_files(args.files):
        if problem is None:
            print(f"{path}: ok")
        else:
            bad += 1
            print(problem, file=sys.stderr)
    return 2 if bad else 0


def cmd_paper(args) -> int:
    import json

    from cdfbench.studies.paper import reproduce_paper

    summary = reproduce_paper(args.out, args.solver, args.format, args.dpi, car_sample=True)
    print(json.dumps(summary, indent=1))
    return 0


def cmd_diagnose(args) -> int:
    from cdfbench.bench.scenario_files import load_scenario
    from cdfbench.bench.suites import suite_scenarios
    from cdfbench.studies.diagnose import write_diagnosis

    scenarios = [load_scenario(p) for p in args.scenario or ()]
    for suite in args.suite or ([] if scenarios else ["random_obstacles"]):
        scenarios += suite_scenarios(suite, args.seed)
    from cdfbench.studies.diagnose import CERTIFIED

    asked = _csv(args.controllers) if args.controllers else None
    for name in asked or ():
        if name not in CERTIFIED:
            from cdfbench.exceptions import did_you_mean

            raise CdfbenchError(
                f"no certificate for controller '{name}'{did_you_mean(name, CERTIFIED)}; "
                f"diagnose certifies {', '.join(CERTIFIED)}"
            )
    out = write_diagnosis(
        scenarios,
        args.out,
        resolution=args.resolution,
        controllers=asked,
        formats=args.format,
        dpi=args.dpi,
        log=lambda line: print(f"cdfbench: {line}", file=sys.stderr),
    )
    import pandas as pd

    points = pd.read_csv(out / "critical_points.csv")
    print(points.to_string(index=False) if len(points) else "no critical points")
    print(f"cdfbench: wrote {out}", file=sys.stderr)
    return 0


def cmd_basins(args) -> int:
    from cdfbench.studies.basins import basin_scenarios, merge_sections, write_basins

    sections = []
    for scenario in basin_scenarios(args.suite, args.scenario or (), args.seed):
        car = scenario.system.planar_model is not None  # the car, the bicycle: headings
        for headings in ("goal", "random") if args.headings == "both" else (args.headings,):
            if headings == "random" and not car:
                continue
            print(
                f"cdfbench: basin maps of {scenario.name} at {args.resolution} x "
                f"{args.resolution}" + (f" ({headings} headings)" if car else ""),
                file=sys.stderr,
            )
            sections.append(
                write_basins(
                    scenario,
                    args.out,
                    resolution=args.resolution,
                    jobs=args.jobs,
                    controllers=_csv(args.controllers) if args.controllers else None,
                    headings=headings,
                    seed=args.seed,
                    formats=args.format,
                    dpi=args.dpi,
                )
            )
    if not sections:
        raise CdfbenchError(
            "--headings random maps the car only; none of the scenarios asked for is a car"
        )
    merge_sections(Path(args.out) / "basins.md", sections)  # the other maps stay
    print("\n".join(sections))
    return 0


def _nearest_existing(path: Path) -> Path:
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def _writable(base: Path) -> bool:
    """Whether a file can be created in the directory ``base`` (tried, then removed: the
    permission bits say nothing for root or on special file systems)."""
    import tempfile

    try:
        with tempfile.TemporaryFile(dir=base):
            return True
    except OSError:
        return False


def _writable_from(text: str, path: Path) -> str:
    """``text`` if a file can be created where ``path`` (absolute) would go."""
    base = _nearest_existing(path)
    if not base.is_dir() or not _writable(base):
        raise argparse.ArgumentTypeError(f"{text!r}: cannot write in {base}")
    return text


def _in_file(text: str) -> str:
    """``text`` if it names an existing file."""
    if not Path(text).is_file():
        raise argparse.ArgumentTypeError(f"{text!r}: no such file")
    return text


def _out_dir(text: str) -> str:
    """An argparse type for an output directory: a directory, or a path whose nearest
    existing parent is a writable directory (checked before any run starts)."""
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is a file; give a directory")
    return _writable_from(text, path.absolute())


def _out_file(text: str) -> str:
    """An argparse type for an output file: not a directory, in a writable place."""
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is a directory; give a file name")
    return _writable_from(text, path.absolute().parent)


def _whole_number(minimum: int):
    """An argparse type: a whole number >= ``minimum`` (argparse turns the error into
    exit 2)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = minimum - 1
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be a whole number >= {minimum}, got {text!r}")
        return value

    return parse


_seed = _whole_number(0)  # numpy's generators take no other seeds
_positive_int = _whole_number(1)


def cmd_frames(args) -> int:
    from cdfbench.studies.frames import frame_scenarios, write_frames

    scenes = frame_scenarios(args.seed, n_fields=args.fields, n_starts=args.starts)
    print(f"cdfbench: frame study of {len(scenes)} scenes", file=sys.stderr)
    print(write_frames(args.results, args.out, scenes))
    return 0


def cmd_sweep(args) -> int:
    from cdfbench.studies.sweep import parse_param, run_sweep, write_sweep

    params = dict(parse_param(p) for p in args.param)
    options = {}
    if args.suite == "random_obstacles":
        options = {
            "random_obstacles": {
                "n_fields": args.fields,
                "n_starts": args.starts,
                "systems": ("single_integrator",),
            }
        }
    summary, runs = run_sweep(
        args.suite,
        args.controller,
        params,
        solver=args.solver,
        out_dir=args.out,
        suite_options=options,
        jobs=args.jobs,
        progress=not args.no_progress,
        rerun=args.rerun,
    )
    print(write_sweep(summary, list(params), args.out, args.controller, args.suite))
    errored = int(round((summary["error_rate"].fillna(0) * summary["n"]).sum()))
    if errored and not args.allow_errors:
        first = runs.loc[runs["status"] == "error", ["error_type", "error_msg"]].iloc[0]
        print(
            f"cdfbench: {errored} of {int(summary['n'].sum())} sweep runs ended in error "
            f"(the first: {first['error_type']}: {first['error_msg']}); --allow-errors "
            "accepts them with exit status 0",
            file=sys.stderr,
        )
        return 1
    return 0


def cmd_compare(args) -> int:
    from cdfbench.studies.compare import compare_runs

    for run in (args.a, args.b):
        if not (Path(run) / "results" / "results.csv").exists():
            raise CdfbenchError(
                f"{run}: no results/results.csv; give a directory `run --out` wrote"
            )
    from cdfbench.bench import provenance

    for run in (args.a, args.b):
        provenance.warn_if_different(Path(run) / "results" / "results.csv")
    text, differences, paired = compare_runs(args.a, args.b)
    print(text)
    if not paired:
        print("cdfbench: compare: nothing paired (different suites, scenarios, seeds or "
              "controllers), so nothing agrees", file=sys.stderr)  # fmt: skip
        return 1
    return 1 if differences else 0  # like diff: 1 when the outcomes differ


def cmd_reproduce(args) -> int:
    import tempfile

    from cdfbench.studies.benchmark import run_benchmark
    from cdfbench.studies.compare import compare_runs

    reference = Path(args.against)
    if not (reference / "results" / "results.csv").is_file():
        raise CdfbenchError(
            f"{reference}: no results/results.csv to reproduce (give the repository's root, "
            "or a directory `run --out` wrote)"
        )
    if args.out:
        out = Path(args.out)
        from cdfbench.bench.lock import LOCK_NAME

        if out.exists() and any(p.name != LOCK_NAME for p in out.iterdir()):
            raise CdfbenchError(f"{out}: not empty; a reproduction starts from nothing")
    else:
        out = Path(tempfile.mkdtemp(prefix="cdfbench-reproduce-"))
    from cdfbench.bench import provenance

    provenance.warn_if_different(reference / "results" / "results.csv")
    for part in sorted((reference / "results").glob("*/runs.csv")):
        provenance.warn_if_different(part)
    print(f"cdfbench: reproducing {reference} in {out}", file=sys.stderr)
    run_benchmark(out, jobs=args.jobs, progress=not args.no_progress, quick=args.quick)
    text, differences, paired = compare_runs(reference, out)
    print(text)
    if not paired:
        print("cdfbench: reproduce: the fresh run paired with none of the reference's cells",
              file=sys.stderr)  # fmt: skip
        return 1
    return 1 if differences else 0


def cmd_perf(args) -> int:
    from cdfbench.studies.perf import perf_report

    text = perf_report()
    print(text)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text + "\n")
    return 0


def _figure_options(parser) -> None:
    parser.add_argument(
        "--format", type=_formats, default=["png"], help="figure formats, e.g. png,svg"
    )
    parser.add_argument("--dpi", type=_dpi, default=150, help="resolution of raster figures")


def _tuned_run_options(parser) -> None:
    """The options robustness and scene-classes share, in their order: where the
    parameters come from, jobs, rerun, out, progress and figures."""
    which = parser.add_mutually_exclusive_group()
    which.add_argument(
        "--tuned",
        type=_in_file,
        help="tuned parameters (a tuned.toml); None: results/tuned.toml if the study wrote it",
    )
    which.add_argument("--defaults", action="store_true", help="every controller's defaults")
    parser.add_argument("--jobs", type=_positive_int, default=os.cpu_count() or 1)
    parser.add_argument("--rerun", action="store_true", help="run every piece again")
    parser.add_argument("--out", type=_out_dir, help="write DIR/results and DIR/reports instead")
    parser.add_argument("--no-progress", action="store_true")
    _figure_options(parser)


def make_parser() -> argparse.ArgumentParser:
    from cdfbench._version import __version__
    from cdfbench.bench.suites import SUITES

    SUITE_NAMES = list(SUITES)  # noqa: N806 (read by the help texts below)

    parser = argparse.ArgumentParser(
        prog="cdfbench", description=__doc__, formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    parser.add_argument("--version", action="version", version=f"cdfbench {__version__}")
    plugin_help = "import MODULE first (its register_controller calls add controllers); repeatable"
    parser.add_argument("--plugin", action="append", metavar="MODULE", help=plugin_help)
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run a grid and write results/ and reports/")
    run.add_argument(
        "--suite",
        action="append",
        help=f"suite(s): {', '.join(SUITE_NAMES)} (default: duffing, dubins, random_obstacles)",
    )
    run.add_argument("--scenario", action="append", metavar="FILE", help="a scenario file")
    run.add_argument(
        "--plugin", dest="sub_plugin", action="append", metavar="MODULE", help=plugin_help
    )
    run.add_argument("--controllers", type=_names, help="comma-separated (default: all registered)")
    run.add_argument(
        "--solvers",
        type=_names,
        help="comma-separated (default: the installed of piqp, osqp, clarabel, and the "
        "controllers' own cdf_exact, cbf_exact)",
    )
    run.add_argument(
        "--settings",
        default="default",
        help="solver settings presets: default, high_accuracy (comma-separated)",
    )
    run.add_argument("--seeds", type=_seeds, default=[0], help="3, 0:10 or 1,5 (default 0)")
    run.add_argument(
        "--fields", type=_positive_int, help="seeded suites: fields per seed (default 4)"
    )
    run.add_argument(
        "--starts", type=_positive_int, help="seeded suites: starts per field (the suite's default)"
    )
    run.add_argument(
        "--jobs", type=_positive_int, default=os.cpu_count() or 1, help="parallel processes"
    )
    run.add_argument(
        "--executor",
        default="processes",
        choices=["serial", "processes", "dask"],
        help="where runs execute (dask: a local cluster of --jobs workers)",
    )
    run.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run on an existing dask.distributed scheduler (implies dask)",
    )
    run.add_argument(
        "--study-starts",
        type=_study_starts,
        default=1,
        metavar="K|all",
        help="starts per scenario on which every solver runs (default 1); a controller's "
        "main solver (QP-CDF: cdf_exact) runs on all",
    )
    run.add_argument(
        "--qpsolvers-only",
        action="store_true",
        help="no fast path: every QP through qpsolvers, basin maps one start at a time",
    )
    run.add_argument("--rerun", action="store_true", help="rerun cells already in the results")
    run.add_argument("--traces", action="store_true", help="also write per-step traces (NPZ)")
    run.add_argument("--quick", action="store_true",
                     help="a small grid and study, into quick/ unless --out")  # fmt: skip
    run.add_argument("--out", type=_out_dir, help="write DIR/results and DIR/reports instead")
    run.add_argument("--no-progress", action="store_true")
    run.add_argument(
        "--no-basins", action="store_true", help="skip the basin maps of the default report"
    )
    run.add_argument(
        "--no-accuracy",
        action="store_true",
        help="skip measuring each solver's deviation from a reference",
    )
    run.add_argument(
        "--allow-errors",
        action="store_true",
        help="exit 0 even if runs ended in error (default: exit 1 and say how many)",
    )
    run.add_argument(
        "--no-study", action="store_true", help="skip the comparison study of the default run"
    )
    _figure_options(run)
    run.set_defaults(func=cmd_run)
    study = sub.add_parser(
        "study", help="the paired comparison study: tuned and default controllers, per system"
    )
    study.add_argument("--systems", type=_names, help="comma-separated; None: all of them")
    study.add_argument(
        "--controllers",
        type=_names,
        help="comma-separated; None: every default controller where it applies (docs/study.md)",
    )
    for name, default, what in (
        ("fields", 50, "evaluation fields per system"),
        ("starts", 20, "starts per evaluation field"),
        ("train-fields", 10, "training fields"),
        ("train-starts", 10, "starts per training field"),
        ("budget", 24, "configurations each controller runs in tuning"),
    ):
        study.add_argument(
            f"--{name}", type=_positive_int, help=f"{what}; None: {default} (--quick: fewer)"
        )
    study.add_argument("--eval-seed", type=_seed, default=100, help="evaluation seed")
    study.add_argument("--train-seed", type=_seed, default=1, help="training seed")
    study.add_argument("--no-tune", action="store_true", help="defaults only, no tuning")
    study.add_argument("--quick", action="store_true", help="a small study, seconds")
    study.add_argument(
        "--jobs",
        type=_positive_int,
        default=os.cpu_count() or 1,
        help="processes for the runs that cannot be batched",
    )
    study.add_argument("--rerun", action="store_true", help="run every piece again")
    study.add_argument(
        "--replace",
        action="store_true",
        help="replace a study of another scope (systems, controllers, sizes, seeds) in the "
        "output directory; without it such a study is refused before any run",
    )
    study.add_argument("--out", type=_out_dir, help="write DIR/results and DIR/reports instead")
    study.add_argument("--no-progress", action="store_true")
    _figure_options(study)
    study.set_defaults(func=cmd_study)
    from cdfbench.studies.robustness import DEFAULT_CONTROLLERS, PARAMETERS

    robust = sub.add_parser(
        "robustness",
        help="rates under noise, disturbance, model error, hold, delay, dt and integrator",
        epilog="parameters: " + "; ".join(f"{k}: {v}" for k, v in PARAMETERS.items()),
    )
    robust.add_argument(
        "--suite",
        default="single_integrator",
        help="a study system (its evaluation scenes) or a suite: " + ", ".join(SUITE_NAMES),
    )
    robust.add_argument(
        "--param",
        action="append",
        help="name=v1,v2,... (once or twice); None: measurement_noise.sigma=0,0.005,0.01,0.02,"
        "0.03,0.05,0.1",
    )
    robust.add_argument(
        "--controllers", type=_names, default=",".join(DEFAULT_CONTROLLERS), help="comma-separated"
    )
    robust.add_argument("--seed", type=_seed, help="the scenes' seed; None: the study's 100")
    robust.add_argument("--fields", type=_positive_int, help="None: the study's size")
    robust.add_argument("--starts", type=_positive_int, help="None: the study's size")
    robust.add_argument("--noise-seed", type=_seed, default=0, help="the perturbations' seed")
    _tuned_run_options(robust)
    robust.set_defaults(func=cmd_robustness)
    from cdfbench.studies import scene_study

    scenes = sub.add_parser(
        "scene-classes",
        help="every planar controller on the head-on, U-trap, corridor and forest scenes",
    )
    scenes.add_argument("--classes", type=_names, default=",".join(scene_study.CLASSES))
    scenes.add_argument(
        "--controllers", type=_names, default=",".join(scene_study.CONTROLLERS),
        help="comma-separated (mpc_cbf runs one start at a time: slow)",
    )  # fmt: skip
    scenes.add_argument("--fields", type=_positive_int, default=scene_study.FIELDS)
    scenes.add_argument("--starts", type=_positive_int, default=scene_study.STARTS)
    scenes.add_argument("--seed", type=_seed, help="the scenes' seed; None: the study's 100")
    scenes.add_argument(
        "--no-sweeps", action="store_true", help="no intensity and gap sweeps, the classes only"
    )
    _tuned_run_options(scenes)
    scenes.set_defaults(func=cmd_scene_classes)
    from cdfbench.studies import scaling_study

    scaling = sub.add_parser(
        "scaling", help="success and per-step cost against n, the n-D single integrator"
    )
    scaling.add_argument("--dims", type=_dims, default=",".join(map(str, scaling_study.DIMS)),
                         help="comma-separated dimensions in 2..10")  # fmt: skip
    scaling.add_argument("--controllers", type=_names, default=",".join(scaling_study.CONTROLLERS))
    scaling.add_argument("--fields", type=_positive_int, default=scaling_study.FIELDS)
    scaling.add_argument("--starts", type=_positive_int, default=scaling_study.STARTS)
    scaling.add_argument("--seed", type=_seed, help="the fields' seed; None: the study's 100")
    _tuned_run_options(scaling)
    scaling.set_defaults(func=cmd_scaling)
    report = sub.add_parser("report", help="rebuild the report from a results CSV")
    report.add_argument("results", nargs="?", default="results/results.csv")
    report.add_argument(
        "--out",
        type=_out_dir,
        help="where the report goes (default: reports/ beside the results' directory)",
    )
    report.add_argument(
        "--latex",
        type=_out_dir,
        metavar="DIR",
        help="also write the leaderboard and the primary comparisons as booktabs tables "
        "(one .tex per system) into DIR, from the study's tables beside the report",
    )
    _figure_options(report)
    report.set_defaults(func=cmd_report)
    lst = sub.add_parser("list", help="suites, controllers, systems and installed solvers")
    lst.add_argument("what", nargs="?", choices=["suites", "controllers", "systems", "solvers"])
    lst.add_argument(
        "--plugin", dest="sub_plugin", action="append", metavar="MODULE", help=plugin_help
    )
    lst.set_defaults(func=cmd_list)
    check = sub.add_parser("check-scenario", help="validate scenario files")
    check.add_argument("files", nargs="+")
    check.set_defaults(func=cmd_check)
    paper = sub.add_parser("paper", help="reproduce the paper's Figs. 1-3")
    paper.add_argument("--out", type=_out_dir, default="reports/figures")
    paper.add_argument("--solver", default="cdf_exact")
    _figure_options(paper)
    paper.set_defaults(func=cmd_paper)
    basins = sub.add_parser("basins", help="outcome maps over a grid of initial states")
    basins.add_argument("--suite", action="append", help=", ".join(SUITE_NAMES))
    basins.add_argument("--scenario", action="append", metavar="FILE")
    basins.add_argument("--resolution", type=_positive_int, default=40, help="grid points per axis")
    basins.add_argument(
        "--controllers", type=_names, help="comma-separated (default: all applicable)"
    )
    basins.add_argument(
        "--seed", type=_seed, default=0, help="random_obstacles seed, and the random headings'"
    )
    basins.add_argument(
        "--headings",
        choices=("goal", "random", "both"),
        default="both",
        help="the car's initial headings: facing the goal, seeded random, or both maps",
    )
    basins.add_argument("--jobs", type=_positive_int, default=os.cpu_count() or 1)
    basins.add_argument("--out", type=_out_dir, default="reports")
    _figure_options(basins)
    basins.set_defaults(func=cmd_basins)
    diagnose = sub.add_parser(
        "diagnose", help="critical points of rho, QP-CDF's infeasible set, the certificate"
    )
    diagnose.add_argument("--suite", action="append", help=", ".join(SUITE_NAMES))
    diagnose.add_argument("--scenario", action="append", metavar="FILE")
    diagnose.add_argument("--seed", type=_seed, default=0, help="random_obstacles seed")
    diagnose.add_argument(
        "--resolution", type=_whole_number(2), default=100, help="grid points per axis of the maps"
    )
    diagnose.add_argument(
        "--controllers", type=_names, help="certificates of (default: qp_cdf,clf_cbf_qp,grad_rho)"
    )
    diagnose.add_argument("--out", type=_out_dir, default="reports", help="writes OUT/diagnosis/")
    _figure_options(diagnose)
    diagnose.set_defaults(func=cmd_diagnose)
    frames = sub.add_parser("frames", help="outcome spread of rotated and reflected scenes")
    frames.add_argument("--seed", type=_seed, default=0, help="random_obstacles seed")
    frames.add_argument("--fields", type=_positive_int, default=4)
    frames.add_argument("--starts", type=_positive_int, default=6, help="starts per field")
    frames.add_argument("--results", type=_out_dir, default="results", help="where frames.csv goes")
    frames.add_argument("--out", type=_out_dir, default="reports", help="where frames.md goes")
    frames.set_defaults(func=cmd_frames)
    sweep = sub.add_parser("sweep", help="rates against one or two controller parameters")
    sweep.add_argument("--suite", default="random_obstacles")
    sweep.add_argument("--controller", default="qp_cdf")
    sweep.add_argument(
        "--param", action="append", required=True, help="name=v1,v2,... (once or twice)"
    )
    sweep.add_argument(
        "--solver", help="default: the controller's own exact solver (cdf_exact, cbf_exact)"
    )
    sweep.add_argument("--fields", type=_positive_int, default=4)
    sweep.add_argument("--starts", type=_positive_int, default=4)
    sweep.add_argument("--jobs", type=_positive_int, default=os.cpu_count() or 1)
    sweep.add_argument("--out", type=_out_dir, default="reports/sweep")
    sweep.add_argument("--no-progress", action="store_true")
    sweep.add_argument(
        "--rerun", action="store_true", help="run every cell again (stale rows set aside)"
    )
    sweep.add_argument(
        "--allow-errors",
        action="store_true",
        help="exit 0 even if runs ended in error (default: exit 1 and say how many)",
    )
    sweep.set_defaults(func=cmd_sweep)
    compare = sub.add_parser("compare", help="do two runs' outcomes agree, cell by cell?")
    compare.add_argument("a", help="a run directory (with results/ and reports/)")
    compare.add_argument("b")
    compare.set_defaults(func=cmd_compare)
    reproduce = sub.add_parser(
        "reproduce",
        help="rerun the default grid in a scratch directory and compare it with the "
        "committed results, cell by cell and map by map (exit 1 on a difference)",
    )
    reproduce.add_argument(
        "--against", default=".", help="the run to reproduce (default: . , the repository)"
    )
    reproduce.add_argument(
        "--out", type=_out_dir, help="an empty directory (default: a new temporary one)"
    )
    reproduce.add_argument("--jobs", type=_positive_int, default=os.cpu_count() or 1)
    reproduce.add_argument("--quick", action="store_true", help="the --quick grid (a smoke test)")
    reproduce.add_argument("--no-progress", action="store_true")
    reproduce.set_defaults(func=cmd_reproduce)
    perf = sub.add_parser("perf", help="measure the fast path's speed-ups (ratios)")
    perf.add_argument(
        "--out", type=_out_file, default="reports/perf.txt", help="also write the text here"
    )
    perf.set_defaults(func=cmd_perf)
    for command in sub.choices.values():  # every option's help shows its default
        command.formatter_class = argparse.ArgumentDefaultsHelpFormatter
        for action in command._actions:
            if action.help is None and action.default not in (None, argparse.SUPPRESS):
                action.help = action.dest.replace("_", " ")  # so the default is shown
    return parser


# the commands that write into their --out (or the working directory): one at a time there
WRITERS = ("run", "study", "robustness", "scene-classes", "scaling", "report", "paper",
           "basins", "diagnose", "frames", "sweep", "perf", "reproduce")  # fmt: skip


def _output_directory(args) -> str | None:
    """The directory a writing command writes into (None: a fresh one of its own)."""
    if args.command == "run" and args.quick and args.out is None:
        return QUICK_OUT
    if args.command == "perf":  # --out is a file
        return str(Path(args.out).parent) if args.out else None
    if args.command == "reproduce":  # a new temporary directory unless --out
        return args.out
    return args.out or "."  # report without --out: beside its results, under "."


def main(argv=None) -> int:
    from contextlib import nullcontext

    args = make_parser().parse_args(argv)
    try:
        from cdfbench.bench.lock import output_lock
        from cdfbench.controllers.registry import load_entry_points, load_plugin

        load_entry_points()
        for module in (args.plugin or []) + (getattr(args, "sub_plugin", None) or []):
            load_plugin(module)
        directory = _output_directory(args) if args.command in WRITERS else None
        with output_lock(directory) if directory is not None else nullcontext():
            return args.func(args)
    except CdfbenchError as exc:
        print(f"cdfbench: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
