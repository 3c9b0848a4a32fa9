"""The results file: one tidy CSV row per run, with fixed, documented columns."""

from __future__ import annotations

import csv
import io
import math
import os
import sys
from pathlib import Path

import pandas as pd

from cdfbench.exceptions import ResultsError
from cdfbench.sim.metrics import OUTCOMES

# (name, dtype, unit, meaning); docs/results.md lists them (tests/test_grid.py checks it).
COLUMNS: list[tuple[str, str, str, str]] = [
    (
        "run_id",
        "str",
        "",
        "key of the cell: hash of scenario, controller and its parameters, solver, settings, "
        "seed, start and the cdfbench version",
    ),
    ("suite", "str", "", "suite name, or the scenario file's path"),
    ("scenario", "str", "", "scenario name"),
    (
        "scenario_hash",
        "str",
        "",
        "hash of the scenario's content: a changed scenario's rows "
        "are never pooled with the old ones",
    ),
    ("system", "str", "", "simulated system"),
    ("controller", "str", "", "controller registry name"),
    ("solver", "str", "", "QP solver, 'none' for controllers without a QP"),
    ("settings", "str", "", "solver settings preset"),
    ("seed", "int", "", "suite seed (random suites draw their fields from it)"),
    ("start_index", "int", "", "index of the initial state in the scenario"),
    ("initial_state", "str", "state units", "the initial state, as a list"),
    (
        "handover_radius",
        "float",
        "goal units",
        "the controller applied the LQR this close to "
        "the target (the scenario's handover_radius unless overridden; NaN: no hand-over)",
    ),
    ("body_radius", "float", "goal units", "the robot's body radius (collisions, clearance)"),
    (
        "status",
        "str",
        "",
        "reached | collision | stalled | timeout | diverged | error | not_applicable",
    ),
    ("success", "bool", "", "status == reached"),
    (
        "collided",
        "bool",
        "",
        "the path (the segment between two states, swept by the body) touched an obstacle",
    ),
    (
        "failure_cause",
        "str",
        "",
        "why a run that did not reach failed: collision, diverged, solver_failure, "
        "boundary_equilibrium, trap, infeasible_sliding, periodic_tail, creeping, "
        "moving_at_horizon, stopped_elsewhere (docs/study.md); empty if it reached, errored "
        "or did not apply",
    ),
    (
        "min_clearance",
        "float",
        "state units",
        "minimum signed distance from the path (every segment between two states) to the "
        "nearest obstacle surface, minus the body radius (negative inside)",
    ),
    (
        "mean_clearance",
        "float",
        "state units",
        "mean signed distance to the nearest obstacle surface",
    ),
    (
        "time_in_sensing",
        "float",
        "s",
        "time spent inside some sensing region (outside the obstacle)",
    ),
    ("time_to_goal", "float", "s", "time at which the goal tolerance was reached; NaN if never"),
    (
        "final_distance",
        "float",
        "state units",
        "distance from the last state to the target (goal coordinates)",
    ),
    (
        "path_length",
        "float",
        "state units",
        "length of the path in the goal coordinates (the plane for the car)",
    ),
    (
        "control_effort",
        "float",
        "input^2 s",
        "integral of ||u||^2 (the applied input; (v, omega) for the car)",
    ),
    ("max_abs_u", "float", "input units", "largest |u_i| applied"),
    ("smoothness", "float", "input^2", "sum of ||u_k - u_{k-1}||^2"),
    ("n_steps", "int", "", "control steps taken"),
    ("qp_steps", "int", "", "steps on which a QP was solved"),
    ("qp_infeasible_steps", "int", "", "steps whose QP was infeasible (the fallback ran)"),
    ("solver_failures", "int", "", "steps on which the solver failed on a feasible QP"),
    ("fallback_steps", "int", "", "steps whose control is not the QP's solution as posed"),
    (
        "uncontrolled_steps",
        "int",
        "",
        "steps with a constraint row the input cannot act on (L_g h = 0)",
    ),
    ("max_relaxation", "float", "row units", "largest slack the relaxed fallback needed"),
    (
        "max_violation",
        "float",
        "row units",
        "largest constraint violation of a returned QP solution (solver accuracy)",
    ),
    ("solve_time_median_us", "float", "us", "median time inside the solver per QP step"),
    ("solve_time_p95_us", "float", "us", "95th percentile of the solve time per QP step"),
    ("solve_time_max_us", "float", "us", "largest solve time of a QP step"),
    (
        "build_time_median_us",
        "float",
        "us",
        "median time to evaluate the density or barriers and build the QP",
    ),
    ("build_time_p95_us", "float", "us", "95th percentile of the build time"),
    ("wall_time_s", "float", "s", "wall-clock time of the whole run"),
    ("error_type", "str", "", "exception class of a run that ended in error"),
    ("error_msg", "str", "", "its message (or why the controller does not apply)"),
    ("params", "str", "", "controller parameters, JSON"),
    ("cdfbench_version", "str", "", "cdfbench version"),
    ("qpsolvers_version", "str", "", "qpsolvers version"),
    ("solver_version", "str", "", "version of the solver's Python package"),
    ("python", "str", "", "Python version"),
]
COLUMN_NAMES = [c[0] for c in COLUMNS]
OUTCOME_COLUMNS = ["run_id", "status", "collided", "n_steps", "qp_infeasible_steps"]
TIMING_COLUMNS = [c for c in COLUMN_NAMES if c.endswith("_us") or c == "wall_time_s"]
# what a rerun of the same cell must reproduce exactly: every column but the timings
REPRODUCIBLE_COLUMNS = [c for c in COLUMN_NAMES if c not in TIMING_COLUMNS]


def _format(value) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return "nan" if math.isnan(value) else repr(value)
    return str(value)


def format_row(row: dict) -> str:
    """One CSV line (with newline) in column order; missing values are empty."""
    buffer = io.StringIO()
    csv.writer(buffer, lineterminator="\n").writerow([_format(row.get(c)) for c in COLUMN_NAMES])
    return buffer.getvalue()


_TORN_SAID: set = set()  # results files whose torn last row this process has reported


class ResultsFile:
    """An append-only CSV: each finished run is one line, written and fsynced at once.

    A crash can only leave a torn last line; :meth:`read` drops it, so a resumed run never
    sees a corrupt row.
    """

    def __init__(self, path):
        self.path = Path(path)

    def read(self) -> pd.DataFrame:
        if not self.path.exists() or self.path.stat().st_size == 0:
            return pd.DataFrame(columns=COLUMN_NAMES)
        if self.path.is_dir():
            raise ResultsError(f"{self.path}: is a directory, not a results file")
        try:
            text = self.path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            raise ResultsError(f"{self.path}: is not a results file (not UTF-8 text)") from None
        lines = text.splitlines(keepends=True)
        if lines and not lines[-1].endswith("\n"):
            lines = lines[:-1]  # torn by a crash mid-write: said once, never used
            if self.path not in _TORN_SAID:
                _TORN_SAID.add(self.path)
                print(f"cdfbench: {self.path}: its last row was cut by a crash mid-write; it is "
                      "not used (a resume runs it again)", file=sys.stderr)  # fmt: skip
        if not lines or lines[0].rstrip("\n").split(",") != COLUMN_NAMES:
            raise ResultsError(
                f"{self.path} is not a results file of this cdfbench version (its columns "
                "differ): move it away, or run with --rerun, which sets it aside as "
                f"{self.path.name}.stale and starts a new one"
            )
        return checked_rows(self.path, lines, len(COLUMN_NAMES))

    def resume_ids(self) -> tuple[set[str], set[str]]:
        """(the runs a resume reuses, the runs it runs again): every row's but those that
        ended in error (a fault fixed since, a solver installed since), and those. A run
        run again gets a new row, which replaces the old one (:meth:`read` keeps the last)."""
        frame = self.read()
        error = frame["status"] == "error"
        return set(frame.loc[~error, "run_id"].astype(str)), set(
            frame.loc[error, "run_id"].astype(str)
        )

    def start(self, replace_stale: bool = False) -> None:
        """Create the file with its header, or drop a torn last line of an existing one.

        A file with other columns (another version's) is refused before any run starts,
        or, with ``replace_stale``, renamed to ``<name>.stale`` (never deleted).
        """
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.path.is_symlink():  # its appends would land wherever the link points
            raise ResultsError(
                f"{self.path} is a symbolic link (to {os.readlink(self.path)}): cdfbench "
                "writes results only into --out; copy the file there, or remove the link"
            )
        if self.path.exists() and self.path.stat().st_size > 0:
            with open(self.path) as fh:
                header = fh.readline().rstrip("\n").split(",")
            if header != COLUMN_NAMES:
                if not replace_stale:
                    self.read()  # raises the ResultsError that says what to do
                os.replace(self.path, self.path.with_name(self.path.name + ".stale"))
        if not self.path.exists() or self.path.stat().st_size == 0:
            self.path.write_text(",".join(COLUMN_NAMES) + "\n")
            return
        text = self.path.read_text()
        if not text.endswith("\n"):
            self.rewrite_text(text[: text.rfind("\n") + 1])

    def append(self, row: dict) -> None:
        line = format_row(row)
        with open(self.path, "a") as fh:
            fh.write(line)
            fh.flush()
            os.fsync(fh.fileno())

    def rewrite_text(self, text: str) -> None:
        tmp = self.path.with_suffix(self.path.suffix + ".tmp")
        tmp.write_text(text)
        os.replace(tmp, self.path)

    def rewrite(self, frame: pd.DataFrame) -> None:
        """Replace the file by ``frame`` (atomic: temporary file, then rename)."""
        lines = [",".join(COLUMN_NAMES) + "\n"]
        lines += [format_row(r) for r in frame.to_dict("records")]
        self.rewrite_text("".join(lines))


KNOWN_STATUSES = (*OUTCOMES, "not_applicable")  # every status a results row can hold


def damaged(path, frame: pd.DataFrame) -> None:
    """Refuse rows no run of cdfbench writes: a status it does not know (an edit, another
    tool's row) or no run id or status at all (a row cut short), naming the first."""
    status = frame["status"].astype(str)
    bad = ~status.isin(KNOWN_STATUSES) | frame["run_id"].isna() | frame["status"].isna()
    if bad.any():
        row = int(bad.to_numpy().argmax())
        raise ResultsError(
            f"{path} is damaged: its row {row + 1} has status {frame['status'].iloc[row]!r} and "
            f"run id {frame['run_id'].iloc[row]!r} ({int(bad.sum())} such rows; a status is "
            f"one of {', '.join(KNOWN_STATUSES)}): restore the file, or move it away and run "
            "again"
        )


def read_results(path) -> pd.DataFrame:
    return ResultsFile(path).read()


def checked_rows(path, lines: list[str], n_fields: int) -> pd.DataFrame:
    """The rows of a results file's ``lines`` (its header first; a torn last line already
    dropped), one row per run id (the last): refused if a row is not ``n_fields`` fields
    (more: pandas says which; fewer, a row cut mid-file, which pandas would fill with NaN),
    or has no run id, no status or one cdfbench does not write (:func:`damaged`)."""
    try:
        frame = pd.read_csv(io.StringIO("".join(lines)), dtype={"run_id": str},
                            keep_default_na=False, na_values=["nan", ""])  # fmt: skip
    except pd.errors.ParserError as exc:  # a row with more fields than the header
        raise ResultsError(f"{path} is damaged: {exc}") from None
    short = [n for n, fields in enumerate(csv.reader(lines[1:]), start=1)
             if len(fields) != n_fields]  # fmt: skip
    if short:
        raise ResultsError(
            f"{path} is damaged: its row {short[0]} has not the {n_fields} fields of the "
            f"header ({len(short)} such rows): restore the file, or move it away and run again"
        )
    damaged(path, frame)
    return frame.drop_duplicates("run_id", keep="last")


def read_any_results(path) -> pd.DataFrame:
    """A results file of any cdfbench version (``compare`` pairs runs across versions):
    its own columns, each row checked as :meth:`ResultsFile.read` checks them (every field
    of the header, a known status, a run id); a missing file is no rows, an empty one is
    refused."""
    path = Path(path)
    if not path.exists():
        return pd.DataFrame(columns=COLUMN_NAMES)
    if path.stat().st_size == 0:  # not "nothing paired": a file emptied or cut to nothing
        raise ResultsError(f"{path} is empty (not even its header): restore it, or run again")
    try:
        lines = path.read_text(encoding="utf-8").splitlines(keepends=True)
    except UnicodeDecodeError:
        raise ResultsError(f"{path}: is not a results file (not UTF-8 text)") from None
    if lines and not lines[-1].endswith("\n"):
        lines = lines[:-1]  # torn by a crash mid-write
    header = next(csv.reader(lines[:1]), [])
    if not {"run_id", "status"} <= set(header):
        raise ResultsError(f"{path} is not a results file (no run_id and status columns)")
    return checked_rows(path, lines, len(header))
