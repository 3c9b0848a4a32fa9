"""Frame invariance, measured: the same scenes rotated and reflected, run again.

A controller whose outcome depends on the frame the scene is written in measures its
frame, not its method. Every scene (obstacles, target, starts and the car's headings) is
mapped by each frame of :data:`FRAMES` and run by each controller variant; the spread of
outcome, time to goal and clearance over the frames is tabulated per variant. The symmetries
of the input box |u_i| <= u_max (rotations by multiples of 90 degrees, reflections) should
change nothing; other angles turn the box with the frame, so times may move, outcomes should
not.
"""

from __future__ import annotations

import dataclasses
import math
from functools import partial
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from cdfbench.bench import provenance
from cdfbench.controllers import make_controller
from cdfbench.exceptions import CdfbenchError
from cdfbench.model.obstacles import Ellipse, Sphere
from cdfbench.report.sections import write_section

if TYPE_CHECKING:
    from cdfbench.studies.piece_runner import Workers


def rotation(degrees: float) -> np.ndarray:
    a = math.radians(degrees)
    return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])


# frame name -> orthogonal map of the plane; the first group keeps the input box
BOX_FRAMES = {  # exact integer matrices: cos(90 deg) = 6e-17 would be a frame change too
    "rot90": np.array([[0.0, -1.0], [1.0, 0.0]]),
    "rot180": np.array([[-1.0, 0.0], [0.0, -1.0]]),
    "rot270": np.array([[0.0, 1.0], [-1.0, 0.0]]),
    "swap": np.array([[0.0, 1.0], [1.0, 0.0]]),
    "flip_x": np.diag([-1.0, 1.0]),
}
TURNED_FRAMES = {"rot30": rotation(30), "rot45": rotation(45)}
FRAMES = {"identity": np.eye(2), **BOX_FRAMES, **TURNED_FRAMES}

# label -> (controller, its parameters, heading-law parameters for the car)
VARIANTS = {
    "qp_cdf": ("qp_cdf", {}, {}),
    "qp_cdf, nominal on the first block": ("qp_cdf", {"nominal_blocks": "first"}, {}),
    "qp_cdf, no nominal (Algorithm 1)": ("qp_cdf", {"nominal": "none"}, {}),
    "qp_cdf, paper's heading law": ("qp_cdf", {}, {"speed": "paper"}),
    "clf_cbf_qp": ("clf_cbf_qp", {}, {}),
    "grad_rho": ("grad_rho", {}, {}),
}
SOLVERS = {"qp_cdf": "cdf_exact", "clf_cbf_qp": "cbf_exact", "grad_rho": None}


def _map_obstacle(ob, M):
    if isinstance(ob, Sphere):
        return Sphere(M @ ob.center, ob.radius, ob.sensing_radius, ob.dims)
    if isinstance(ob, Ellipse) and ob.center.size == 2:
        turn = math.atan2(M[1, 0], M[0, 0])
        angle = turn + ob.angle if np.linalg.det(M) > 0 else turn - ob.angle
        return Ellipse(M @ ob.center, ob.axes, angle, sensing_axes=ob.sensing_axes, dims=ob.dims)
    raise CdfbenchError(f"a frame change of {type(ob).__name__} is not defined")


def transform(scenario, M: np.ndarray, name: str):
    """``scenario`` in the frame M (orthogonal, 2 x 2): obstacles, target, starts; the car's
    and the bicycle's heading turn with the plane (a mirror also flips the steering)."""
    system = scenario.system
    if len(system.goal_dims) != 2:
        raise CdfbenchError(f"frame changes are defined for planar scenes, not {system.name}")
    states = []
    for x0 in scenario.initial_states:
        x = x0.copy()
        x[:2] = M @ x0[:2]
        if system.planar_model is not None:  # the car's, the bicycle's heading
            direction = M @ np.array([math.cos(x0[2]), math.sin(x0[2])])
            x[2] = math.atan2(direction[1], direction[0])
            if system.n_x > 3 and np.linalg.det(M) < 0:  # a mirror turns the wheels the
                x[3] = -x0[3]  # other way
        states.append(x)
    return dataclasses.replace(
        scenario,
        name=f"{scenario.name}@{name}",
        target=M @ scenario.target,
        initial_states=tuple(states),
        obstacles=tuple(_map_obstacle(ob, M) for ob in scenario.obstacles),
    )


def _variants_for(scenario) -> dict:
    car = scenario.system.planar_model is not None  # a heading law: its variants too
    return {k: v for k, v in VARIANTS.items() if car or not v[2]}


def frame_runs(scenarios, variants: dict | None = None, frames: dict | None = None, *,
               jobs: int | Workers = 1) -> pd.DataFrame:  # fmt: skip
    """One row per (scene, variant, frame, start): status, time_to_goal (s, NaN unless
    reached), min_clearance. Batched (:mod:`cdfbench.sim.batch`); the runs whose QP needed
    the one-at-a-time fallback are rerun one at a time. Each (scene, variant) is a task on
    ``jobs`` (a count, or a :class:`~cdfbench.studies.piece_runner.Workers`)."""
    from cdfbench.studies.piece_runner import run_pieces

    tasks = [
        (scene, label, variant, frames or FRAMES)
        for scene in scenarios
        for label, variant in (variants or _variants_for(scene)).items()
    ]
    rows = [row for task_rows in run_pieces(tasks, _variant_rows, jobs=jobs) for row in task_rows]
    return pd.DataFrame(rows)


def _variant_rows(task) -> list[dict]:
    """The rows of one (scene, variant) over every frame: :func:`frame_runs`' task."""
    from cdfbench.sim.runs import run_starts

    scene, label, (name, params, heading), frames = task
    rows = []
    for frame, M in frames.items():
        moved = transform(scene, M, frame)
        if heading:
            moved = dataclasses.replace(moved, heading={**moved.heading, **heading})
        solver = SOLVERS[name]
        X0 = np.array(moved.initial_states)
        runs, _, _ = run_starts(
            moved, partial(make_controller, name, moved, solver, **params), X0, batched=True
        )
        for i in range(len(X0)):
            rows.append(
                {
                    "scenario": scene.name,
                    "system": scene.system.name,
                    "variant": label,
                    "frame": frame,
                    "start_index": i,
                    "status": runs[i]["status"],
                    "time_to_goal": runs[i]["time_to_goal"],
                    "min_clearance": runs[i]["min_clearance"],
                }
            )
    return rows


def _spread(group: pd.DataFrame, frames) -> dict:
    """Over the starts of one (scene kind, variant): how the frames in ``frames`` differ
    from the identity frame."""
    changed, ttg_spreads, clear_spreads = 0, [], []
    for _, start in group.groupby(["scenario", "start_index"]):
        start = start.set_index("frame")
        ref = start.loc["identity"]
        these = start.loc[[f for f in frames if f in start.index]]
        changed += bool((these["status"] != ref["status"]).any())
        times = pd.concat([these["time_to_goal"], pd.Series([ref["time_to_goal"]])])
        if ref["status"] == "reached" and (these["status"] == "reached").all():
            ttg_spreads.append(float((times.max() - times.min()) / times.median()))
        clear = pd.concat([these["min_clearance"], pd.Series([ref["min_clearance"]])])
        clear_spreads.append(float(clear.max() - clear.min()))
    return {
        "changed": changed,
        "ttg_spread_max": max(ttg_spreads, default=math.nan),
        "ttg_spread_median": float(np.median(ttg_spreads)) if ttg_spreads else math.nan,
        "clearance_spread_max": max(clear_spreads, default=math.nan),
    }


def frame_spread(runs: pd.DataFrame) -> pd.DataFrame:
    """Per (scene kind, variant): starts, and for the box frames and the turned frames the
    starts whose outcome changed, the largest and median relative spread of time to goal
    (over the starts reached in every frame) and the largest clearance spread."""
    kind = runs["scenario"].str.replace(r"_s\d+_f\d+", "", regex=True)
    rows = []
    for (scene_kind, variant), group in runs.assign(kind=kind).groupby(
        ["kind", "variant"], sort=False
    ):
        starts = group.groupby(["scenario", "start_index"]).ngroups
        row = {"scenes": scene_kind, "variant": variant, "starts": starts}
        for prefix, frames in (("box", BOX_FRAMES), ("turned", TURNED_FRAMES)):
            row.update({f"{prefix}_{k}": v for k, v in _spread(group, frames).items()})
        rows.append(row)
    return pd.DataFrame(rows)


def frames_markdown(spread: pd.DataFrame, frames_seen: int = len(FRAMES)) -> str:
    def pct(v):
        return "-" if not np.isfinite(v) else f"{v:.2e}" if v < 1e-3 else f"{v:.1%}"

    lines = [
        "| scenes | variant | starts | outcome changed: box frames | turned frames | "
        "time-to-goal spread, box: max | turned: median | max | clearance spread, box: max |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in spread.to_dict("records"):
        lines.append(
            f"| {r['scenes']} | {r['variant']} | {r['starts']} | {r['box_changed']} | "
            f"{r['turned_changed']} | {pct(r['box_ttg_spread_max'])} | "
            f"{pct(r['turned_ttg_spread_median'])} | {pct(r['turned_ttg_spread_max'])} | "
            f"{r['box_clearance_spread_max']:.2g} |"
        )
    return "\n".join(lines)


def frame_scenarios(seed: int = 0, n_fields: int = 4, n_starts: int = 6) -> list:
    """The scenes of the default frame study: random fields for the single integrator and
    the car (facing the goal and at random headings)."""
    from cdfbench.bench.suites.random_obstacles import random_scenarios

    return random_scenarios(seed, n_fields=n_fields, n_starts=n_starts)


def write_frames(results_dir, reports_dir, scenarios=None, *, jobs: int | Workers = 1) -> str:
    """Run the frame study on ``jobs``; write ``results_dir/frames.csv`` and
    ``reports_dir/frames.md`` and return the markdown."""
    from pathlib import Path

    runs = frame_runs(scenarios if scenarios is not None else frame_scenarios(), jobs=jobs)
    Path(results_dir).mkdir(parents=True, exist_ok=True)
    runs.to_csv(Path(results_dir) / "frames.csv", index=False)
    provenance.record(Path(results_dir) / "frames.csv")
    spread = frame_spread(runs)
    text = frames_markdown(spread)
    write_section(Path(reports_dir) / "frames.md", FRAMES_INTRO + "\n\n" + text,
                  title="Frame invariance", summary="", place="grid", order=30)  # fmt: skip
    return text


FRAMES_INTRO = (
    "The scenes of `results/frames.csv` (random fields of the random suite) "
    "rotated by 90, 180 and 270 degrees, swapped and reflected (the input box's "
    "symmetries: box frames), and rotated by 30 and 45 degrees (turned frames: the "
    "scene turns, the input box |u_i| <= u_max stays), each start run by every "
    "variant (batched; a variant that reached from no start shows no spread). Per "
    "variant: the starts whose outcome differs from the unmoved scene's in any "
    "frame of the group, the relative spread (max - min) / median of time to goal "
    "over the starts reached in every frame, and the largest spread of clearance."
)
