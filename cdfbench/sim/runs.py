"""Every start of a scene under one controller, as rows of :data:`~cdfbench.sim.metrics
.RUN_METRICS`: batched where the compiled loop covers the law, one at a time for the rest
and for the starts the loop hands over. The one place the two paths meet."""

from __future__ import annotations

import math
import sys
import time

import numpy as np

from cdfbench.sim.metrics import RUN_METRICS, batch_rows, run_row

_SAID: set[tuple[str, str]] = set()  # (controller, error) pairs this process has reported


def run_one(scenario, controller, x0, index: int) -> dict:
    """One start on the one-at-a-time path: its row and its wall time (``wall_time_s``).
    ``index`` picks the perturbation's streams, as the batch's start index does.

    An exception the rollout lets through (a controller's own bug: a ValueError in its
    ``control``) ends this run as an "error" row, as the grid records it, not the study;
    the first of each kind is said on stderr, as the rows carry no message."""
    from cdfbench.sim.rollout import rollout

    start = time.perf_counter()
    try:
        traj = rollout(scenario, controller, x0, start_index=index)
    except Exception as exc:
        said = (getattr(controller, "name", type(controller).__name__), type(exc).__name__)
        if said not in _SAID:
            _SAID.add(said)
            print(f"cdfbench: {said[0]} on {scenario.name}, start {index}: {said[1]}: {exc} "
                  "(an error row; no more of this kind are said)", file=sys.stderr)  # fmt: skip
        return {k: math.nan for k in RUN_METRICS} | {
            "status": "error", "n_steps": 0, "wall_time_s": time.perf_counter() - start,
        }  # fmt: skip
    return run_row(traj, scenario)


def run_starts(scenario, make_controller, states, *, batched: bool, indices=None,
               one_at_a_time=None) -> tuple[list[dict], float, int]:  # fmt: skip
    """Rows of every state of ``states`` (B, n_x) under controllers from
    ``make_controller()`` (a fresh one per call), with the compute time and steps they took.

    ``batched``: try the compiled loop first (the caller knows whether it covers this
    controller and solver); the starts it hands over run one at a time, and all of them
    where the controller has no compiled law for this scene. ``indices``: each
    start's index for the perturbation's streams (default 0 .. B-1).
    ``one_at_a_time(positions)``: the rows of those positions of ``states`` (each with its
    ``wall_time_s``, as :func:`run_one` gives them) run elsewhere, on a pool; default here.

    Returns ``(rows, seconds, steps)``: the batch's CPU time (which a busy core does not
    inflate) plus each one-at-a-time run's wall time, and the steps of all of them."""
    from cdfbench.sim.batch import HAND_OVER, NotBatched, rollout_batch

    states = np.asarray(states, dtype=float)
    indices = np.arange(len(states)) if indices is None else np.asarray(indices)
    rows: list[dict] = [{} for _ in states]
    seconds, steps, todo = 0.0, 0, list(range(len(states)))
    out = None
    if batched and len(states):
        try:
            out = rollout_batch(scenario, states, make_controller(), start_indices=indices)
        except NotBatched:  # no compiled law here (QP-CDF's rows on a system without a code)
            pass
    if out is not None:
        rows = batch_rows(out, scenario)
        seconds, steps = out["cpu_time_s"], int(out["n_steps"].sum())
        todo = [i for i in todo if out["status"][i] == HAND_OVER]
    if one_at_a_time is None:
        found = [run_one(scenario, make_controller(), states[i], int(indices[i])) for i in todo]
    else:
        found = one_at_a_time(todo)
    for i, row in zip(todo, found):
        seconds += row.pop("wall_time_s")
        steps += int(row["n_steps"])
        rows[i] = row
    return rows, seconds, steps
