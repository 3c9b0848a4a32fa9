"""The scene classes in the study: every planar controller on the head-on, U-trap,
corridor and Poisson-forest scenes, and success against the forest's intensity and the
corridor's gap.

The classes are single-integrator scenes, so each controller runs with the parameters it
chose on the study's random training fields (``results/tuned.toml``, table
``single_integrator``): the classes test how that choice transfers to the failures they
are built to provoke, with no tuning on them (decision SC6). Every controller runs the
same (scene, start) pairs, through the batched compiled loops where it has one; finished
pieces are stored by content key under ``results/scene_classes/parts/``.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import pandas as pd

from cdfbench.exceptions import CdfbenchError
from cdfbench.studies.pieces import StudyOutput

if TYPE_CHECKING:
    from cdfbench.studies.piece_runner import Workers

CLASSES = ("head_on", "u_trap", "u_trap_towards", "corridor", "poisson_forest")
# a class's measure-zero starts (on a symmetry set), run beside it into probes.csv and
# reported apart, never pooled into a success rate (decision V2)
PROBES = {"head_on": "head_on_axis"}
# the swept class options: success against them is a figure of the report
SWEEPS = {
    "poisson_forest": ("intensity", (0.05, 0.1, 0.2, 0.3, 0.4)),
    "corridor": ("gap", (0.8, 1.0, 1.5, 2.0, 3.0)),
}
# the study's default controllers that have a batched path on the plane (MPC-CBF since it is
# compiled, P2), and the planner's reference row (decision V6)
CONTROLLERS = ("qp_cdf", "clf_cbf_qp", "clf_cbf_qp_rotated", "mpc_cbf", "apf", "nav_fn",
               "grad_rho", "nominal", "planner")  # fmt: skip
FIELDS, STARTS = 10, 10  # per class, the command's default
RUN_FIELDS, RUN_STARTS = 6, 5  # the default run's: 19 s of its budget (decision SC6)
QUICK_FIELDS, QUICK_STARTS = 2, 3


def _stderr(message: str) -> None:
    print(f"cdfbench: {message}", file=sys.stderr)


def run_scene_study(
    out: str | Path | None = None,
    *,
    classes: Sequence[str] = CLASSES,
    controllers: Sequence[str] = CONTROLLERS,
    fields: int = FIELDS,
    starts: int = STARTS,
    seed: int | None = None,
    sweeps: bool = True,
    tuned: bool | str | Path | None = True,
    jobs: int | Workers = 1,
    rerun: bool = False,
    progress: bool = True,
    log: Callable[[str], None] = _stderr,
) -> list[Path]:
    """The classes' runs (``results/scene_classes/classes.csv``, a ``scene_class`` column)
    and, with ``sweeps``, one CSV per swept option (``<class>__<option>.csv``).

    ``tuned`` as in :func:`cdfbench.studies.robustness.run_robustness`; the evaluation seed
    is the study's unless ``seed`` is given."""

    from cdfbench.bench.suites import suite_scenarios
    from cdfbench.controllers.registry import controller_class
    from cdfbench.studies import dynamic_study
    from cdfbench.studies.defaults import applicable_planar
    from cdfbench.studies.piece_runner import Piece
    from cdfbench.studies.pieces import PartStore, run_stored
    from cdfbench.studies.robustness import piece_rows, tuned_parameters, write_runs
    from cdfbench.studies.study import EVAL_SEED, with_features

    for name in classes:
        if name in dynamic_study.CLASSES:  # their own study, tables and results/dynamic/
            raise CdfbenchError(f"'{name}' is a class with moving obstacles: python -m "
                                "cdfbench dynamic runs it")  # fmt: skip
        if name not in CLASSES:
            from cdfbench.exceptions import did_you_mean

            raise CdfbenchError(
                f"no scene class '{name}'{did_you_mean(name, CLASSES)}; the classes: "
                f"{', '.join(CLASSES)}"
            )

    for name in controllers:
        controller_class(name)
    probe = suite_scenarios(classes[0], 0, n_fields=1, n_starts=1)[0]  # planar scenes, all
    controllers = applicable_planar(controllers, probe, "scene classes", log)
    seed = EVAL_SEED if seed is None else seed
    results = Path(out) / "results" if out else Path("results")
    chosen, where = tuned_parameters(results, tuned, "single_integrator")
    directory = results / "scene_classes"
    directory.mkdir(parents=True, exist_ok=True)
    store = PartStore(directory / "parts")
    plan = [(c, {}) for c in classes] + [(PROBES[c], {}) for c in classes if c in PROBES]
    if sweeps:
        plan += [(c, {SWEEPS[c][0]: v}) for c in classes if c in SWEEPS for v in SWEEPS[c][1]]
    log(
        f"scene classes: {', '.join(classes)}, {fields} x {starts} starts each (seed {seed}); "
        f"{len(plan) - len(classes)} swept levels; controllers with the parameters of {where}"
    )
    clock = time.perf_counter()
    scene_sets = [suite_scenarios(name, seed, n_fields=fields, n_starts=starts, **option)
                  for name, option in plan]  # fmt: skip
    pieces = [Piece(scenes, c, dict(chosen.get(c, {}))) for scenes in scene_sets
              for c in controllers]  # fmt: skip
    done = iter(run_stored(pieces, store, jobs=jobs, refresh=rerun, progress=progress))
    frames: dict[str, list[pd.DataFrame]] = {}
    for (name, option), scenes in zip(plan, scene_sets):
        level = option if option else {"scene_class": name}
        key = f"{name}__{next(iter(option))}" if option else "classes"
        if name in PROBES.values():
            key = "probes"
        runs = pd.concat([piece_rows(next(done), c, dict(chosen.get(c, {})), level)
                          for c in controllers], ignore_index=True)  # fmt: skip
        frames.setdefault(key, []).append(with_features(runs, scenes))
    paths = []
    for key, parts in frames.items():
        suite = key.split("__")[0] if key not in ("classes", "probes") else f"scene {key}"
        frame = pd.concat(parts, ignore_index=True)
        # each scene is one field of one class: the intervals resample them
        paths.append(write_runs(frame, suite, "scene", directory / f"{key}.csv"))
    log(f"scene classes: {sum(len(pd.read_csv(p)) for p in paths)} runs in "
        f"{time.perf_counter() - clock:.1f} s")  # fmt: skip
    return paths


def write_scene_study(out, reports_dir, *, formats=("png",), dpi=150, **options) -> StudyOutput:
    """Run :func:`run_scene_study` and write its report section,
    ``reports_dir/scene_classes.md``."""
    from cdfbench.report.scene_tables import write_scene_report

    paths = run_scene_study(out, **options)
    report = write_scene_report(paths, Path(reports_dir) / "scene_classes.md", formats=formats,
                                dpi=dpi)  # fmt: skip
    return StudyOutput(report, list(paths))


__all__ = ["CLASSES", "SWEEPS", "run_scene_study", "write_scene_study"]
