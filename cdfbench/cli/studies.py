"""The studies: ``study``, ``robustness``, ``scene-classes``, ``scaling``, ``sweep``."""

from __future__ import annotations

import os
import sys
from pathlib import Path

from cdfbench.cli.types import (
    _allow_errors_option,
    _csv,
    _dims,
    _executor_options,
    _figure_options,
    _names,
    _out_dir,
    _positive_int,
    _seed,
    _tuned_run_options,
    _whole_numbers_in,
    _workers,
    exit_for_errors,
    run_rows,
)
from cdfbench.exceptions import CdfbenchError


def _run_options(args) -> dict:
    """What every study command passes on from its options: where the pieces run, rerun,
    progress and the figures' format and resolution."""
    return {"jobs": _workers(args), "rerun": args.rerun, "progress": not args.no_progress,
            "formats": args.format, "dpi": args.dpi}  # fmt: skip


def _tuned(args):
    """Where the parameters come from (:func:`_tuned_run_options`): False for the
    defaults, a tuned.toml's path, or True for results/tuned.toml."""
    return False if args.defaults else (args.tuned or True)


def _interrupted() -> int:
    """Ctrl-C in a study: what is kept, and exit 130."""
    print("\ncdfbench: interrupted; finished pieces are kept and the same command resumes",
          file=sys.stderr)  # fmt: skip
    return 130


def _resumable(write, args, **options) -> int:
    """Run a study section writer with the shared options of :func:`_tuned_run_options`;
    an interrupt keeps the finished pieces (exit 130); runs that ended in error, exit 1."""
    try:
        written = write(
            args.out,
            Path(args.out or ".") / "reports",
            tuned=_tuned(args),
            **_run_options(args),
            **options,
        )
    except KeyboardInterrupt:
        return _interrupted()
    print(f"cdfbench: wrote {written.report}", file=sys.stderr)
    return exit_for_errors(run_rows(written.runs), f"{args.command} runs", args.allow_errors)


def cmd_study(args) -> int:
    from dataclasses import replace

    from cdfbench.studies.study import DEFAULT_SIZE, QUICK_SIZE, run_study, study_systems

    size = QUICK_SIZE if args.quick else DEFAULT_SIZE
    changes = {
        k: getattr(args, k)
        for k in ("fields", "starts", "train_fields", "train_starts", "budget")
        if getattr(args, k) is not None
    }
    known = study_systems()
    systems = _csv(args.systems) if args.systems else list(known)
    unknown = [s for s in systems if s not in known]
    if unknown:
        from cdfbench.exceptions import did_you_mean

        raise CdfbenchError(
            f"the study has no system '{unknown[0]}'{did_you_mean(unknown[0], known)}; "
            f"its systems: {', '.join(known)}"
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
            replace_existing=args.replace,
            **_run_options(args),
            **kwargs,
        )
    except KeyboardInterrupt:
        return _interrupted()
    print(f"cdfbench: wrote {path}", file=sys.stderr)
    runs = run_rows([Path(args.out or ".") / "results" / "study" / "runs.csv"])
    return exit_for_errors(runs, "study runs", args.allow_errors)


def add_study(sub, *, suite_names, plugin_help) -> None:
    """The ``study`` command's options."""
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
    _executor_options(study, jobs_help="workers for the pieces (1: all in this process, P9)")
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
    _allow_errors_option(study)
    study.set_defaults(func=cmd_study)


def cmd_robustness(args) -> int:
    from cdfbench.studies.robustness import DEFAULT_SWEEPS, run_sweeps
    from cdfbench.studies.sweep import parse_param

    params = dict(parse_param(p) for p in args.param) if args.param else DEFAULT_SWEEPS[0]
    if args.param and len(params) != len(args.param):
        raise CdfbenchError("--param names a parameter twice")
    stem = f"{args.suite}__{'__'.join(params)}"
    report = Path(args.out or ".") / "reports" / "robustness" / f"{stem}.md"
    try:
        written = run_sweeps(
            args.out,
            [params],
            report,
            suite=args.suite,
            controllers=_csv(args.controllers),
            seed=args.seed,
            fields=args.fields,
            starts=args.starts,
            noise_seed=args.noise_seed,
            tuned=_tuned(args),
            **_run_options(args),
        )
    except KeyboardInterrupt:
        return _interrupted()
    print(written.report.read_text())
    print(f"cdfbench: wrote {written.report}", file=sys.stderr)
    return exit_for_errors(run_rows(written.runs), "robustness runs", args.allow_errors)


def add_robustness(sub, *, suite_names, plugin_help) -> None:
    """The ``robustness`` command's options."""
    from cdfbench.studies.robustness import DEFAULT_CONTROLLERS, PARAMETERS

    robust = sub.add_parser(
        "robustness",
        help="rates under noise, disturbance, model error, hold, delay, dt and integrator",
        epilog="parameters: " + "; ".join(f"{k}: {v}" for k, v in PARAMETERS.items()),
    )
    robust.add_argument(
        "--suite",
        default="single_integrator",
        help="a study system (its evaluation scenes) or a suite: " + ", ".join(suite_names),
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


def cmd_scene_classes(args) -> int:
    from cdfbench.studies.scene_study import write_scene_study

    return _resumable(write_scene_study, args, classes=_csv(args.classes),
                      controllers=_csv(args.controllers), fields=args.fields,
                      starts=args.starts, seed=args.seed, sweeps=not args.no_sweeps)  # fmt: skip


def add_scene_classes(sub, *, suite_names, plugin_help) -> None:
    """The ``scene-classes`` command's options."""
    from cdfbench.studies import scene_study

    scenes = sub.add_parser(
        "scene-classes",
        help="every planar controller on the head-on, U-trap, corridor and forest scenes",
    )
    scenes.add_argument(
        "--classes", type=_names, default=",".join(scene_study.CLASSES),
        help="comma-separated (those with moving obstacles: the dynamic command)",
    )  # fmt: skip
    scenes.add_argument(
        "--controllers", type=_names, default=",".join(scene_study.CONTROLLERS),
        help="comma-separated (mpc_cbf runs one start at a time: slow)",
    )  # fmt: skip
    scenes.add_argument("--fields", type=_positive_int, default=scene_study.FIELDS)
    scenes.add_argument("--starts", type=_positive_int, default=scene_study.STARTS)
    scenes.add_argument("--seed", type=_seed, help="the scenes' seed; None: the study's 100")
    scenes.add_argument(
        "--no-sweeps",
        action="store_true",
        help="no intensity, gap and speed sweeps, the classes only",
    )
    _tuned_run_options(scenes)
    scenes.set_defaults(func=cmd_scene_classes)


def cmd_dynamic(args) -> int:
    from cdfbench.studies.dynamic_study import write_dynamic_study

    return _resumable(write_dynamic_study, args, classes=_csv(args.classes),
                      controllers=_csv(args.controllers), speeds=args.speeds,
                      fields=args.fields, starts=args.starts, seed=args.seed,
                      animate=not args.no_animation, swap=not args.no_swap,
                      swap_agents=args.swap_agents, swap_instances=args.swap_instances)  # fmt: skip


def _agent_counts(text: str) -> list[int]:
    """An argparse type: comma-separated agent counts, each in 2 .. MAX_AGENTS."""
    import argparse

    from cdfbench.sim.swap import MAX_AGENTS

    numbers = _whole_numbers_in(text, 2, MAX_AGENTS)
    if numbers is None:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated agent counts in 2..{MAX_AGENTS}, got {text!r}"
        )
    return sorted(set(numbers))


def _speeds(text: str) -> list[float]:
    """An argparse type: comma-separated obstacle speeds, each in 0 .. MAX_SPEED."""
    import argparse
    import math

    from cdfbench.bench.suites.dynamic_classes import MAX_SPEED

    found = []
    for part in _csv(text):
        try:
            value = float(part)
        except ValueError:
            value = math.nan
        if not (math.isfinite(value) and 0.0 <= value <= MAX_SPEED):
            raise argparse.ArgumentTypeError(
                f"each speed must be a number in 0..{MAX_SPEED:g} (times the robot's bound), "
                f"got {part!r}"
            )
        found.append(value)
    if not found or len(set(found)) != len(found):
        raise argparse.ArgumentTypeError(f"expected distinct comma-separated speeds, got {text!r}")
    return found


def add_dynamic(sub, *, suite_names, plugin_help) -> None:
    """The ``dynamic`` command's options."""
    from cdfbench.studies import dynamic_study as dyn

    dynamic = sub.add_parser(
        "dynamic",
        help="moving obstacles: every planar controller frozen and with its time term, "
        "against the obstacles' speed",
    )
    dynamic.add_argument("--classes", type=_names, default=",".join(dyn.CLASSES),
                         help=f"comma-separated, of {', '.join(dyn.CLASSES)}")  # fmt: skip
    dynamic.add_argument("--controllers", type=_names, default=",".join(dyn.CONTROLLERS),
                         help="comma-separated")  # fmt: skip
    speeds = ",".join(f"{s:g}" for s in dyn.SPEEDS)
    dynamic.add_argument("--speeds", type=_speeds, default=speeds,
                         help="the obstacles' speeds over the robot's bound, 0 to 4")  # fmt: skip
    dynamic.add_argument("--fields", type=_positive_int, default=dyn.FIELDS)
    dynamic.add_argument("--starts", type=_positive_int, default=dyn.STARTS)
    dynamic.add_argument("--seed", type=_seed, help="the scenes' seed; None: the study's 100")
    dynamic.add_argument("--no-animation", action="store_true", help="no GIFs (faster)")
    dynamic.add_argument("--swap-agents", type=_agent_counts, default="4,8,16",
                         help="the multi-agent swap's numbers of agents, 2 to 16")  # fmt: skip
    dynamic.add_argument("--swap-instances", type=_positive_int, default=dyn.SWAP_INSTANCES,
                         help="seeded circles per number of agents")  # fmt: skip
    dynamic.add_argument("--no-swap", action="store_true", help="no multi-agent swap")
    _tuned_run_options(dynamic)
    dynamic.set_defaults(func=cmd_dynamic)


def cmd_scaling(args) -> int:
    from cdfbench.studies.scaling_study import write_scaling_study

    dims = [int(n) for n in _csv(args.dims)]
    return _resumable(write_scaling_study, args, dims=dims, controllers=_csv(args.controllers),
                      fields=args.fields, starts=args.starts, seed=args.seed)  # fmt: skip


def add_scaling(sub, *, suite_names, plugin_help) -> None:
    """The ``scaling`` command's options."""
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
    return exit_for_errors(runs, "sweep runs", args.allow_errors)


def add_sweep(sub, *, suite_names, plugin_help) -> None:
    """The ``sweep`` command's options."""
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
    _allow_errors_option(sweep)
    sweep.set_defaults(func=cmd_sweep)


# the commands this module adds, each with its place in --help (cli/parser.py)
COMMANDS = (
    (20, add_study),
    (30, add_robustness),
    (40, add_scene_classes),
    (45, add_dynamic),
    (50, add_scaling),
    (130, add_sweep),
)
