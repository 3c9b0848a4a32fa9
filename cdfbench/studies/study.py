"""The comparison study: every controller on the same starts, per system, tuned and not.

For each system, each controller runs its configurations (:mod:`cdfbench.studies.tuning`)
on the training scenes (seed ``train_seed``), the chosen one is written to
``results/tuned.toml``, and then its defaults and its tuned parameters run on the
evaluation scenes (seed ``eval_seed``, disjoint fields): the same (scene, start) pairs for
every controller, so every comparison is paired. Runs go through the batched compiled paths
where a controller has one (:func:`cdfbench.studies.basins.runs_batched`), else one at a
time; the pieces run on ``jobs`` workers (local processes or a Dask cluster), the pairs'
tunings side by side (:mod:`cdfbench.studies.piece_runner`). Each finished piece is stored under
``results/study/parts/`` by a key of its scenes' content, the controller, its parameters,
the cdfbench version and the code's fingerprint, so an interrupted study resumes and a
changed one never mixes with old pieces. ``results/study/runs.csv`` holds
one row per run with the scenes' difficulty features; the report's tables and findings are
computed from it (:mod:`cdfbench.report.study_tables`).
"""

from __future__ import annotations

import functools
import json
import math
import os
import sys
import time
from collections import namedtuple
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from cdfbench._version import __version__
from cdfbench.bench import provenance
from cdfbench.controllers.registry import names_where, spec_of
from cdfbench.exceptions import CdfbenchError
from cdfbench.jit_cache import code_fingerprint
from cdfbench.studies.pieces import PartStore, chunks, joined, stored_piece

if TYPE_CHECKING:
    from cdfbench.studies.piece_runner import Workers

# the study's readings of a system beside its plain row: the same fields with the sensing
# rings kept apart, the car from random headings (the suite's variant)
VARIANTS = {
    "single_integrator": ("single_integrator_disjoint_rings",),
    "dubins": ("dubins_random_heading",),
}


def study_systems() -> tuple[str, ...]:
    """The study's rows: every registered system whose ``in_study`` is set, in registry
    order, each followed by its variants. A new system's row runs on the random planar
    fields (:func:`study_scenes`), so it needs no edit here."""
    from cdfbench.model.systems import SYSTEMS

    rows = [(name, *VARIANTS.get(name, ())) for name, cls in SYSTEMS.items() if cls.in_study]
    return tuple(row for group in rows for row in group)


# a smaller sample per study size, as fractions of the fields, starts, training fields and
# training starts: none since the study's pieces run on the workers (P10 supersedes BI3's
# bicycle at 15 x 10); the mechanism stays for a system whose runs are too long
SMALL_SAMPLE: dict[str, tuple[float, float, float, float]] = {}


def default_controllers() -> list[str]:
    """The study's controllers: every registered one whose spec says ``in_study``, in
    registry order (a plugin's included)."""
    return names_where(in_study=True)


def default_only_on() -> dict[str, tuple[str, ...]]:
    """Where a default controller runs in the default study, when not on every system it
    applies to (its ``spec.study_systems``)."""
    specs = {n: spec_of(n) for n in default_controllers()}
    return {n: spec.study_systems for n, spec in specs.items() if spec.study_systems}


KAPPA_FIELDS = 10  # evaluation fields of the navigation function's kappa check
EVAL_SEED, TRAIN_SEED = 100, 1  # fields are default_rng([seed, index]): disjoint streams
TRAIN_SEEDS = 3  # the training fields come from seeds train_seed .. train_seed + 2 (V3)


def training_seeds(train_seed: int, fields: int) -> list[tuple[int, int]]:
    """(seed, fields) of each training seed: ``fields`` split over :data:`TRAIN_SEEDS`
    consecutive seeds (fewer when there are fewer fields), the first ones taking the
    remainder."""
    count = max(1, min(TRAIN_SEEDS, fields))
    return [(train_seed + k, fields // count + (k < fields % count)) for k in range(count)]


def training_scenes(system: str, train_seed: int, fields: int, starts: int) -> list:
    """The training scenes of one system, from the seeds of :func:`training_seeds`."""
    return [scene for seed, n in training_seeds(train_seed, fields)
            for scene in study_scenes(system, seed, n, starts)]  # fmt: skip


DUFFING_BOX = ((-2.0, 2.0), (-2.0, 2.0))  # where the Duffing study draws its starts


@dataclass(frozen=True)
class StudySize:
    """Fields x starts on the evaluation and training seeds, and the tuning budget."""

    fields: int = 50
    starts: int = 20
    train_fields: int = 10
    train_starts: int = 10
    budget: int = 24


DEFAULT_SIZE = StudySize()
QUICK_SIZE = StudySize(fields=4, starts=5, train_fields=2, train_starts=5, budget=3)


def system_size(system: str, size: StudySize) -> StudySize:
    """The study size of one system: ``size``, or for a system of :data:`SMALL_SAMPLE`
    its fractions of the fields and starts (at least one each); the budget is the same."""
    if system not in SMALL_SAMPLE:
        return size
    share = SMALL_SAMPLE[system]
    counts = (size.fields, size.starts, size.train_fields, size.train_starts)
    fields, starts, train_fields, train_starts = (
        max(1, round(c * f)) for c, f in zip(counts, share)
    )
    return replace(size, fields=fields, starts=starts, train_fields=train_fields,
                   train_starts=train_starts)  # fmt: skip


def _stderr(message: str) -> None:
    print(f"cdfbench: {message}", file=sys.stderr)


def duffing_starts(seed: int, count: int, scenario) -> np.ndarray:
    """``count`` starts drawn uniformly from :data:`DUFFING_BOX` by
    ``default_rng([seed, 0])``, outside every sensing region and the goal tolerance."""
    rng = np.random.default_rng([seed, 0])
    chosen: list[np.ndarray] = []
    while len(chosen) < count:
        p = np.array([rng.uniform(*DUFFING_BOX[0]), rng.uniform(*DUFFING_BOX[1])])
        outside = all(float(ob.b(p)) > 0.0 for ob in scenario.obstacles)
        if outside and scenario.distance_to_goal(p) > 10 * scenario.goal_tolerance:
            chosen.append(p)
    return np.array(chosen)


def study_scenes(system: str, seed: int, fields: int, starts: int) -> list:
    """The scenes of one system: ``fields`` random fields of ``starts`` starts each; for
    "duffing", the paper's scene with ``fields * starts`` random starts (one scene: its
    intervals resample starts, there being no fields to resample)."""
    from cdfbench.bench.suites.duffing import duffing_scenario
    from cdfbench.bench.suites.random_obstacles import random_scenarios

    if system == "duffing":
        base = duffing_scenario()
        starts_ = duffing_starts(seed, fields * starts, base)
        return [replace(duffing_scenario(initial_states=starts_), name=f"duffing_s{seed}")]
    if system not in study_systems():
        known = ", ".join(study_systems())
        raise CdfbenchError(f"the study has no system '{system}' (known: {known})")
    if system == "single_integrator_disjoint_rings":
        return random_scenarios(seed, n_fields=fields, n_starts=starts,
                                systems=("single_integrator",), rings="disjoint")  # fmt: skip
    return random_scenarios(seed, n_fields=fields, n_starts=starts, systems=(system,))


def derived_metrics(frame: pd.DataFrame, scenes: dict) -> pd.DataFrame:
    """success, collided, time_charged (time to goal, the horizon for a failure),
    straight_line (the start's distance to the goal) and spl (success weighted by
    straight-line over actual path length, Anderson et al. 2018; the study's evaluation runs
    replace it by :func:`shortest_path_spl` once their path features are known)."""
    frame = frame.copy()
    frame["success"] = frame["status"] == "reached"
    frame["collided"] = frame["status"] == "collision"
    horizon = frame["scene"].map({k: s.horizon for k, s in scenes.items()})
    frame["time_charged"] = frame["time_to_goal"].where(frame["success"], horizon)
    straight = np.array(
        [
            float(scenes[s].distance_to_goal(scenes[s].initial_states[i]))
            for s, i in zip(frame["scene"], frame["start"])
        ]
    )
    path = frame["path_length"].to_numpy(float)
    frame["straight_line"] = straight
    frame["spl"] = np.where(frame["success"], straight / np.maximum(path, straight), 0.0)
    return frame


def shortest_path_spl(runs: pd.DataFrame) -> np.ndarray:
    """SPL against the shortest collision-free path (``shortest_path``, decision V5) where
    the geometry gives one; the straight line where it does not: NaN (the Duffing
    oscillator, whose drift decides the paths) or inf (no path found, yet a run reached:
    a gap narrower than the polygons resolve). success x l / max(p, l)."""
    straight = runs["straight_line"].to_numpy(float)
    shortest = pd.to_numeric(runs["shortest_path"], errors="coerce").to_numpy(float)
    length = np.where(np.isfinite(shortest), shortest, straight)
    path = runs["path_length"].to_numpy(float)
    return np.where(runs["success"], length / np.maximum(path, length), 0.0)


def add_causes(runs: pd.DataFrame, scenes: dict, name: str, params: dict) -> pd.DataFrame:
    """The failure_cause column (:mod:`cdfbench.sim.causes`) of one controller's runs."""
    from cdfbench.sim.causes import failure_causes
    from cdfbench.sim.metrics import TAIL_TIME
    from cdfbench.studies.diagnose import design_controller

    runs = runs.copy()
    runs["failure_cause"] = ""
    for scene_name, group in runs.groupby("scene", sort=False):
        if group["status"].eq("reached").all():
            continue
        scene = scenes[scene_name]
        controller = design_controller(scene, name, **params)
        steps = max(1, round(TAIL_TIME / scene.dt))
        runs.loc[group.index, "failure_cause"] = failure_causes(scene, group, controller, steps)
    return runs


def features(scenes) -> pd.DataFrame:
    """The difficulty features of every (scene, start) (:mod:`cdfbench.bench.difficulty`)."""
    from cdfbench.bench.difficulty import path_features, scene_features, start_features

    rows = []
    for scene in scenes:
        common = scene_features(scene)
        paths = path_features(scene)
        for i, x0 in enumerate(scene.initial_states):
            rows.append({"scene": scene.name, "start": i, **common, **start_features(scene, x0),
                         **paths[i]})  # fmt: skip
    return pd.DataFrame(rows)


def with_features(frame: pd.DataFrame, scenes) -> pd.DataFrame:
    """``frame`` with the difficulty features of its (scene, start) pairs."""
    return frame.merge(features(scenes), on=["scene", "start"], how="left")


def write_toml(path: Path, tuned: dict) -> None:
    import tomli_w

    tmp = path.with_suffix(".toml.tmp")
    tmp.write_text(
        "# written by `python -m cdfbench study`: the configuration each controller chose on\n"
        "# the training seed, per system (an empty table: its defaults won)\n"
        + tomli_w.dumps(tuned)
    )
    os.replace(tmp, path)


def refuse_to_replace(study_json: Path, scope: dict) -> None:
    """Raise if ``study_json`` records a study of another scope than ``scope``: its runs,
    tuning and figures would be replaced by a smaller or different study (the README's own
    ``study --systems single_integrator`` example cut the committed runs from 64,900 rows
    to 56 and deleted the other systems' tuning and figures; issue 30)."""
    if not study_json.exists():
        return
    try:
        held = json.loads(study_json.read_text())
    except (OSError, ValueError) as exc:
        raise CdfbenchError(
            f"{study_json} cannot be read ({exc}); --replace replaces the study there"
        ) from None

    def same(key) -> bool:  # the order of the names is the report's, not the scope's
        if key in ("systems", "controllers"):
            return sorted(held.get(key) or []) == sorted(scope[key])
        return held.get(key) == scope[key]

    differ = [key for key in scope if not same(key)]
    if not differ:
        return

    def described(record: dict) -> str:
        systems = record.get("systems") or []
        sizes = record.get("sizes") or {}
        starts = sum(v.get("fields", 0) * v.get("starts", 0) for v in sizes.values())

        def count(n: int, what: str) -> str:
            return f"{n} {what}" + ("" if n == 1 else "s")

        return (f"{count(len(systems), 'system')} ({', '.join(systems)}), "
                f"{count(len(record.get('controllers') or []), 'controller')}, "
                f"{count(starts, 'start')} per controller and setting, "
                f"{'tuned' if record.get('tuned') else 'untuned'}")  # fmt: skip

    raise CdfbenchError(
        f"{study_json.parent} holds a study of {described(held)}; this one "
        f"({described(scope)}; differs in {', '.join(differ)}) would replace its runs, tuning "
        "and figures. Give --out DIR to write it elsewhere, or --replace to replace it"
    )


def training_row(runs, index: int, params: dict) -> dict:
    """One configuration's line of the tuning table, from its training runs."""
    return {
        "config": index,
        "params": json.dumps(params, sort_keys=True),
        "runs": len(runs),
        "success": float(runs["success"].mean()),
        "collisions": int(runs["collided"].sum()),
        "time_charged": float(runs["time_charged"].mean()),
        "median_clearance": float(runs["min_clearance"].median()),
    }


def run_study(
    out: str | Path | None = None,
    *,
    systems: Sequence[str] | None = None,
    controllers: Sequence[str] | None = None,
    size: StudySize = DEFAULT_SIZE,
    eval_seed: int = EVAL_SEED,
    train_seed: int = TRAIN_SEED,
    tune: bool = True,
    fast: bool = True,
    jobs: int | Workers = 1,
    rerun: bool = False,
    replace_existing: bool = False,
    progress: bool = True,
    formats: Sequence[str] = ("png",),
    dpi: int = 150,
    log: Callable[[str], None] = _stderr,
) -> Path:
    """Run the study into ``out/results/study/`` and ``out/reports/study.md`` and return
    the report section's path. ``controllers`` None: :func:`default_controllers`, each on
    the systems it applies to (those of :func:`default_only_on` only there). A study of
    another scope (systems, controllers, sizes, seeds, tuning) already in ``out`` is
    refused before any run unless ``replace_existing`` (decision H13)."""
    from tqdm import tqdm

    from cdfbench.report.study_report import write_study_report
    from cdfbench.studies.piece_runner import drive
    from cdfbench.studies.tuning import PROBES

    restricted = default_only_on() if controllers is None else {}
    controllers = default_controllers() if controllers is None else controllers
    systems = list(dict.fromkeys(study_systems() if systems is None else systems))
    controllers = list(dict.fromkeys(controllers))
    train_seeds = [seed for seed, _ in training_seeds(train_seed, size.train_fields)]
    _check_study(controllers, eval_seed, train_seeds, tune)
    results = Path(out) / "results" if out else Path("results")
    reports = Path(out) / "reports" if out else Path("reports")
    study_dir = results / "study"
    scope = {
        "sizes": {system: asdict(system_size(system, size)) for system in systems},
        "eval_seed": eval_seed,
        "train_seed": train_seed,
        "systems": list(systems),
        "controllers": list(controllers),
        "only_on": {name: list(on) for name, on in sorted(restricted.items())},
        "tuned": tune,
        "batched": fast,
    }
    if not replace_existing:
        refuse_to_replace(study_dir / "study.json", scope)
    store = PartStore(study_dir / "parts")
    if rerun and store.directory.exists():
        for path in store.directory.glob("*.csv"):
            path.unlink()
    plan = _plan(systems, controllers, restricted, size, eval_seed, train_seed)
    pieces = sum((len(_configurations(n, size.budget, s)) if tune else 0)
                 + len(chunks(evaluate)) * (2 if tune else 1)
                 for s, n, _, evaluate in plan)  # fmt: skip
    log(
        f"study: {len(plan)} (system, controller) pairs, {pieces} pieces; "
        f"{size.fields} x {size.starts} evaluation starts (seed {eval_seed}), "
        f"{size.train_fields} x {size.train_starts} training starts (seeds "
        f"{', '.join(map(str, train_seeds))}), "
        f"budget {size.budget if tune else 0} configurations each"
        + (f" and up to {PROBES} edge probes" if tune else "")
    )
    bar = tqdm(total=pieces, unit="piece", disable=not progress, file=sys.stderr)
    scenes_by_name = {s.name: s for _, _, train, evaluate in plan for s in train + evaluate}
    context = _PairContext(size, tune, scenes_by_name, bar)

    def finished(index):
        system, name = plan[index][:2]
        bar.set_postfix_str(f"{system} {name}", refresh=False)
        bar.update(1)

    clock = time.perf_counter()
    try:
        run = functools.partial(stored_piece, store.directory, fast, code=code_fingerprint())
        pairs = [_pair_study(*pair, context) for pair in plan]
        done = drive(pairs, run, jobs=jobs, on_piece=finished)
    finally:
        bar.close()
    log(f"study runs done in {time.perf_counter() - clock:.1f} s")
    _write_study(study_dir, plan, done, scope, size, train_seeds, tune)
    from cdfbench.studies.piece_runner import run_pieces

    def on_workers(function, tasks):  # the systems' sections side by side, as the pieces ran
        return run_pieces(tasks, function, jobs=jobs)

    return write_study_report(study_dir, reports, formats=formats, dpi=dpi, map_=on_workers)


def _check_study(controllers, eval_seed: int, train_seeds: list[int], tune: bool) -> None:
    """Refuse an evaluation seed among the training seeds, an unknown controller, and one
    without tuning ranges when tuning."""
    from cdfbench.controllers.registry import controller_class

    if eval_seed in train_seeds:
        raise CdfbenchError(
            f"the evaluation seed ({eval_seed}) must differ from the training seeds "
            f"({', '.join(map(str, train_seeds))})"
        )
    for name in controllers:
        controller_class(name)  # an unknown name: UnknownName, with a did-you-mean
        if tune and spec_of(name).tuning is None:
            raise CdfbenchError(
                f"no tuning ranges for controller '{name}' (its spec.tuning); "
                "--no-tune runs it with its defaults"
            )


def _plan(systems, controllers, restricted: dict, size: StudySize, eval_seed: int,
          train_seed: int) -> list:  # fmt: skip
    """(system, controller, training scenes, evaluation scenes) of every pair that runs."""
    from cdfbench.controllers import is_applicable

    plan = []
    for system in systems:
        sized = system_size(system, size)
        train = training_scenes(system, train_seed, sized.train_fields, sized.train_starts)
        evaluate = study_scenes(system, eval_seed, sized.fields, sized.starts)
        for name in controllers:
            if name in restricted and system not in restricted[name]:
                continue
            if is_applicable(name, evaluate[0]):
                plan.append((system, name, train, evaluate))
    if not plan:
        raise CdfbenchError(
            f"the controllers {', '.join(controllers)} apply to none of the systems "
            f"{', '.join(systems)}"
        )
    return plan


def _configurations(name: str, budget: int, system: str) -> list[dict]:
    from cdfbench.studies.tuning import configurations

    return configurations(name, budget, system=system)


# what every pair's study shares: the study size, whether it tunes, the scenes by name (the
# runs' derived metrics read them), the progress bar (edge probes add to its total)
_PairContext = namedtuple("_PairContext", "size tune scenes bar")


def _pair_study(system, name, train, evaluate, context):
    """One pair's pieces, asked of :func:`piece_runner.drive`: its budget with its
    defaults' evaluation, then one edge probe at a time (decision V7), then its tuned
    evaluation. Returns (its tuning table or None, its choice, its evaluation runs)."""
    from cdfbench.studies.piece_runner import Piece
    from cdfbench.studies.tuning import at_edge

    scenes_by_name = context.scenes
    defaults = [Piece(scenes, name, {}) for scenes in chunks(evaluate)]
    if not context.tune:
        defaults_runs = joined((yield defaults))
        return None, {}, [_evaluated(defaults_runs, name, "defaults", {}, system, scenes_by_name)]
    configs = _configurations(name, context.size.budget, system)
    n_budget = len(configs)  # the configurations after it are edge probes
    runs_of: dict[int, pd.DataFrame] = {}  # each configuration's training runs

    def summarize(index, runs):
        runs = runs_of[index] = derived_metrics(runs, scenes_by_name)
        row = training_row(runs, index, configs[index])
        edges = len(at_edge(name, configs[index], system=system))
        return {"system": system, "controller": name, **row, "edges": edges,
                "probe": index >= n_budget, "joined": False, "time_p": math.nan}  # fmt: skip

    answered = yield [Piece(train, name, p) for p in configs] + defaults
    trained, defaults_runs = answered[:n_budget], joined(answered[n_budget:])
    summary = [summarize(index, runs) for index, runs in enumerate(trained)]
    lost = yield from _probe_edges(system, name, train, configs, summary, runs_of, summarize,
                                   context.bar)  # fmt: skip
    table, chosen = _tuning_table(system, name, configs, summary, lost)
    tuned_runs = joined((yield [Piece(scenes, name, chosen) for scenes in chunks(evaluate)]))
    return (
        table,
        chosen,
        [
            _evaluated(defaults_runs, name, "defaults", {}, system, scenes_by_name),
            _evaluated(tuned_runs, name, "tuned", chosen, system, scenes_by_name),
        ],
    )


def _probe_edges(system, name, train, configs, summary, runs_of, summarize, bar):
    """A choice at a range's edge, probed inward and chosen again (decision V7), each
    (parameter, choice) once, within the same allowance for everyone: asks for each probe's
    training runs; returns how each probe of a choice lost."""
    from cdfbench.studies.piece_runner import Piece
    from cdfbench.studies.tuning import (
        PROBES,
        SEPARABLE_P,
        at_edge,
        choose,
        inward,
        plateau,
        time_p,
        why_kept,
    )

    lost: dict[tuple[str, int], str] = {}
    probes = 0
    while probes < PROBES:
        best = choose(pd.DataFrame(summary))
        edges = [p for p in at_edge(name, configs[best], system=system)
                 if (p, best) not in lost]  # fmt: skip
        if not edges:
            break
        probe, probes = len(configs), probes + 1
        configs.append(inward(name, configs[best], edges[0], system))
        bar.total += 1
        (probe_runs,) = yield [Piece(train, name, configs[probe])]
        summary.append(summarize(probe, probe_runs))
        kept, mine = summary[best], summary[probe]
        same = (mine["collisions"], mine["success"]) == (kept["collisions"],
                                                         kept["success"])  # fmt: skip
        if same and not plateau(pd.DataFrame(summary))[probe]:  # slower: separable?
            mine["time_p"] = time_p(runs_of[best], runs_of[probe])
            mine["joined"] = bool(mine["time_p"] >= SEPARABLE_P)
        if choose(pd.DataFrame(summary)) == best:
            why = why_kept(pd.DataFrame(summary), best, probe)
            lost[(edges[0], best)] = f"probe {probe} lost: {why}"
    return lost


def _tuning_table(system, name, configs, summary, lost) -> tuple[pd.DataFrame, dict]:
    """The pair's tuning table (its choice, edges and their evidence, plateau) and choice."""
    from cdfbench.studies.tuning import PROBES, at_edge, choose, plateau, plateau_ranges

    table = pd.DataFrame(summary)
    best = choose(table)
    table["chosen"] = table["config"] == best
    edges = at_edge(name, configs[best], system=system)
    table["at_edge"] = ",".join(edges)
    table["edge_evidence"] = "; ".join(
        f"{p}: {lost.get((p, best), f'not probed (the {PROBES} probes were spent)')}" for p in edges
    )
    tied = plateau(table)
    table["plateau"] = tied
    table["plateau_ranges"] = plateau_ranges(table, name, system)
    # what the margin cost: the chosen time over the plateau's fastest
    table["time_for_margin"] = float(
        table.loc[best, "time_charged"] - table.loc[tied, "time_charged"].min()
    )
    return table, configs[best]


def _evaluated(runs, name, setting, params, system, scenes_by_name) -> pd.DataFrame:
    """An evaluation's runs labelled (system, controller, setting, parameters), with their
    failure causes and derived metrics."""
    runs.insert(0, "system", system)
    runs.insert(1, "controller", name)
    runs.insert(2, "setting", setting)
    runs["params"] = json.dumps(params, sort_keys=True)
    runs = add_causes(runs, scenes_by_name, name, params)
    return derived_metrics(runs, scenes_by_name)


def _write_study(study_dir, plan, done, scope, size, train_seeds, tune) -> None:
    """runs.csv (with clusters, features, SPL), the navigation function's kappa check,
    tuning.csv and tuned.toml (or none, untuned), study.json."""
    from cdfbench.studies.tuning import CLEARANCE_TOLERANCE, TIME_TOLERANCE

    results = study_dir.parent
    tuning_rows = [table for table, _, _ in done if table is not None]
    eval_frames = [frame for _, _, frames in done for frame in frames]
    tuned: dict = {}
    for (system, name, _, _), (_, chosen, _) in zip(plan, done):
        if tune:
            tuned.setdefault(system, {})[name] = chosen
    study_dir.mkdir(parents=True, exist_ok=True)
    runs = pd.concat(eval_frames, ignore_index=True)
    # the unit the intervals resample: a field; the Duffing study's one scene has only starts
    runs["cluster"] = np.where(runs["system"] == "duffing", runs["start"], runs["field"])
    eval_scenes = list({s.name: s for _, _, _, ev in plan for s in ev}.values())
    runs = runs.merge(features(eval_scenes), on=["scene", "start"], how="left")
    runs["spl"] = shortest_path_spl(runs)
    tmp = study_dir / "runs.csv.tmp"
    runs.to_csv(tmp, index=False)
    os.replace(tmp, study_dir / "runs.csv")
    provenance.record(study_dir / "runs.csv")
    kappa_csv = study_dir / "nav_kappa.csv"
    kappa_csv.unlink(missing_ok=True)
    systems = scope["systems"]
    if "single_integrator" in systems and any(n == "nav_fn" for _, n, _, _ in plan):
        from cdfbench.studies.navigation import kappa_check

        chosen = tuned.get("single_integrator", {}).get("nav_fn", {})
        kappas = sorted({1.0, 2.0, 4.0, 8.0, float(chosen.get("kappa", 4.0))})
        # the evaluation scenes themselves (all their starts: phi's workspace holds them)
        fields = study_scenes("single_integrator", scope["eval_seed"],
                              min(size.fields, KAPPA_FIELDS), size.starts)  # fmt: skip
        kappa_check(fields, kappas).to_csv(kappa_csv, index=False)
    tuning = pd.concat(tuning_rows, ignore_index=True) if tuning_rows else pd.DataFrame()
    if tune:
        tuning.to_csv(study_dir / "tuning.csv", index=False)
        write_toml(results / "tuned.toml", tuned)
        provenance.record(study_dir / "tuning.csv", results / "tuned.toml")
    else:  # a study without tuning leaves no earlier study's choices beside its runs
        for stale in (study_dir / "tuning.csv", results / "tuned.toml"):
            stale.unlink(missing_ok=True)
    (study_dir / "study.json").write_text(
        json.dumps(
            {
                "size": asdict(size),
                **scope,
                "train_seeds": train_seeds,
                "time_tolerance": TIME_TOLERANCE,
                "clearance_tolerance": CLEARANCE_TOLERANCE,
                "cdfbench": __version__,
            },
            indent=2,
        )
    )
