"""The studies' piece store: a piece (one controller and parameter set on a list of scenes)
is stored under a key of its content (the scenes, the controller, its parameters, the
cdfbench version and the code's fingerprint), so a study resumes after it is stopped and a
changed one never mixes with old pieces; pieces run on the command's workers
(:mod:`cdfbench.studies.piece_runner`) in chunks sized for a cluster. The study, robustness,
the scene classes and the n-D scaling all store and run their pieces here."""

from __future__ import annotations

import functools
import hashlib
import json
import math
import os
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
import pandas as pd

from cdfbench._version import __version__
from cdfbench.exceptions import CdfbenchError
from cdfbench.jit_cache import code_fingerprint
from cdfbench.sim.metrics import OUTCOMES, RUN_METRICS

if TYPE_CHECKING:
    from cdfbench.studies.piece_runner import Workers

EVAL_CHUNK = 10  # evaluation scenes per piece: tasks sized for a cluster (decision P11)


class StudyOutput(NamedTuple):
    """What a study command wrote: its report section and the run tables behind it (the
    command's exit status counts their error rows)."""

    report: Path
    runs: list[Path]


def run_scene(scene, name: str, params: dict, *, fast: bool = True) -> pd.DataFrame:
    """Every start of ``scene`` under controller ``name`` with ``params``: one row per
    start (the metrics of :data:`~cdfbench.sim.metrics.RUN_METRICS`), and the scene's
    compute time per step (in this process: the studies spread whole pieces over the
    command's workers; CPU time for the batch, decision P9)."""
    from cdfbench.controllers import make_controller
    from cdfbench.sim.runs import run_starts
    from cdfbench.studies.basins import default_solver, runs_batched

    solver = default_solver(name, fast, scene)
    rows, seconds, steps = run_starts(
        scene,
        lambda: make_controller(name, scene, solver=solver, **params),
        scene.initial_states,
        batched=fast and runs_batched(name, solver, scene),
    )
    frame = pd.DataFrame(rows)
    frame.insert(0, "start", np.arange(len(rows)))
    frame["solver"] = solver or "none"
    frame["step_time_us"] = 1e6 * seconds / steps if steps else math.nan
    return frame


class PartStore:
    """Finished pieces of a study by content key, so reruns resume and never mix."""

    def __init__(self, directory: Path):
        self.directory = directory

    @staticmethod
    def key(scenes, name: str, params: dict, fast: bool) -> str:
        text = json.dumps(
            {
                "version": __version__,
                "code": code_fingerprint(),
                "scenes": [s.fingerprint() for s in scenes],
                "controller": name,
                "params": params,
                "fast": fast,
            },
            sort_keys=True,
        )
        return hashlib.sha256(text.encode()).hexdigest()[:20]

    def get(self, key: str, scenes: Sequence = ()) -> pd.DataFrame | None:
        """The stored piece, or None: none stored, or one that is not whole (checked against
        ``scenes``: a row per (scene, start) in order, every run column, known statuses).
        A damaged piece (a cut file, an edited row) is said on stderr and run again, never
        used: it would change the study's findings without a word."""
        path = self.directory / f"{key}.csv"
        if not path.exists():
            return None
        try:
            frame = pd.read_csv(path)
            problem = piece_problem(frame, scenes)
        except (OSError, ValueError, pd.errors.ParserError) as exc:  # EmptyDataError too
            problem = f"unreadable ({type(exc).__name__}: {exc})"
        if problem is None:
            return frame
        print(f"cdfbench: the stored piece {path} is damaged ({problem}): running it again",
              file=sys.stderr)  # fmt: skip
        return None

    def put(self, key: str, frame: pd.DataFrame) -> None:
        """Write atomically under a temporary name of its own: two workers computing the
        same piece (a tuned choice that is the defaults) each replace it whole."""
        self.directory.mkdir(parents=True, exist_ok=True)
        handle, tmp = tempfile.mkstemp(suffix=".csv.tmp", prefix=f"{key}.", dir=self.directory)
        os.close(handle)
        frame.to_csv(tmp, index=False)
        os.replace(tmp, self.directory / f"{key}.csv")


PIECE_COLUMNS = ("scene", "field", "start", *RUN_METRICS, "solver", "step_time_us")


def piece_problem(frame: pd.DataFrame, scenes: Sequence) -> str | None:
    """What is wrong with a stored piece of ``scenes`` (None: nothing)."""
    missing = [c for c in PIECE_COLUMNS if c not in frame.columns]
    if missing:
        return f"no column {', '.join(missing)}"
    if scenes:
        expected = [(s.name, f, i) for f, s in enumerate(scenes)
                    for i in range(len(s.initial_states))]  # fmt: skip
        if len(frame) != len(expected):
            return f"{len(frame)} rows for {len(expected)} runs"
        found = zip(frame["scene"].astype(str), frame["field"], frame["start"])
        if any((s, int(f), int(i)) != e for (s, f, i), e in zip(found, expected)):
            return "rows of other scenes or starts"
    unknown = sorted(set(frame["status"].astype(str)) - set(OUTCOMES))
    if unknown:
        return f"unknown status {', '.join(unknown[:3])}"
    return None


def chunks(scenes: Sequence) -> list[list]:
    """``scenes`` in pieces of :data:`EVAL_CHUNK`: an evaluation of 500 fields is 50 tasks
    a cluster can spread, not one."""
    return [list(scenes[i : i + EVAL_CHUNK]) for i in range(0, len(scenes), EVAL_CHUNK)]


def joined(frames: Sequence[pd.DataFrame]) -> pd.DataFrame:
    """The runs of :func:`chunks`' pieces as one piece's: each chunk's ``field`` index
    moved on by the scenes before it."""
    moved = [frame.assign(field=frame["field"] + k * EVAL_CHUNK) for k, frame in enumerate(frames)]
    return pd.concat(moved, ignore_index=True)


def run_piece(scenes, name, params, store: PartStore, *, fast=True, refresh=False,
              also=()) -> pd.DataFrame:  # fmt: skip
    """One controller and parameter set on a list of scenes (stored, or run and stored).
    ``refresh`` runs it again; ``also``: other stores a stored piece may come from (read
    only: the key is of the content, so a piece is the same wherever it was stored)."""
    key = store.key(scenes, name, params, fast)
    frame = None
    if not refresh:
        frame = next((f for s in (store, *also) if (f := s.get(key, scenes)) is not None), None)
    if frame is None:
        parts = []
        for index, scene in enumerate(scenes):
            part = run_scene(scene, name, params, fast=fast)
            part.insert(0, "scene", scene.name)
            part.insert(1, "field", index)
            parts.append(part)
        frame = pd.concat(parts, ignore_index=True)
        store.put(key, frame)
    frame["status"] = frame["status"].astype(str)
    return frame


def stored_piece(directory: Path, fast: bool, piece, *, code: str | None = None,
                 refresh: bool = False, also: Sequence[Path] = ()) -> pd.DataFrame:  # fmt: skip
    """:func:`run_piece` of a :class:`~cdfbench.studies.piece_runner.Piece` in the store at
    ``directory`` (``also``: the directories of stores it may be read from), its
    one-at-a-time runs in this process (a worker's). ``code``: the command's
    :func:`code_fingerprint`; a worker whose sources differ (another checkout on a cluster
    node, a file edited since the command started) refuses the piece."""
    if code is not None and code != code_fingerprint():
        raise CdfbenchError(
            f"a worker runs other code than the command (sources {code_fingerprint()} against "
            f"{code}): install the same cdfbench checkout on every worker (docs/cluster.md)"
        )
    return run_piece(piece.scenes, piece.controller, piece.params, PartStore(directory),
                     fast=fast, refresh=refresh,
                     also=tuple(PartStore(d) for d in also))  # fmt: skip


def run_stored(pieces, store: PartStore, *, jobs: int | Workers = 1, refresh: bool = False,
               also: Sequence[PartStore] = (), progress: bool = True) -> list:  # fmt: skip
    """Every :class:`~cdfbench.studies.piece_runner.Piece`, in order, through ``jobs``
    workers, each read from ``store`` (or ``also``) or run and written there, in
    :func:`chunks` of its scenes (tasks sized for a cluster, rejoined); a progress bar of
    the chunks."""
    from tqdm import tqdm

    from cdfbench.studies.piece_runner import Piece, run_pieces

    split = [chunks(piece.scenes) for piece in pieces]
    asked = [Piece(part, p.controller, p.params) for p, parts in zip(pieces, split)
             for part in parts]  # fmt: skip
    # the same content asked twice (robustness's tuned and default settings of a controller
    # whose choice is its defaults) runs once
    keys = [PartStore.key(p.scenes, p.controller, p.params, True) for p in asked]
    unique: dict[str, Piece] = {}
    for key, piece in zip(keys, asked):
        unique.setdefault(key, piece)
    order = {key: n for n, key in enumerate(unique)}
    pieces = list(unique.values())

    run = functools.partial(stored_piece, store.directory, True, code=code_fingerprint(),
                            refresh=refresh,
                            also=tuple(s.directory for s in also))  # fmt: skip
    bar = tqdm(total=len(pieces), unit="piece", disable=not progress, file=sys.stderr)
    try:
        frames = run_pieces(pieces, run, jobs=jobs, on_piece=bar.update)
    finally:
        bar.close()
    done = iter(frames[order[key]] for key in keys)  # joined copies: each answer its own
    return [joined([next(done) for _ in parts]) for parts in split]


__all__ = [
    "EVAL_CHUNK",
    "PartStore",
    "run_piece",
    "run_scene",
    "run_stored",
    "stored_piece",
]
