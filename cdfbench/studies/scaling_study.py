"""The n-D scaling family in the study: success and per-step cost against the dimension n.

QP-CDF's QP has (n + 1) n + 1 variables (the input at the n + 1 points of the trace's
differences, and its margin), CLF-CBF-QP's n + 1 (the input and the CLF's relaxation).
Each controller runs on the random sphere fields of
:mod:`cdfbench.bench.suites.random_spheres` (the same (scene, start) pairs for every
controller at each n) with the parameters it chose on the planar random training fields
(``results/tuned.toml``, table ``single_integrator``): no tuning per n (decision N1). The
per-step cost is measured in the same call, the ways taking turns per state in the
sensing shells of each dimension's first field, with the same parameters
(:func:`cdfbench.studies.perf.qp_scaling`).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import pandas as pd

from cdfbench.bench import provenance
from cdfbench.exceptions import CdfbenchError
from cdfbench.studies.pieces import StudyOutput

if TYPE_CHECKING:
    from cdfbench.studies.piece_runner import Workers

DIMS = (2, 3, 5, 10)
# the planar study's controllers that apply in n dimensions (CLF-CBF-QP runs one start at
# a time for n > 2: its exact solver takes at most 2 inputs)
CONTROLLERS = ("qp_cdf", "clf_cbf_qp", "grad_rho", "apf", "nav_fn")
FIELDS, STARTS = 10, 10  # per dimension, the command's default
RUN_FIELDS, RUN_STARTS = 8, 5  # the default run's (decision N1)
QUICK_FIELDS, QUICK_STARTS = 2, 2
TIMING_SAMPLES, QUICK_TIMING_SAMPLES = 60, 10  # states per dimension of the step costs
LEVEL = "dimension"  # the level column ("n" is the tables' count of runs)


def _stderr(message: str) -> None:
    print(f"cdfbench: {message}", file=sys.stderr)


def run_scaling(
    out: str | Path | None = None,
    *,
    dims: Sequence[int] = DIMS,
    controllers: Sequence[str] = CONTROLLERS,
    fields: int = FIELDS,
    starts: int = STARTS,
    seed: int | None = None,
    tuned: bool | str | Path | None = True,
    jobs: int | Workers = 1,
    rerun: bool = False,
    progress: bool = True,
    timing_samples: int = TIMING_SAMPLES,
    log: Callable[[str], None] = _stderr,
) -> tuple[Path, Path]:
    """The runs (``results/scaling/runs.csv``, a ``dimension`` column) and the per-step
    costs (``results/scaling/step_cost.csv``: n, way, median seconds per control call over
    ``timing_samples`` states)."""

    from cdfbench.bench.suites.random_spheres import DIMS as FAMILY
    from cdfbench.bench.suites.random_spheres import random_spheres
    from cdfbench.controllers import is_applicable
    from cdfbench.controllers.registry import controller_class
    from cdfbench.studies.perf import qp_scaling
    from cdfbench.studies.piece_runner import Piece
    from cdfbench.studies.pieces import PartStore, run_stored
    from cdfbench.studies.robustness import piece_rows, tuned_parameters, write_runs
    from cdfbench.studies.study import EVAL_SEED, with_features

    bad = [n for n in dims if n not in FAMILY]
    if bad or not dims:
        raise CdfbenchError(f"the dimensions must be in 2..10, got {list(dims) or 'none'}")
    for name in controllers:
        controller_class(name)
    seed = EVAL_SEED if seed is None else seed
    results = Path(out) / "results" if out else Path("results")
    chosen, where = tuned_parameters(results, tuned, "single_integrator")
    directory = results / "scaling"
    directory.mkdir(parents=True, exist_ok=True)
    store = PartStore(directory / "parts")
    log(f"n-D scaling: n = {', '.join(map(str, dims))}, {fields} x {starts} starts each (seed "
        f"{seed}); controllers with the parameters of {where}")  # fmt: skip
    clock = time.perf_counter()
    scene_sets, names_at = {}, {}
    for n in dims:
        scene_sets[n] = random_spheres(seed, n=n, n_fields=fields, n_starts=starts)
        names_at[n] = [c for c in controllers if is_applicable(c, scene_sets[n][0])]
        if not names_at[n]:
            raise CdfbenchError(f"none of {', '.join(controllers)} applies at n = {n}")
    first = {n: scenes[0] for n, scenes in scene_sets.items()}
    pieces = [Piece(scene_sets[n], c, dict(chosen.get(c, {}))) for n in dims
              for c in names_at[n]]  # fmt: skip
    done = iter(run_stored(pieces, store, jobs=jobs, refresh=rerun, progress=progress))
    frames = []
    for n in dims:
        parts = [piece_rows(next(done), c, dict(chosen.get(c, {})), {LEVEL: n})
                 for c in names_at[n]]  # fmt: skip
        frames.append(with_features(pd.concat(parts, ignore_index=True), scene_sets[n]))
    runs = write_runs(pd.concat(frames, ignore_index=True), "n-D single integrator", "scene",
                      directory / "runs.csv")  # fmt: skip
    costs = qp_scaling(dims=tuple(dims), samples=timing_samples, scenes=first, params=chosen)
    table = pd.DataFrame([{"n": n, "way": way, "seconds": s} for (n, way), s in costs.items()])
    cost_path = directory / "step_cost.csv"
    table.to_csv(cost_path.with_suffix(".csv.tmp"), index=False)
    cost_path.with_suffix(".csv.tmp").replace(cost_path)
    provenance.record(cost_path)
    log(f"n-D scaling: {len(pd.read_csv(runs))} runs in {time.perf_counter() - clock:.1f} s")
    return runs, cost_path


def write_scaling_study(out, reports_dir, *, formats=("png",), dpi=150,
                        **options) -> StudyOutput:  # fmt: skip
    """Run :func:`run_scaling` and write its report section, ``reports_dir/scaling.md``."""
    from cdfbench.report.scaling_tables import write_scaling_report

    runs, costs = run_scaling(out, **options)
    report = write_scaling_report(runs, costs, Path(reports_dir) / "scaling.md",
                                  formats=formats, dpi=dpi)  # fmt: skip
    return StudyOutput(report, [Path(runs)])


__all__ = ["CONTROLLERS", "DIMS", "run_scaling", "write_scaling_study"]
