"""The command line's value types (argparse ``type=`` callables) and the option
sets several commands share."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import pandas as pd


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


def _whole_numbers_in(text: str, low: int, high: int) -> list[int] | None:
    """The comma-separated whole numbers of ``text`` if there is one and each is in
    low..high, else None."""
    parts = _csv(text)
    if not parts or not all(p.isdigit() and low <= int(p) <= high for p in parts):
        return None
    return [int(p) for p in parts]


def _dims(text: str) -> str:
    """An argparse type for the scaling family's dimensions: integers in 2..10, no repeats."""
    numbers = _whole_numbers_in(text, 2, 10)
    if numbers is None:
        raise argparse.ArgumentTypeError(
            f"expected dimensions in 2..10, e.g. 2,3,5,10, got {text!r}"
        )
    if len(set(numbers)) < len(numbers):
        raise argparse.ArgumentTypeError(f"a dimension is repeated in {text!r}")
    return text


def _seeds(text: str) -> list[int]:
    """'3' -> [3]; '0:4' -> [0, 1, 2, 3]; '1,5' -> [1, 5]."""
    try:
        if ":" in text:
            lo, hi = text.split(":")
            if int(hi) - int(lo) > MAX_COUNT:  # before the list is built
                raise argparse.ArgumentTypeError(
                    f"at most {MAX_COUNT:,} seeds (decision H15), got {text!r}"
                )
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
    for part in ("results", "reports"):  # where the commands write inside it
        if (path / part).exists() and not (path / part).is_dir():
            raise argparse.ArgumentTypeError(
                f"{text!r} holds a file named {part!r} where its {part} directory goes"
            )
    return _writable_from(text, path.absolute())


def _out_file(text: str) -> str:
    """An argparse type for an output file: not a directory, in a writable place."""
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is a directory; give a file name")
    return _writable_from(text, path.absolute().parent)


# the stated limits of the counts a user types (decision H15): checked before anything is
# built, so a typo is a message, not minutes of silence or an out-of-memory kill
MAX_COUNT = 10_000  # fields, starts, seeds, jobs, a tuning budget
MAX_RESOLUTION = 1_000  # grid points per axis of a map: a million starts


def _whole_number(minimum: int, maximum: int | None = None):
    """An argparse type: a whole number >= ``minimum`` (and <= ``maximum``); argparse
    turns the error into exit 2."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = minimum - 1
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be a whole number >= {minimum}, got {text!r}")
        if maximum is not None and value > maximum:
            raise argparse.ArgumentTypeError(
                f"must be at most {maximum:,} (decision H15), got {text!r}"
            )
        return value

    return parse


_seed = _whole_number(0)  # numpy's generators take no other seeds
_positive_int = _whole_number(1, MAX_COUNT)
_resolution = _whole_number(2, MAX_RESOLUTION)


def run_rows(paths) -> pd.DataFrame:
    """The status column (and the error columns, where a table has them) of the run tables
    at ``paths`` that exist: what a command's exit status counts."""
    import pandas as pd

    wanted = ("status", "error_type", "error_msg")
    frames = [pd.read_csv(path, usecols=lambda column: column in wanted)
              for path in paths if Path(path).exists()]  # fmt: skip
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame({"status": []})


def exit_for_errors(runs, what: str, allow_errors: bool, listed_in: str = "") -> int:
    """1, with one line saying how many of ``runs`` (rows with a status, as a results file
    or :func:`run_rows` gives them) ended in error and the first one's error where the rows
    have it, unless none did or ``--allow-errors``; else 0."""
    errors = runs[runs["status"] == "error"]
    if errors.empty or allow_errors:
        return 0
    ran = int((runs["status"] != "not_applicable").sum())
    first = errors.iloc[0]
    where = f"; {listed_in} lists them" if listed_in else ""
    if "error_type" in errors.columns:
        where = f" (the first: {first['error_type']}: {first['error_msg']}{where})"
    print(
        f"cdfbench: {len(errors)} of {ran} {what} ended in error{where}; --allow-errors "
        "accepts them with exit status 0",
        file=sys.stderr,
    )
    return 1


def _allow_errors_option(parser) -> None:
    """``--allow-errors``, which :func:`exit_for_errors` reads."""
    parser.add_argument(
        "--allow-errors",
        action="store_true",
        help="exit 0 even if runs ended in error (default: exit 1 and say how many)",
    )


def _figure_options(parser) -> None:
    parser.add_argument(
        "--format", type=_formats, default=["png"], help="figure formats, e.g. png,svg"
    )
    parser.add_argument("--dpi", type=_dpi, default=150, help="resolution of raster figures")


def _executor_options(parser, *, jobs_help: str = "worker processes") -> None:
    """``--jobs``, ``--executor`` and ``--scheduler``: where the command's work runs, the
    same three options on every command that runs pieces (decision P11)."""
    parser.add_argument("--jobs", type=_positive_int, default=os.cpu_count() or 1, help=jobs_help)
    parser.add_argument(
        "--executor",
        default="processes",
        choices=["serial", "processes", "dask"],
        help="where the work runs (processes with --jobs 1: in this process; dask: a local "
        "cluster of --jobs workers; docs/cluster.md)",
    )
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run on an existing dask.distributed scheduler (implies dask; its workers must "
        "see the output directory)",
    )


def _workers(args):
    """The :class:`~cdfbench.studies.piece_runner.Workers` of :func:`_executor_options`."""
    from cdfbench.studies.piece_runner import Workers

    return Workers(args.jobs, args.executor, args.scheduler)  # Workers.of: a scheduler is dask


def _tuned_run_options(parser) -> None:
    """The options robustness and scene-classes share, in their order: where the
    parameters come from, where they run, rerun, out, progress and figures."""
    which = parser.add_mutually_exclusive_group()
    which.add_argument(
        "--tuned",
        type=_in_file,
        help="tuned parameters (a tuned.toml); None: results/tuned.toml if the study wrote it",
    )
    which.add_argument("--defaults", action="store_true", help="every controller's defaults")
    _executor_options(parser)
    parser.add_argument("--rerun", action="store_true", help="run every piece again")
    parser.add_argument("--out", type=_out_dir, help="write DIR/results and DIR/reports instead")
    parser.add_argument("--no-progress", action="store_true")
    _figure_options(parser)
    _allow_errors_option(parser)
