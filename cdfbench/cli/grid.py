"""The grid and its outputs: ``run``, ``report``, ``compare``, ``reproduce``."""

from __future__ import annotations

import sys
from pathlib import Path

from cdfbench.cli.types import (
    _allow_errors_option,
    _csv,
    _executor_options,
    _figure_options,
    _names,
    _out_dir,
    _positive_int,
    _seeds,
    _study_starts,
    exit_for_errors,
    run_rows,
)
from cdfbench.exceptions import CdfbenchError

QUICK_OUT = "quick"  # run --quick's default --out: never the committed results/, reports/


def cmd_run(args) -> int:
    from cdfbench.studies.benchmark import run_benchmark

    if args.quick and args.out is None:
        args.out = QUICK_OUT
        print(f"cdfbench: --quick writes to {QUICK_OUT}/ (results/ and reports/ stay as they are)",
              file=sys.stderr)  # fmt: skip
    try:
        written = run_benchmark(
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
    print(f"cdfbench: wrote {written.results} and {written.report}", file=sys.stderr)
    from cdfbench.bench.results import read_results

    grid = exit_for_errors(read_results(written.results), "runs", args.allow_errors, "the report")
    studies = exit_for_errors(run_rows(written.study_runs), "study runs", args.allow_errors)
    return max(grid, studies)


def add_run(sub, *, suite_names, plugin_help) -> None:
    """The ``run`` command's options."""
    run = sub.add_parser("run", help="run a grid and write results/ and reports/")
    run.add_argument(
        "--suite",
        action="append",
        help=f"suite(s): {', '.join(suite_names)} (default: duffing, dubins, random_obstacles)",
    )
    run.add_argument("--scenario", action="append", metavar="FILE", help="a scenario file")
    run.add_argument(
        "--plugin", dest="sub_plugin", action="append", metavar="MODULE", help=plugin_help
    )
    run.add_argument("--controllers", type=_names,
                     help="comma-separated (default: all registered; --quick: qp_cdf, "
                     "clf_cbf_qp)")  # fmt: skip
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
    _executor_options(run, jobs_help="workers (the grid's, then the studies')")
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
                     help="a small grid and study of QP-CDF and CLF-CBF-QP (a smoke test: "
                     "under a minute on a fresh clone), into quick/ unless --out")  # fmt: skip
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
    _allow_errors_option(run)
    run.add_argument(
        "--no-study", action="store_true", help="skip the comparison study of the default run"
    )
    _figure_options(run)
    run.set_defaults(func=cmd_run)


def report_paths(args) -> tuple[Path | None, Path]:
    """(the results file ``report`` reads, the directory it writes): for a directory (a
    run's --out or its results/) its results.csv or results/results.csv, None if neither
    exists; the reports/ beside the results' directory unless --out."""
    results = Path(args.results)
    found = results
    if results.is_dir():
        candidates = (results / "results.csv", results / "results" / "results.csv")
        found = next((p for p in candidates if p.is_file()), None)
        results = found or candidates[1]
    return found, Path(args.out) if args.out else results.parent.parent / "reports"


def cmd_report(args) -> int:
    from cdfbench.report.markdown import write_report

    results, out = report_paths(args)
    if results is None:
        raise CdfbenchError(
            f"{Path(args.results)}: a directory without results.csv or results/results.csv"
        )
    if not results.exists():
        raise CdfbenchError(f"{results}: no such results file; run `python -m cdfbench run` first")

    def say(message):
        print(f"cdfbench: {message}", file=sys.stderr, flush=True)

    print(write_report(results, out, formats=args.format, dpi=args.dpi, log=say))
    if args.latex is not None:
        from cdfbench.report.latex import write_latex

        for path in write_latex(out, args.latex):
            print(path)
    return 0


def add_report(sub, *, suite_names, plugin_help) -> None:
    """The ``report`` command's options."""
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


def add_compare(sub, *, suite_names, plugin_help) -> None:
    """The ``compare`` command's options."""
    compare = sub.add_parser("compare", help="do two runs' outcomes agree, cell by cell?")
    compare.add_argument("a", help="a run directory (with results/ and reports/)")
    compare.add_argument("b")
    compare.set_defaults(func=cmd_compare)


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
    run_benchmark(out, jobs=args.jobs, executor=args.executor, scheduler=args.scheduler,
                  progress=not args.no_progress, quick=args.quick)  # fmt: skip
    text, differences, paired = compare_runs(reference, out)
    print(text)
    if not paired:
        print("cdfbench: reproduce: the fresh run paired with none of the reference's cells",
              file=sys.stderr)  # fmt: skip
        return 1
    return 1 if differences else 0


def add_reproduce(sub, *, suite_names, plugin_help) -> None:
    """The ``reproduce`` command's options."""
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
    _executor_options(reproduce, jobs_help="workers (the grid's, then the studies')")
    reproduce.add_argument("--quick", action="store_true", help="the --quick grid (a smoke test)")
    reproduce.add_argument("--no-progress", action="store_true")
    reproduce.set_defaults(func=cmd_reproduce)


# the commands this module adds, each with its place in --help (cli/parser.py)
COMMANDS = (
    (10, add_run),
    (60, add_report),
    (140, add_compare),
    (150, add_reproduce),
)
