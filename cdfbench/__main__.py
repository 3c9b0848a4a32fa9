"""cdfbench command line: run | report | list | check-scenario | paper | basins | sweep |
compare | perf."""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from cdfbench.exceptions import CdfbenchError

QUICK = {
    "suites": ["dubins", "random_obstacles"],
    "suite_options": {"random_obstacles": {"n_fields": 1, "n_starts": 1}},
}


def _csv(text: str) -> list[str]:
    return [part.strip() for part in text.split(",") if part.strip()]


def _seeds(text: str) -> list[int]:
    """'3' -> [3]; '0:4' -> [0, 1, 2, 3]; '1,5' -> [1, 5]."""
    try:
        if ":" in text:
            lo, hi = text.split(":")
            return list(range(int(lo), int(hi)))
        return [int(v) for v in _csv(text)]
    except ValueError:
        message = f"seeds must look like 3, 0:10 or 1,5; got {text!r}"
        raise argparse.ArgumentTypeError(message) from None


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


def _phase(name: str, since: float) -> float:
    now = time.perf_counter()
    print(f"cdfbench: {name} done in {now - since:.1f} s", file=sys.stderr)
    return now


def cmd_run(args) -> int:
    from cdfbench.bench.grid import build_grid, run_grid
    from cdfbench.report.markdown import write_report

    results_dir = Path(args.out) / "results" if args.out else Path("results")
    reports_dir = Path(args.out) / "reports" if args.out else Path("reports")
    suites = args.suite or ([] if args.scenario else None)
    options = {}
    if args.quick:
        suites = suites if suites is not None else QUICK["suites"]
        options = QUICK["suite_options"]
        solvers = _csv(args.solvers) if args.solvers else ["piqp", "cdf_exact"]
    else:
        solvers = _csv(args.solvers) if args.solvers else None
    if args.qpsolvers_only:  # the same run without the fast path: every QP through qpsolvers
        import qpsolvers

        from cdfbench.bench.grid import DEFAULT_SOLVERS, own_solvers

        own = own_solvers()
        if args.solvers and set(solvers) & set(own):
            raise CdfbenchError(f"--qpsolvers-only excludes the solvers {own}")
        if not args.solvers:
            base = solvers or DEFAULT_SOLVERS
            solvers = [s for s in base if s not in own and s in qpsolvers.available_solvers]
    if suites is None:
        suites = ["duffing", "dubins", "random_obstacles"]
    if args.fields or args.starts:
        random = dict(options.get("random_obstacles", {}))
        random.update(
            {k: v for k, v in (("n_fields", args.fields), ("n_starts", args.starts)) if v}
        )
        options = {**options, "random_obstacles": random}
    cells = build_grid(
        suites=[s for name in suites for s in _csv(name)],
        controllers=_csv(args.controllers) if args.controllers else None,
        solvers=solvers,
        seeds=args.seeds,
        scenario_files=args.scenario or (),
        suite_options=options,
        settings=_csv(args.settings),
        study_starts=args.study_starts,
    )
    print(
        f"cdfbench: {len(cells)} runs in the grid; results in {results_dir}/results.csv",
        file=sys.stderr,
    )
    clock = time.perf_counter()
    try:
        csv_path = run_grid(
            cells,
            results_dir,
            jobs=args.jobs,
            rerun=args.rerun,
            traces=args.traces,
            progress=not args.no_progress,
            executor="dask" if args.scheduler else args.executor,
            scheduler=args.scheduler,
        )
    except KeyboardInterrupt:
        print(
            f"\ncdfbench: interrupted; finished runs are kept in {results_dir}/results.csv "
            "and the same command resumes",
            file=sys.stderr,
        )
        return 130
    clock = _phase("grid", clock)
    if not args.no_accuracy:
        from cdfbench.studies.accuracy import measure_accuracy

        accuracy = measure_accuracy(states_per_scenario=20 if args.quick else 100)
        accuracy.to_csv(results_dir / "accuracy.csv", index=False)
        clock = _phase("accuracy table", clock)
    if not (args.quick or args.no_basins or args.scenario or args.suite):
        write_default_basins(reports_dir, args.jobs, fast=not args.qpsolvers_only)
        clock = _phase("basin maps", clock)
    report = write_report(csv_path, reports_dir)
    _phase("report", clock)
    print(f"cdfbench: wrote {csv_path} and {report}", file=sys.stderr)
    return 0


def cmd_report(args) -> int:
    from cdfbench.report.markdown import write_report

    if not Path(args.results).exists():
        raise CdfbenchError(
            f"{args.results}: no such results file; run `python -m cdfbench run` first"
        )
    print(write_report(args.results, args.out))
    return 0


def cmd_list(args) -> int:
    import qpsolvers

    from cdfbench.bench.suites import SUITES
    from cdfbench.controllers import CONTROLLERS
    from cdfbench.model.systems import SYSTEMS

    what = args.what
    if what in (None, "suites"):
        print("suites:      " + ", ".join(SUITES))
    if what in (None, "controllers"):
        print(
            "controllers: "
            + ", ".join(f"{n}{' (QP)' if c.uses_qp else ''}" for n, c in CONTROLLERS.items())
        )
    if what in (None, "systems"):
        print("systems:     " + ", ".join(SYSTEMS))
    if what in (None, "solvers"):
        print("solvers:     " + ", ".join(qpsolvers.available_solvers))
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

    print(json.dumps(reproduce_paper(args.out, args.solver), indent=1))
    return 0


DEFAULT_BASINS = {"qp_cdf": 30, "grad_rho": 30, "clf_cbf_qp": 30}  # grid points per axis


def write_default_basins(reports_dir, jobs: int, fast: bool = True) -> None:
    """The default report's basin maps: the Duffing scene and random field 0, coarse."""
    from cdfbench.bench.suites import suite_scenarios
    from cdfbench.studies.basins import write_basins

    duffing = suite_scenarios("duffing")[0]
    field = [
        s for s in suite_scenarios("random_obstacles", 0) if s.system.name == "single_integrator"
    ][0]
    sections = []
    for scenario in (duffing, field):
        print(f"cdfbench: basin maps of {scenario.name}", file=sys.stderr)
        sections.append(
            write_basins(
                scenario,
                reports_dir,
                resolution=10,
                jobs=jobs,
                resolutions=DEFAULT_BASINS,
                fast=fast,
            )
        )
    (Path(reports_dir) / "basins.md").write_text("\n".join(sections) + "\n")


def basin_scenarios(args):
    from cdfbench.bench.scenario_files import load_scenario
    from cdfbench.bench.suites import suite_scenarios

    scenarios = []
    for suite in args.suite or ([] if args.scenario else ["duffing", "random_obstacles"]):
        found = suite_scenarios(suite, args.seed)
        if suite == "random_obstacles":  # the first field, single integrator
            found = [s for s in found if s.system.name == "single_integrator"][:1]
        scenarios += found
    scenarios += [load_scenario(p) for p in args.scenario or ()]
    return scenarios


def cmd_basins(args) -> int:
    from cdfbench.studies.basins import write_basins

    sections = []
    for scenario in basin_scenarios(args):
        print(
            f"cdfbench: basin maps of {scenario.name} at {args.resolution} x {args.resolution}",
            file=sys.stderr,
        )
        sections.append(
            write_basins(
                scenario,
                args.out,
                resolution=args.resolution,
                jobs=args.jobs,
                controllers=_csv(args.controllers) if args.controllers else None,
            )
        )
    text = "\n".join(sections)
    (Path(args.out) / "basins.md").write_text(text + "\n")
    print(text)
    return 0


def cmd_sweep(args) -> int:
    from cdfbench.studies.sweep import parse_param, plot_sweep, run_sweep, sweep_markdown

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
    summary, _ = run_sweep(
        args.suite,
        args.controller,
        params,
        solver=args.solver,
        out_dir=args.out,
        suite_options=options,
        jobs=args.jobs,
        progress=not args.no_progress,
    )
    names = list(params)
    figure = Path(args.out) / f"sweep_{args.controller}.png"
    plot_sweep(summary, names, f"{args.controller} on {args.suite}").savefig(figure, dpi=110)
    text = sweep_markdown(summary, names)
    (Path(args.out) / f"sweep_{args.controller}.md").write_text(
        text + f"\n\n![sweep](sweep_{args.controller}.png)\n"
    )
    print(text)
    return 0


def cmd_compare(args) -> int:
    from cdfbench.studies.compare import compare_runs

    for run in (args.a, args.b):
        if not (Path(run) / "results" / "results.csv").exists():
            raise CdfbenchError(
                f"{run}: no results/results.csv; give a directory `run --out` wrote"
            )
    print(compare_runs(args.a, args.b))
    return 0


def cmd_perf(args) -> int:
    from cdfbench.studies.perf import perf_report

    text = perf_report()
    print(text)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text + "\n")
    return 0


def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cdfbench", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run a grid and write results/ and reports/")
    run.add_argument(
        "--suite",
        action="append",
        help="suite(s): duffing, dubins, random_obstacles (default: all)",
    )
    run.add_argument("--scenario", action="append", metavar="FILE", help="a scenario file")
    run.add_argument("--controllers", help="comma-separated (default: all registered)")
    run.add_argument(
        "--solvers", help="comma-separated (default: installed of piqp, osqp, clarabel)"
    )
    run.add_argument(
        "--settings",
        default="default",
        help="solver settings presets: default, high_accuracy (comma-separated)",
    )
    run.add_argument("--seeds", type=_seeds, default=[0], help="3, 0:10 or 1,5 (default 0)")
    run.add_argument("--fields", type=int, help="random_obstacles: fields per seed (default 4)")
    run.add_argument("--starts", type=int, help="random_obstacles: starts per field (default 2)")
    run.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="parallel processes")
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
    run.add_argument("--quick", action="store_true", help="a small grid, under a minute")
    run.add_argument("--out", help="write DIR/results and DIR/reports instead")
    run.add_argument("--no-progress", action="store_true")
    run.add_argument(
        "--no-basins", action="store_true", help="skip the basin maps of the default report"
    )
    run.add_argument(
        "--no-accuracy",
        action="store_true",
        help="skip measuring each solver's deviation from a reference",
    )
    run.set_defaults(func=cmd_run)
    report = sub.add_parser("report", help="rebuild the report from a results CSV")
    report.add_argument("results", nargs="?", default="results/results.csv")
    report.add_argument("--out", default="reports")
    report.set_defaults(func=cmd_report)
    lst = sub.add_parser("list", help="suites, controllers, systems and installed solvers")
    lst.add_argument("what", nargs="?", choices=["suites", "controllers", "systems", "solvers"])
    lst.set_defaults(func=cmd_list)
    check = sub.add_parser("check-scenario", help="validate scenario files")
    check.add_argument("files", nargs="+")
    check.set_defaults(func=cmd_check)
    paper = sub.add_parser("paper", help="reproduce the paper's Figs. 1-3")
    paper.add_argument("--out", default="reports/figures")
    paper.add_argument("--solver", default="cdf_exact")
    paper.set_defaults(func=cmd_paper)
    basins = sub.add_parser("basins", help="outcome maps over a grid of initial states")
    basins.add_argument("--suite", action="append", help="duffing, dubins, random_obstacles")
    basins.add_argument("--scenario", action="append", metavar="FILE")
    basins.add_argument("--resolution", type=int, default=40, help="grid points per axis")
    basins.add_argument("--controllers", help="comma-separated (default: all applicable)")
    basins.add_argument("--seed", type=int, default=0, help="random_obstacles seed")
    basins.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    basins.add_argument("--out", default="reports")
    basins.set_defaults(func=cmd_basins)
    sweep = sub.add_parser("sweep", help="rates against one or two controller parameters")
    sweep.add_argument("--suite", default="random_obstacles")
    sweep.add_argument("--controller", default="qp_cdf")
    sweep.add_argument(
        "--param", action="append", required=True, help="name=v1,v2,... (once or twice)"
    )
    sweep.add_argument("--solver", help="default: cdf_exact for qp_cdf, else the fastest")
    sweep.add_argument("--fields", type=int, default=4)
    sweep.add_argument("--starts", type=int, default=4)
    sweep.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    sweep.add_argument("--out", default="reports/sweep")
    sweep.add_argument("--no-progress", action="store_true")
    sweep.set_defaults(func=cmd_sweep)
    compare = sub.add_parser("compare", help="do two runs' outcomes agree, cell by cell?")
    compare.add_argument("a", help="a run directory (with results/ and reports/)")
    compare.add_argument("b")
    compare.set_defaults(func=cmd_compare)
    perf = sub.add_parser("perf", help="measure the fast path's speed-ups (ratios)")
    perf.add_argument("--out", default="reports/perf.txt", help="also write the text here")
    perf.set_defaults(func=cmd_perf)
    return parser


def main(argv=None) -> int:
    args = make_parser().parse_args(argv)
    try:
        return args.func(args)
    except CdfbenchError as exc:
        print(f"cdfbench: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
