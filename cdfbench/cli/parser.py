"""The ``cdfbench`` argument parser: the top-level options, then each command's, in
the order ``--help`` lists them (each command's options beside its code)."""

from __future__ import annotations

import argparse
import re


def command_adders() -> list:
    """Every module of ``cdfbench/cli`` that adds commands (its ``COMMANDS``: (place,
    adder) pairs), in their places: a new command group is its module, no edit here."""
    import importlib
    import pkgutil

    import cdfbench.cli as package

    found = []
    for info in pkgutil.iter_modules(package.__path__):
        module = importlib.import_module(f"{package.__name__}.{info.name}")
        found += getattr(module, "COMMANDS", ())
    return [add for _, add in sorted(found, key=lambda command: command[0])]


class _Defaults(argparse.ArgumentDefaultsHelpFormatter):
    """Each option's default after its help, unless there is none to show (None, False of a
    flag) or the help already says it ("None: ...", "(default ...)")."""

    def _get_help_string(self, action):
        text = action.help or ""
        if action.default in (None, False, argparse.SUPPRESS):
            return text
        if re.search(r"\(default\b|\bdefault:", text, flags=re.IGNORECASE):
            return text
        if text.startswith("None:") or " None: " in text:
            return text
        return super()._get_help_string(action)


def make_parser() -> argparse.ArgumentParser:
    from cdfbench._version import __version__
    from cdfbench.bench.suites import SUITES

    suite_names = list(SUITES)

    parser = argparse.ArgumentParser(
        prog="cdfbench",
        formatter_class=_Defaults,
    )
    parser.add_argument("--version", action="version", version=f"cdfbench {__version__}")
    plugin_help = ("import MODULE first (its register_controller calls add controllers; its code "
                   "runs, as any import's: only modules you trust); repeatable")  # fmt: skip
    parser.add_argument("--plugin", action="append", metavar="MODULE", help=plugin_help)
    sub = parser.add_subparsers(dest="command", required=True)

    shared = {"suite_names": suite_names, "plugin_help": plugin_help}
    for add in command_adders():
        add(sub, **shared)
    parser.description = "cdfbench command line: " + " | ".join(sub.choices) + "."
    for command in sub.choices.values():  # every option's help shows its default
        command.formatter_class = _Defaults
        for action in command._actions:
            if action.help is None and action.default not in (None, argparse.SUPPRESS):
                action.help = action.dest.replace("_", " ")  # so the default is shown
    return parser
