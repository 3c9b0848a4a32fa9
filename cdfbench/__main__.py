"""``python -m cdfbench``: parse the command line (:mod:`cdfbench.cli`), load the plugins
and run the command under its output directory's lock."""

from __future__ import annotations

import sys
from pathlib import Path

from cdfbench.threads import one_blas_thread

one_blas_thread()  # before anything loads numpy (decision F11)

from cdfbench.cli.grid import QUICK_OUT, report_paths  # noqa: E402
from cdfbench.cli.parser import make_parser  # noqa: E402
from cdfbench.exceptions import CdfbenchError  # noqa: E402

# the commands that write into their --out (or the working directory): one at a time there
WRITERS = ("run", "study", "robustness", "scene-classes", "dynamic", "scaling", "report", "paper",
           "basins", "diagnose", "frames", "sweep", "perf", "reproduce")  # fmt: skip


def _output_directories(args) -> list[str]:
    """The directories a writing command writes into (none: a fresh one of its own)."""
    if args.command == "run" and args.quick and args.out is None:
        return [QUICK_OUT]
    if args.command == "perf":  # --out is a file
        return [str(Path(args.out).parent)] if args.out else []
    if args.command == "reproduce":  # a new temporary directory unless --out
        return [args.out] if args.out else []
    if args.command == "frames":  # frames.csv into --results, frames.md into --out
        return [args.out, args.results]
    if args.command == "report":  # where cmd_report writes, and --latex
        return [str(report_paths(args)[1]), *([args.latex] if args.latex else [])]
    return [args.out or "."]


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
        directories = _output_directories(args) if args.command in WRITERS else []
        with output_lock(directories) if directories else nullcontext():
            return args.func(args)
    except CdfbenchError as exc:
        print(f"cdfbench: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # a command without its own word on what it kept
        print("\ncdfbench: interrupted", file=sys.stderr)
        return 130
    finally:  # the command's workers and Dask clients, before the interpreter's exit
        from cdfbench.studies.piece_runner import close_pools

        close_pools()


def _terminated(signum, frame):
    """SIGTERM as Ctrl-C: the same line, the finished runs kept, the workers ended."""
    raise KeyboardInterrupt


__all__ = ["main", "make_parser"]


def _command() -> int:
    """``main()`` as a process: SIGTERM as Ctrl-C, and a reader that goes away (``| head``)
    ends the command quietly, as a Unix tool killed by SIGPIPE would (exit 141), not with a
    traceback and then another at exit when Python flushes the closed pipe."""
    import os
    import signal

    signal.signal(signal.SIGTERM, _terminated)
    try:
        try:
            code = main()
        except SystemExit as exc:  # argparse's --help and usage errors: flushed here too
            code = exc.code
        sys.stdout.flush()
    except BrokenPipeError:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 128 + signal.SIGPIPE
    return code


if __name__ == "__main__":
    sys.exit(_command())
