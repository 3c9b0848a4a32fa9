"""``python -m cdfbench``: parse the command line (:mod:`cdfbench.cli`), load the plugins
and run the command under its output directory's lock."""

from __future__ import annotations

import sys
from pathlib import Path

from cdfbench.threads import one_blas_thread

one_blas_thread()  # before anything loads numpy (decision F11)

from cdfbench.cli.grid import QUICK_OUT  # noqa: E402
from cdfbench.cli.parser import make_parser  # noqa: E402
from cdfbench.exceptions import CdfbenchError  # noqa: E402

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
    """Parse ``argv``, load the plugins, run the command under its directory's lock; a
    :class:`CdfbenchError` is one message and exit 2."""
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


__all__ = ["main", "make_parser"]

if __name__ == "__main__":
    sys.exit(main())
