"""Robustness: the study's scenes run again under measurement noise, disturbance, model
error, a slower or later controller, and other integration steps and schemes.

Every controller meets the same perturbation on the same start (the streams of
:class:`~cdfbench.model.perturbation.Perturbation` are keyed by scene and start), so each
level is a paired comparison, and a larger sigma scales the same draws. A level of 0
noise or disturbance, gain 1, and the default dt and period is the nominal scene itself
(a test shows the runs are bit-identical), so the sweep's first level is the study's run.
Finished pieces are stored by content key under ``results/robustness/parts/``: an
interrupted sweep resumes, and a changed one never mixes with old pieces.
"""

from __future__ import annotations

import itertools
import json
import math
import sys
import time
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from cdfbench.bench import provenance
from cdfbench.exceptions import CdfbenchError, ScenarioError, did_you_mean
from cdfbench.studies.pieces import StudyOutput

if TYPE_CHECKING:
    from cdfbench.studies.piece_runner import Workers

PARAMETERS = {
    "measurement_noise.sigma": "Gaussian noise on the state the controller sees: its standard "
    "deviation, every component",
    "measurement_noise.bound": "uniform noise on [-b, b], every component",
    "disturbance.sigma": "Gaussian d in x' = f + g u + d, drawn each step and held over it",
    "disturbance.bound": "uniform d on [-b, b], each step",
    "disturbance.bias": "a constant d, every component",
    "model_error.damping": "the controller's damping over the plant's (Duffing)",
    "model_error.input_gain": "the plant applies this times the commanded input",
    "control_period": "s between control updates, the input held in between",
    "control_delay": "s from a control's computation to its application",
    "dt": "the integration step, s (the horizon kept)",
    "integrator": "'euler' or 'rk4'",
}
DEFAULT_CONTROLLERS = ("qp_cdf", "clf_cbf_qp", "apf")
# the default run's sweeps, on the study's single-integrator evaluation scenes
DEFAULT_SWEEPS = (
    {"measurement_noise.sigma": [0.0, 0.005, 0.01, 0.02, 0.03, 0.05, 0.1]},
    {"dt": [0.005, 0.01, 0.02, 0.05]},
)
QUICK_SWEEPS = ({"measurement_noise.sigma": [0.0, 0.05]},)
RUN_COLUMNS = ("status", "time_to_goal", "min_clearance", "path_length", "control_effort",
               "n_steps", "step_time_us", "solver")  # fmt: skip


def _stderr(message: str) -> None:
    print(f"cdfbench: {message}", file=sys.stderr)


def check_sweep(params: dict) -> None:
    """One or two known parameters, numbers for all but the integrator."""
    if not 1 <= len(params) <= 2:
        raise CdfbenchError("robustness sweeps one or two parameters at a time")
    for name, values in params.items():
        if name not in PARAMETERS:
            raise CdfbenchError(
                f"robustness has no parameter '{name}'{did_you_mean(name, PARAMETERS)}; "
                f"known: {', '.join(PARAMETERS)}"
            )
        for value in values:
            if name == "integrator":
                if value not in ("euler", "rk4"):
                    raise CdfbenchError(f"integrator must be 'euler' or 'rk4', got {value!r}")
            elif isinstance(value, str) or not math.isfinite(value):
                raise CdfbenchError(f"{name} takes numbers, got {value!r}")
        seen = [v if isinstance(v, str) else float(v) for v in values]
        if len(set(seen)) != len(seen):  # a repeated level would pair a start with itself
            raise CdfbenchError(f"{name} repeats a value: {', '.join(map(str, values))}")
    kinds = [n.split(".")[0] for n in params if "." in n]
    if len(kinds) != len(set(kinds)):
        raise CdfbenchError(f"{' and '.join(params)} set the same perturbation: sweep one")


def perturbed(scene, setting: dict, seed: int = 0):
    """``scene`` under ``setting`` ({parameter: value}); a zero level leaves that
    perturbation off (the same run, shown bit-identical by the tests)."""
    kwargs: dict = {}
    scene_kwargs: dict = {}
    for name, value in setting.items():
        table, _, key = name.partition(".")
        if table == "measurement_noise" and value != 0:
            kind = "gaussian" if key == "sigma" else "uniform"
            kwargs |= {"noise": kind, "noise_scale": float(value)}
        elif table == "disturbance" and value != 0:
            kind = {"sigma": "gaussian", "bound": "uniform", "bias": "bias"}[key]
            kwargs |= {"disturbance": kind, "disturbance_scale": float(value)}
        elif table == "model_error":
            kwargs[key] = float(value)
        elif name in ("control_period", "control_delay"):
            kwargs[name] = float(value)
        elif name in ("dt", "integrator"):
            scene_kwargs[name] = float(value) if name == "dt" else value
    perturbation = replace(scene.perturbation, **kwargs)
    if perturbation.noise != "none" or perturbation.disturbance != "none":
        perturbation = replace(perturbation, seed=seed)  # only random draws need a seed
    return replace(scene, perturbation=perturbation, **scene_kwargs)


def robustness_scenes(suite: str, seed: int, fields: int | None, starts: int | None):
    """The scenes of ``suite``: a study system's evaluation scenes (the study's sizes,
    unless ``fields``/``starts`` are given) or a named suite's (its seeded generator)."""
    from cdfbench.bench.suites import SEEDED, SUITES, suite_scenarios
    from cdfbench.studies.study import DEFAULT_SIZE, study_scenes, study_systems, system_size

    systems = study_systems()
    if suite in systems:
        size = system_size(suite, DEFAULT_SIZE)
        return study_scenes(suite, seed, fields or size.fields, starts or size.starts)
    if suite not in SUITES:
        known = [*systems, *sorted(SUITES)]
        raise CdfbenchError(
            f"robustness has no suite '{suite}'{did_you_mean(suite, known)}; the study's "
            f"systems ({', '.join(systems)}) or a suite ({', '.join(sorted(SUITES))})"
        )
    options = {}
    if suite in SEEDED:
        options = {k: v for k, v in (("n_fields", fields), ("n_starts", starts)) if v}
    return suite_scenarios(suite, seed, **options)


def load_tuned(path: Path | None, system: str) -> dict:
    """{controller: parameters} of ``system`` in a tuned.toml ({} without one); a controller
    with the time term that the file does not name gets its frozen parent's (the pair then
    differs by the term alone, decision H23)."""
    if path is None or not path.exists():
        return {}
    try:
        chosen = tomllib.loads(path.read_text()).get(system, {})
    except tomllib.TOMLDecodeError as exc:
        raise CdfbenchError(f"{path}: not a tuned-parameters file: {exc}") from None
    from cdfbench.controllers.registry import CONTROLLERS

    for name, cls in CONTROLLERS.items():
        parent = cls.spec.time_term_of
        if parent in chosen and name not in chosen:
            chosen[name] = dict(chosen[parent])
    return chosen


def tuned_parameters(results: Path, tuned, system: str) -> tuple[dict, str]:
    """(parameters by controller, where they came from) for ``tuned``: True reads
    ``results/tuned.toml`` if the study wrote it, a path that file (which must exist),
    False or None nothing (the defaults)."""
    path = results / "tuned.toml" if tuned is True else (Path(tuned) if tuned else None)
    if path is not None and tuned is not True and not path.exists():
        raise CdfbenchError(f"--tuned {path}: no such file")
    chosen = load_tuned(path, system)
    return chosen, (f"{path} [{system}]" if chosen else "their defaults")


def piece_rows(runs: pd.DataFrame, name: str, values: dict, level: dict) -> pd.DataFrame:
    """One controller's ``runs`` (a stored piece), one row per start: the controller, the
    ``level`` columns, the run columns and its parameters."""
    runs = runs[["scene", "field", "start", *RUN_COLUMNS]].copy()
    runs.insert(0, "controller", name)
    for index, (key, value) in enumerate(level.items()):
        runs.insert(1 + index, key, value)
    runs["params"] = json.dumps(values, sort_keys=True)
    return runs


def write_runs(frame: pd.DataFrame, suite: str, cluster, path: Path) -> Path:
    """``frame`` with the columns the tables read (suite, success, collided, depth, and
    ``cluster``: what the intervals resample), written atomically to ``path``."""
    frame.insert(0, "suite", suite)
    frame["success"] = frame["status"] == "reached"
    frame["collided"] = frame["status"] == "collision"
    # how far the body got in: the clearance of the step that touched (<= one step's travel)
    frame["depth"] = np.where(frame["collided"], np.maximum(0.0, -frame["min_clearance"]), 0.0)
    frame["cluster"] = frame[cluster] if isinstance(cluster, str) else cluster
    tmp = path.with_suffix(".csv.tmp")
    frame.to_csv(tmp, index=False)
    tmp.replace(path)
    provenance.record(path)
    return path


def run_robustness(
    out: str | Path | None = None,
    *,
    suite: str = "single_integrator",
    params: dict,
    controllers: Sequence[str] = DEFAULT_CONTROLLERS,
    seed: int | None = None,
    fields: int | None = None,
    starts: int | None = None,
    noise_seed: int = 0,
    tuned: str | Path | None | bool = True,
    jobs: int | Workers = 1,
    rerun: bool = False,
    progress: bool = True,
    log: Callable[[str], None] = _stderr,
) -> tuple[pd.DataFrame, Path]:
    """Every controller on every level of ``params`` ({name: [values]}, one or two names).

    ``tuned``: True reads ``out/results/tuned.toml`` when it exists (the study's choice on
    its training seed), a path reads that file, False or None runs the defaults. Returns
    the runs (one row per controller, level and start) and the CSV they are written to,
    ``out/results/robustness/<suite>__<names>.csv``."""

    from cdfbench.controllers import is_applicable, make_controller
    from cdfbench.controllers.registry import controller_class
    from cdfbench.studies.basins import default_solver
    from cdfbench.studies.piece_runner import Piece
    from cdfbench.studies.pieces import PartStore, run_stored
    from cdfbench.studies.study import EVAL_SEED

    check_sweep(params)
    for name in controllers:
        controller_class(name)  # UnknownName, with a did-you-mean
    results = Path(out) / "results" if out else Path("results")
    scenes = robustness_scenes(suite, EVAL_SEED if seed is None else seed, fields, starts)
    system = _system_of(suite, scenes)
    chosen, where = tuned_parameters(results, tuned, system)
    names = list(params)
    combos = [dict(zip(names, values)) for values in itertools.product(*params.values())]
    for combo in combos:  # every level is valid for these scenes, before anything runs
        try:
            perturbed(scenes[0], combo, noise_seed)
        except ScenarioError as exc:
            reason = str(exc).removeprefix(f"scenario '{scenes[0].name}': ")
            raise CdfbenchError(f"{_label(combo)} on {suite}: {reason}") from None
    applicable = [c for c in controllers if is_applicable(c, scenes[0])]
    if not applicable:
        raise CdfbenchError(f"none of {', '.join(controllers)} applies to {suite}")
    for combo in combos:  # and every controller takes every level (e.g. a hold its guard allows)
        scene = perturbed(scenes[0], combo, noise_seed)
        for name in applicable:
            try:
                controller = make_controller(name, scene, solver=default_solver(name, True, scene),
                                             **chosen.get(name, {}))  # fmt: skip
                controller.reset(scene.as_modelled())
            except CdfbenchError as exc:
                raise CdfbenchError(f"{_label(combo)}: {name}: {exc}") from None
    log(
        f"robustness: {suite}, {len(scenes)} scenes x {len(scenes[0].initial_states)} starts, "
        f"{len(combos)} levels of {' x '.join(names)}, controllers "
        f"{', '.join(applicable)} with the parameters of {where}"
    )
    store = PartStore(results / "robustness" / "parts")
    study_store = PartStore(results / "study" / "parts")  # the nominal level's pieces
    # the tuned and the default setting of every controller (decision V3: a tuning that
    # buys speed with margin shows here); without tuned parameters, the defaults alone
    settings = ("tuned", "defaults") if chosen else ("defaults",)
    clock = time.perf_counter()
    pieces, labels = [], []  # what each piece runs, and its rows' columns
    for combo in combos:
        level = [perturbed(s, combo, noise_seed) for s in scenes]
        for name in applicable:
            for setting in settings:
                values = dict(chosen.get(name, {})) if setting == "tuned" else {}
                pieces.append(Piece(level, name, values))
                labels.append((name, values, {**combo, "setting": setting}))
    done = run_stored(pieces, store, jobs=jobs, refresh=rerun, also=(study_store,),
                      progress=progress)  # fmt: skip
    frames = [piece_rows(runs, *label) for runs, label in zip(done, labels)]
    frame = pd.concat(frames, ignore_index=True)
    directory = results / "robustness"
    directory.mkdir(parents=True, exist_ok=True)
    cluster = "field" if frame["scene"].nunique() > 1 else "start"  # Duffing: its starts
    path = write_runs(frame, suite, cluster, directory / f"{suite}__{'__'.join(names)}.csv")
    explained = collisions_path(path)
    if len(names) == 1 and names[0].startswith("measurement_noise"):  # why they collided
        top = {names[0]: max(params[names[0]])}
        first = frame[frame["setting"] == settings[0]]  # the tuned runs' collisions
        seen = seen_inside(first, {s.name: s for s in scenes}, top, noise_seed)
        seen["setting"] = settings[0]
        seen.to_csv(explained, index=False)
    elif explained.exists():
        explained.unlink()  # a stale one from an earlier sweep of the same name
    log(f"robustness: {len(frame)} runs in {time.perf_counter() - clock:.1f} s -> {path}")
    return frame, path


EXPLAIN_SAMPLE, EXPLAIN_WINDOW = 30, 10  # collisions replayed per controller; updates looked at


def seen_inside(
    runs: pd.DataFrame,
    scenes: dict,
    combo: dict,
    noise_seed: int = 0,
    sample: int = EXPLAIN_SAMPLE,
    window: int = EXPLAIN_WINDOW,
) -> pd.DataFrame:
    """Why noisy runs collide: up to ``sample`` collisions per controller at the level
    ``combo`` are replayed one at a time, recording the state each control update saw
    and the true state then. Per controller: how many replays (of those that collided
    again, as they must) saw a state inside an obstacle (grown by the body) in their last
    ``window`` updates, and over the updates that did, the share whose planar input (the
    car's before its heading law) pointed further into that obstacle at the true position.
    Inside an obstacle QP-CDF's density and its gradient are 0, so its constraint says
    nothing there (docs/robustness.md)."""
    from cdfbench.controllers import make_controller
    from cdfbench.sim.rollout import rollout
    from cdfbench.studies.basins import default_solver

    mask = np.ones(len(runs), dtype=bool)
    for key, value in combo.items():
        mask &= runs[key].to_numpy() == value
    rows = []
    for name, group in runs[mask & runs["collided"].to_numpy()].groupby("controller", sort=False):
        picked = group.sample(min(sample, len(group)), random_state=0)
        replayed = inside = towards = updates = 0
        for r in picked.itertuples():
            scene = perturbed(scenes[r.scene], combo, noise_seed)
            controller = make_controller(name, scene, solver=default_solver(name, True, scene),
                                         **json.loads(r.params))  # fmt: skip
            seen: list = []
            control = controller.control

            def recording(t, x, control=control, seen=seen):
                u, info = control(t, x)
                planar = u if info.design_u is None else info.design_u
                seen.append((t, np.array(x), np.array(planar, dtype=float)))
                return u, info

            controller.control = recording
            traj = rollout(scene, controller, scene.initial_states[r.start], start_index=r.start)
            if traj.status != "collision":
                continue  # not the run that was recorded (cannot happen: tests/test_perturbation)
            replayed += 1
            dims = list(scene.system.position_dims)
            hits = [(t, u, ob) for t, x, u in seen[-window:] for ob in scene.grown_obstacles
                    if ob.contains(x)]  # fmt: skip
            inside += bool(hits)
            for t, u, ob in hits:
                true = traj.x[int(round(t / scene.dt))][dims]
                updates += 1
                towards += float(u @ (np.asarray(ob.center) - true)) > 0
        rows.append({"controller": name, "collisions": len(group), "replayed": replayed,
                     "seen_inside": inside, "towards_share": towards / updates if updates
                     else math.nan, **combo})  # fmt: skip
    columns = ["controller", "collisions", "replayed", "seen_inside", "towards_share", *combo]
    return pd.DataFrame(rows, columns=columns)


def run_sweeps(
    out: str | Path | None,
    sweeps: Sequence[dict],
    report: str | Path,
    *,
    formats: Sequence[str] = ("png",),
    dpi: int = 150,
    **options,
) -> StudyOutput:
    """Each sweep of ``sweeps`` by :func:`run_robustness` (``options``), then the section
    of the report at ``report`` from exactly these sweeps."""
    from cdfbench.report.robustness_tables import write_robustness_report

    paths = [run_robustness(out, params=params, **options)[1] for params in sweeps]
    Path(report).parent.mkdir(parents=True, exist_ok=True)
    written = write_robustness_report(paths, Path(report), formats=formats, dpi=dpi)
    return StudyOutput(written, [Path(p) for p in paths])


def collisions_path(runs_csv: Path) -> Path:
    """Where :func:`seen_inside`'s table of a sweep's runs CSV goes."""
    return runs_csv.parent / (runs_csv.name.removesuffix(".csv") + ".collisions.csv")


def _system_of(suite: str, scenes) -> str:
    from cdfbench.studies.study import study_systems

    return suite if suite in study_systems() else scenes[0].system.name


def _label(combo: dict) -> str:
    return ", ".join(f"{k} = {v}" for k, v in combo.items())


__all__ = [
    "PARAMETERS",
    "check_sweep",
    "perturbed",
    "robustness_scenes",
    "run_robustness",
    "run_sweeps",
]
