"""What is installed and whether it is sound: ``list``, ``check-scenario``, ``perf``."""

from __future__ import annotations

import sys
from pathlib import Path

from cdfbench.cli.types import _out_file


def cmd_list(args) -> int:
    import qpsolvers

    from cdfbench.bench.suites import SUITES
    from cdfbench.controllers import CONTROLLERS
    from cdfbench.model.systems import SYSTEMS

    what = args.what
    if what in (None, "suites"):
        from cdfbench.studies.dynamic_study import CLASSES as DYNAMIC

        print("suites:      " + ", ".join(SUITES))
        print(f"moving:      {', '.join(DYNAMIC)} (scene classes whose obstacles move: "
              "python -m cdfbench dynamic)")  # fmt: skip
    if what is None:
        print(
            "controllers: "
            + ", ".join(f"{n}{' (QP)' if c.uses_qp else ''}" for n, c in CONTROLLERS.items())
        )
        pairs = [f"{n} ({c.spec.time_term_of} + d/dt)" for n, c in CONTROLLERS.items()
                 if c.spec.time_term_of]  # fmt: skip
        own = [n for n, c in CONTROLLERS.items() if c.time_term and not c.spec.time_term_of]
        print("time term:   " + ", ".join(pairs) + (f"; its own law: {', '.join(own)}" if own
              else "") + " (the others: the frozen reading in a moving scene)")  # fmt: skip
    if what == "controllers":  # every parameter with its default: suites and files share them
        from cdfbench.controllers import HeadingLaw
        from cdfbench.controllers.registry import (
            Derived,
            controller_defaults,
            registered_plugins,
        )

        plugins = registered_plugins()

        def title(name, cls):  # a plugin's module named: its code is what runs
            return (name + (" (QP: takes a solver)" if cls.uses_qp else "")
                    + (f" (plugin: {cls.__module__})" if name in plugins else ""))  # fmt: skip

        entries = [(title(n, c), controller_defaults(c)) for n, c in CONTROLLERS.items()]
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


def add_list(sub, *, suite_names, plugin_help) -> None:
    """The ``list`` command's options."""
    lst = sub.add_parser("list", help="suites, controllers, systems and installed solvers")
    lst.add_argument("what", nargs="?", choices=["suites", "controllers", "systems", "solvers"])
    lst.add_argument(
        "--plugin", dest="sub_plugin", action="append", metavar="MODULE", help=plugin_help
    )
    lst.set_defaults(func=cmd_list)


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


def add_check_scenario(sub, *, suite_names, plugin_help) -> None:
    """The ``check-scenario`` command's options."""
    check = sub.add_parser("check-scenario", help="validate scenario files")
    check.add_argument("files", nargs="+")
    check.set_defaults(func=cmd_check)


def cmd_perf(args) -> int:
    from cdfbench.studies.perf import perf_report

    text = perf_report()
    print(text)
    if args.out:
        from cdfbench.studies.perf import write_perf_section

        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text + "\n")
        write_perf_section(text, Path(args.out).parent)  # grid.md's section, beside it
    return 0


def add_perf(sub, *, suite_names, plugin_help) -> None:
    """The ``perf`` command's options."""
    perf = sub.add_parser("perf", help="measure the fast path's speed-ups (ratios)")
    perf.add_argument(
        "--out", type=_out_file, default="reports/perf.txt", help="also write the text here"
    )
    perf.set_defaults(func=cmd_perf)


# the commands this module adds, each with its place in --help (cli/parser.py)
COMMANDS = (
    (70, add_list),
    (80, add_check_scenario),
    (160, add_perf),
)
