"""The ``cdfbench`` argument parser: the top-level options, then each command's, in
the order ``--help`` lists them (each command's options beside its code)."""

from __future__ import annotations

import argparse

from cdfbench.cli import grid, info, maps, studies

DESCRIPTION = """cdfbench command line: run | study | report | list | check-scenario | paper |
basins | diagnose | frames | sweep | compare | reproduce | perf."""


def make_parser() -> argparse.ArgumentParser:
    from cdfbench._version import __version__
    from cdfbench.bench.suites import SUITES

    suite_names = list(SUITES)

    parser = argparse.ArgumentParser(
        prog="cdfbench",
        description=DESCRIPTION,
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"cdfbench {__version__}")
    plugin_help = "import MODULE first (its register_controller calls add controllers); repeatable"
    parser.add_argument("--plugin", action="append", metavar="MODULE", help=plugin_help)
    sub = parser.add_subparsers(dest="command", required=True)

    shared = {"suite_names": suite_names, "plugin_help": plugin_help}
    grid.add_run(sub, **shared)
    studies.add_study(sub, **shared)
    studies.add_robustness(sub, **shared)
    studies.add_scene_classes(sub, **shared)
    studies.add_scaling(sub, **shared)
    grid.add_report(sub, **shared)
    info.add_list(sub, **shared)
    info.add_check_scenario(sub, **shared)
    maps.add_paper(sub, **shared)
    maps.add_basins(sub, **shared)
    maps.add_diagnose(sub, **shared)
    maps.add_frames(sub, **shared)
    studies.add_sweep(sub, **shared)
    grid.add_compare(sub, **shared)
    grid.add_reproduce(sub, **shared)
    info.add_perf(sub, **shared)
    for command in sub.choices.values():  # every option's help shows its default
        command.formatter_class = argparse.ArgumentDefaultsHelpFormatter
        for action in command._actions:
            if action.help is None and action.default not in (None, argparse.SUPPRESS):
                action.help = action.dest.replace("_", " ")  # so the default is shown
    return parser
