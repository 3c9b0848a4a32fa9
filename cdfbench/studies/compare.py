"""``python -m cdfbench compare A B``: do two runs' outcomes agree, cell by cell?

Made to check that the fast path changes no outcome (the default run against the same run
with ``--qpsolvers-only``), and useful for any two runs (two versions, two machines). A
run is a directory with ``results/results.csv`` and, if it made basin maps,
``reports/basins/*.csv``. Cells are paired on (suite, scenario, seed, start, controller)
and, where both ran one, the same solver; otherwise each controller's main solver (its
own exact one, or piqp) is paired with the other run's.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from cdfbench.bench import provenance
from cdfbench.bench.results import read_any_results

KEY = ["suite", "scenario", "seed", "start_index", "controller"]


def _main_rows(frame: pd.DataFrame) -> pd.DataFrame:
    """Each cell's run by the solver with the most runs of its controller and suite."""
    counts = frame.groupby(["suite", "controller", "solver"])["run_id"].transform("count")
    most = counts == counts.groupby([frame["suite"], frame["controller"]]).transform("max")
    return frame[most].drop_duplicates(KEY)


def software_line(a: Path, b: Path) -> str:
    """Whether the two grids' results were written by the same software, and how not."""
    va, vb = (provenance.recorded(p / "results" / "results.csv") for p in (a, b))
    if not va or not vb:
        missing = " and ".join(n for n, v in (("a", va), ("b", vb)) if not v)
        return f"Software: {missing} recorded no versions, so the two cannot be compared."
    changed = provenance.differences(va, vb)
    if not changed:
        return f"Software: the same in both ({provenance.summary(va)})."
    return f"Software: differs (a -> b): {'; '.join(changed)}."


def pairing_line(ra: pd.DataFrame, rb: pd.DataFrame, paired: set) -> str:
    """How many of each run's cells were paired, and which were not (a few named)."""
    cells_a, cells_b = (set(map(tuple, r[KEY].astype(str).to_numpy())) for r in (ra, rb))
    alone_a, alone_b = sorted(cells_a - paired), sorted(cells_b - paired)

    def few(cells):
        named = ", ".join(f"{c[1]} start {c[3]} {c[4]}" for c in cells[:3])
        return f" ({named}{', ...' if len(cells) > 3 else ''})" if cells else ""

    return (
        f"Paired {len(paired)} cells: {len(paired)} of a's {len(cells_a)} and of b's "
        f"{len(cells_b)}; unpaired: {len(alone_a)} of a's{few(alone_a)}, {len(alone_b)} of "
        f"b's{few(alone_b)}."
    )


def compare_runs(a, b) -> tuple[str, int, int]:
    """Markdown: what was paired, the status agreement of the paired cells and of every
    basin map in both; how many paired cells and map starts differ (0: the runs agree);
    and how many cells and map starts were paired at all (0: nothing to agree on)."""
    a, b = Path(a), Path(b)
    ra = read_any_results(a / "results" / "results.csv")  # damaged: refused, not compared
    rb = read_any_results(b / "results" / "results.csv")
    same_solver = ra.merge(rb, on=[*KEY, "solver", "settings"], suffixes=("_a", "_b"))
    same_solver["solver_a"] = same_solver["solver_b"] = same_solver["solver"]
    mains = _main_rows(ra).merge(_main_rows(rb), on=KEY, suffixes=("_a", "_b"))
    mains = mains[mains["solver_a"] != mains["solver_b"]]
    paired = {tuple(map(str, k)) for k in same_solver[KEY].to_numpy()} | {
        tuple(map(str, k)) for k in mains[KEY].to_numpy()
    }
    lines = [f"Outcomes of {a} (a) and {b} (b).", "", software_line(a, b), "",
             pairing_line(ra, rb, paired), "",
             "| cells | pairs | same status |", "|---|---|---|"]  # fmt: skip
    for name, pairs in (("same solver in both", same_solver),
                        ("main solvers (a's against b's)", mains)):  # fmt: skip
        same = int((pairs["status_a"] == pairs["status_b"]).sum())
        lines.append(f"| {name} | {len(pairs)} | {same} |")
    differ = pd.concat([same_solver, mains])
    differ = differ[differ["status_a"] != differ["status_b"]]
    differences = len(differ)
    for r in differ.head(20).to_dict("records"):
        lines.append(
            f"\n- {r['scenario']} start {r['start_index']} {r['controller']} "
            f"{r['solver_a']} / {r['solver_b']}: {r['status_a']} / {r['status_b']}"
        )
    maps = sorted(p.name for p in (a / "reports" / "basins").glob("*.csv"))
    maps = [m for m in maps if (b / "reports" / "basins" / m).exists()]
    if maps:
        lines += ["", "| basin map | starts | same status | a: outcomes | b: outcomes |",
                  "|---|---|---|---|---|"]  # fmt: skip
    map_starts = 0
    for name in maps:
        ma = pd.read_csv(a / "reports" / "basins" / name)
        mb = pd.read_csv(b / "reports" / "basins" / name)
        runs = ma["status"] != "inside"
        same = (ma["status"] == mb["status"])[runs]
        differences += int((~same).sum())
        map_starts += int(runs.sum())

        def counts(m, runs=runs):
            return ", ".join(f"{k} {v}" for k, v in m["status"][runs].value_counts().items())

        lines.append(
            f"| {name[:-4]} | {int(runs.sum())} | {int(same.sum())} ({same.mean():.1%}) | "
            f"{counts(ma)} | {counts(mb)} |"
        )
    lines.append(f"\n{differences} paired cells and map starts differ.")
    return "\n".join(lines), differences, len(paired) + map_starts
