"""The scene analyses: ``paper``, ``basins``, ``diagnose``, ``frames``."""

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
    _resolution,
    _seed,
    _workers,
    exit_for_errors,
    run_rows,
)
from cdfbench.exceptions import CdfbenchError


def cmd_paper(args) -> int:
    import json

    from cdfbench.studies.paper import reproduce_paper

    summary = reproduce_paper(args.out, args.solver, args.format, args.dpi, car_sample=True,
                              progress=not args.no_progress)  # fmt: skip
    print(json.dumps(summary, indent=1))
    return 0


def add_paper(sub, *, suite_names, plugin_help) -> None:
    """The ``paper`` command's options."""
    paper = sub.add_parser("paper", help="reproduce the paper's Figs. 1-3")
    paper.add_argument("--out", type=_out_dir, default="reports/figures")
    paper.add_argument("--solver", default="cdf_exact")
    paper.add_argument("--no-progress", action="store_true")
    _figure_options(paper)
    paper.set_defaults(func=cmd_paper)


def cmd_basins(args) -> int:
    try:
        return _basins(args)
    except KeyboardInterrupt:  # the maps written so far stay; the command starts over
        print("\ncdfbench: interrupted", file=sys.stderr)
        return 130


def _basins(args) -> int:
    from cdfbench.studies.basins import (
        basin_scenarios,
        map_label,
        merge_sections,
        refuse_to_replace,
        write_basins,
    )

    asked = []
    for scenario in basin_scenarios(args.suite, args.scenario or (), args.seed):
        car = scenario.system.planar_model is not None  # the car, the bicycle: headings
        for headings in ("goal", "random") if args.headings == "both" else (args.headings,):
            if headings != "random" or car:
                asked.append((scenario, headings))
    if not args.replace:  # before any run: none of the maps asked for replaces one held
        refuse_to_replace(args.out, [map_label(s, h) for s, h in asked])
    sections = []
    for scenario, headings in asked:
        car = scenario.system.planar_model is not None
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
                jobs=_workers(args),
                controllers=_csv(args.controllers) if args.controllers else None,
                headings=headings,
                seed=args.seed,
                formats=args.format,
                dpi=args.dpi,
                replace=True,  # checked above, for every map at once
            )
        )
    if not sections:
        raise CdfbenchError(
            "--headings random maps the car only; none of the scenarios asked for is a car"
        )
    merge_sections(Path(args.out) / "basins.md", sections)  # the other maps stay
    print("\n".join(sections))
    from cdfbench.controllers import CONTROLLERS

    written = [Path(args.out) / "basins" / f"{map_label(s, h)}_{c}.csv"
               for s, h in asked for c in CONTROLLERS]  # fmt: skip
    return exit_for_errors(run_rows(written), "map starts", args.allow_errors)


def add_basins(sub, *, suite_names, plugin_help) -> None:
    """The ``basins`` command's options."""
    basins = sub.add_parser("basins", help="outcome maps over a grid of initial states")
    basins.add_argument("--suite", action="append", help=", ".join(suite_names))
    basins.add_argument("--scenario", action="append", metavar="FILE")
    basins.add_argument("--resolution", type=_resolution, default=40, help="grid points per axis")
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
    _executor_options(basins, jobs_help="workers for the maps")
    basins.add_argument("--out", type=_out_dir, default="reports")
    _allow_errors_option(basins)
    basins.add_argument("--replace", action="store_true",
                        help="replace the maps of the same scenes that --out holds")  # fmt: skip
    _figure_options(basins)
    basins.set_defaults(func=cmd_basins)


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


def add_diagnose(sub, *, suite_names, plugin_help) -> None:
    """The ``diagnose`` command's options."""
    diagnose = sub.add_parser(
        "diagnose", help="critical points of rho, QP-CDF's infeasible set, the certificate"
    )
    diagnose.add_argument("--suite", action="append", help=", ".join(suite_names))
    diagnose.add_argument("--scenario", action="append", metavar="FILE")
    diagnose.add_argument("--seed", type=_seed, default=0, help="random_obstacles seed")
    diagnose.add_argument(
        "--resolution", type=_resolution, default=100, help="grid points per axis of the maps"
    )
    diagnose.add_argument(
        "--controllers", type=_names, help="certificates of (default: qp_cdf,clf_cbf_qp,grad_rho)"
    )
    diagnose.add_argument("--out", type=_out_dir, default="reports", help="writes OUT/diagnosis/")
    _figure_options(diagnose)
    diagnose.set_defaults(func=cmd_diagnose)


def cmd_frames(args) -> int:
    from cdfbench.studies.frames import frame_scenarios, write_frames

    scenes = frame_scenarios(args.seed, n_fields=args.fields, n_starts=args.starts)
    print(f"cdfbench: frame study of {len(scenes)} scenes", file=sys.stderr)
    try:
        print(write_frames(args.results, args.out, scenes, jobs=_workers(args)))
    except KeyboardInterrupt:
        print("\ncdfbench: interrupted", file=sys.stderr)
        return 130
    return 0


def add_frames(sub, *, suite_names, plugin_help) -> None:
    """The ``frames`` command's options."""
    frames = sub.add_parser("frames", help="outcome spread of rotated and reflected scenes")
    frames.add_argument("--seed", type=_seed, default=0, help="random_obstacles seed")
    frames.add_argument("--fields", type=_positive_int, default=4)
    frames.add_argument("--starts", type=_positive_int, default=6, help="starts per field")
    frames.add_argument("--results", type=_out_dir, default="results", help="where frames.csv goes")
    frames.add_argument("--out", type=_out_dir, default="reports", help="where frames.md goes")
    _executor_options(frames, jobs_help="workers for the scenes' variants")
    frames.set_defaults(func=cmd_frames)


# the commands this module adds, each with its place in --help (cli/parser.py)
COMMANDS = (
    (90, add_paper),
    (100, add_basins),
    (110, add_diagnose),
    (120, add_frames),
)
