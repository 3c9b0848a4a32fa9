"""The markdown report, its summary tables and figures, rebuilt from a results CSV alone."""

from __future__ import annotations

import datetime as dt
import os
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from cdfbench.bench.provenance import cpu_name, running_versions
from cdfbench.bench.provenance import differences as version_differences
from cdfbench.bench.provenance import read as recorded_tables
from cdfbench.bench.provenance import summary as summarise_versions
from cdfbench.bench.results import read_results
from cdfbench.exceptions import ResultsError
from cdfbench.report.sections import read_sections
from cdfbench.report.stats import shifted_geometric_mean, wilson_interval

TIME_LIMIT_US = 1e6  # what a run that ended in error is charged in the shifted geometric mean


ALL_STARTS, SOLVER_STUDY = "all starts", "solver study"
RUN_KEY = ["scenario", "seed", "start_index"]


def split_tables(runs: pd.DataFrame) -> list[tuple[str, pd.DataFrame]]:
    """The runs of each table: "all starts" holds the (controller, solver) pairs that ran on
    every start their controller ran on in the suite; "solver study" holds every pair, on
    the starts that all pairs of the controller ran on (present only when some solver ran on
    fewer starts, as the default run's qpsolvers backends do), so solvers are compared on
    the same runs."""
    key = runs[RUN_KEY].astype(str).agg("|".join, axis=1)
    runs = runs.assign(_key=key)
    full, study = [], []
    for _, g in runs.groupby(["suite", "controller"], sort=False):
        starts = g.groupby("solver", sort=False)["_key"].agg(frozenset)
        everywhere = frozenset(g["_key"])
        full.append(g[g["solver"].isin([s for s, k in starts.items() if k == everywhere])])
        if any(k != everywhere for k in starts):
            study.append(g[g["_key"].isin(frozenset.intersection(*starts))])
    tables = [(ALL_STARTS, pd.concat(full) if full else runs.iloc[:0])]
    if study:
        tables.append((SOLVER_STUDY, pd.concat(study)))
    return tables


def summarise(frame: pd.DataFrame) -> pd.DataFrame:
    """One row per (table, suite, controller, solver): rates with n and CI, medians, solve
    times; tables as :func:`split_tables` makes them."""
    runs = frame[frame["status"] != "not_applicable"].copy()
    plain = runs["settings"].isin(["default", "exact"]) | (runs["solver"] == "none")
    runs["solver"] = runs["solver"].where(plain, runs["solver"] + " (" + runs["settings"] + ")")
    rows = []
    for table, subset in split_tables(runs):
        rows += _summary_rows(table, subset)
    summary = pd.DataFrame(rows)
    if len(summary):
        best = summary.groupby(["table", "suite"])["solve_shgeom_us"].transform("min")
        summary["solve_shgeom_rel"] = summary["solve_shgeom_us"] / best
    return summary


def _summary_rows(table: str, runs: pd.DataFrame) -> list[dict]:
    rows = []
    for (suite, controller, solver), g in runs.groupby(
        ["suite", "controller", "solver"], sort=False
    ):
        n = len(g)
        successes = int((g["status"] == "reached").sum())
        lo, hi = wilson_interval(successes, n)
        reached = g[g["status"] == "reached"]
        charged = g["solve_time_median_us"].where(g["status"] != "error", TIME_LIMIT_US)
        charged = charged.dropna()
        rows.append(
            {
                "table": table,
                "suite": suite,
                "controller": controller,
                "solver": solver,
                "n": n,
                "success_rate": successes / n,
                "success_lo": lo,
                "success_hi": hi,
                "collision_rate": float((g["status"] == "collision").mean()),
                "stall_rate": float((g["status"] == "stalled").mean()),
                "timeout_rate": float((g["status"] == "timeout").mean()),
                "errors": int((g["status"] == "error").sum()),
                "time_to_goal_median": float(reached["time_to_goal"].median())
                if len(reached)
                else np.nan,
                "time_to_goal_excluded": n - len(reached),
                "min_clearance_median": float(g["min_clearance"].median()),
                "infeasible_step_share": float(
                    g["qp_infeasible_steps"].sum() / max(g["n_steps"].sum(), 1)
                ),
                "solve_median_us": float(g["solve_time_median_us"].median()),
                "solve_p95_us": float(g["solve_time_p95_us"].median()),
                "solve_shgeom_us": shifted_geometric_mean(charged) if len(charged) else np.nan,
            }
        )
    return rows


def _fmt(value, spec=".3g"):
    if value is None or (isinstance(value, float) and np.isnan(value)):
        return "-"
    return format(value, spec)


def summary_table(summary: pd.DataFrame, suite: str, table: str = ALL_STARTS) -> str:
    head = (
        "| controller | solver | n | success (95% CI) | collision | stall | timeout | "
        "errors | median time to goal [s] | median min clearance | infeasible steps | "
        "solve median / p95 [us] | shifted geo. mean (rel.) |"
    )
    lines = [head, "|" + "---|" * 13]
    rows = summary[(summary["suite"] == suite) & (summary["table"] == table)]
    for r in rows.to_dict("records"):
        ttg = _fmt(r["time_to_goal_median"], ".2f")
        if r["time_to_goal_excluded"]:
            ttg += f" ({r['time_to_goal_excluded']} excl.)"
        lines.append(
            f"| {r['controller']} | {r['solver']} | {r['n']} | "
            f"{r['success_rate']:.0%} ({r['success_lo']:.0%}-{r['success_hi']:.0%}) | "
            f"{r['collision_rate']:.0%} | {r['stall_rate']:.0%} | {r['timeout_rate']:.0%} | "
            f"{r['errors']} | {ttg} | {_fmt(r['min_clearance_median'])} | "
            f"{r['infeasible_step_share']:.1%} | "
            f"{_fmt(r['solve_median_us'], '.0f')} / {_fmt(r['solve_p95_us'], '.0f')} | "
            f"{_fmt(r['solve_shgeom_rel'], '.2f')} |"
        )
    return "\n".join(lines)


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


FIGURES = {"formats": ("png",), "dpi": 110}  # set by write_report for one report


def _save(fig, path: Path) -> str:
    from cdfbench.report.plots import save_figure

    return save_figure(fig, path.parent, path.stem, FIGURES["formats"], FIGURES["dpi"])


def scenario_of(suite: str, seed: int, name: str):
    """Rebuild a result row's scenario (for drawing its obstacles), or None."""
    from cdfbench.bench.scenario_files import load_scenario
    from cdfbench.bench.suites import SUITES, suite_scenarios

    try:
        scenarios = suite_scenarios(suite, int(seed)) if suite in SUITES else [load_scenario(suite)]
    except Exception:  # a moved scenario file only costs its figure
        return None
    return next((s for s in scenarios if s.name == name), None)


def _main_solver(rows: pd.DataFrame) -> str:
    """The solver that ran the most of a controller's starts: its main solver (the others
    ran the solver study's first start only)."""
    counts = rows["solver"].value_counts()
    return str(sorted(counts.index[counts == counts.max()])[0])


def paths_figures(frame: pd.DataFrame, paths_dir: Path) -> list[tuple[str, str, object]]:
    """Paths of every controller with its main solver: one figure per paper scenario, a
    grid of random fields; (name, file stem, figure) each."""
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    from cdfbench.report.plots import (
        MAX_COLUMNS,
        controller_colour,
        controller_dash,
        draw_obstacles,
        panel_grid,
    )
    from cdfbench.report.study_figures import figure_legend

    out = []
    ran = frame[frame["status"] != "not_applicable"]
    groups = list(ran.groupby(["suite", "seed", "scenario"], sort=False))
    randoms = [
        g for g in groups if g[0][0] == "random_obstacles" and g[0][2].endswith("single_integrator")
    ][:6]
    others = [g for g in groups if g[0][0] != "random_obstacles"]
    status_handles = [
        Line2D([], [], color=_status_colour(s), label=s)
        for s in ("reached", "collision", "stalled", "timeout")
    ]
    for (suite, seed, name), g in others:
        scenario = scenario_of(suite, seed, name)
        if scenario is None:
            continue
        controllers = list(dict.fromkeys(g["controller"]))
        cols = min(MAX_COLUMNS, len(controllers))
        fig = Figure(figsize=(3.8 * cols, 3.6 * -(-len(controllers) // cols) + 0.6),
                     layout="constrained")  # fmt: skip
        axes = panel_grid(fig, len(controllers))
        for ax, controller in zip(axes, controllers):
            rows = g[g["controller"] == controller]
            solver = _main_solver(rows)
            for r in rows[rows["solver"] == solver].to_dict("records"):
                path = paths_dir / f"{r['run_id']}.npy"
                if path.exists():
                    p = np.load(path)
                    ax.plot(p[:, 0], p[:, 1], lw=1.1, color=_status_colour(r["status"]))
                    ax.plot(p[0, 0], p[0, 1], "o", ms=3, color="k")
            draw_obstacles(ax, scenario.obstacles)
            ax.plot(*scenario.target[:2], "*", color="limegreen", ms=12, mec="k", zorder=6)
            ax.set(title=f"{controller} ({solver})", aspect="equal", xlabel="$x_1$",
                   ylabel="$x_2$")  # fmt: skip
            ax.tick_params(labelsize=7)
        fig.legend(handles=status_handles, loc="outside lower center", ncols=4, fontsize=7,
                   frameon=False)  # fmt: skip
        fig.suptitle(f"{name}: every start's path, coloured by outcome", fontsize=9)
        out.append((name, f"paths_{name}", fig))
    if randoms:
        controllers = list(dict.fromkeys(pd.concat([g for _, g in randoms])["controller"]))
        cols = min(3, len(randoms))
        rows_n = int(np.ceil(len(randoms) / cols))
        fig = Figure(figsize=(4.4 * cols, 3.5 * rows_n + 0.6), layout="constrained")
        axes = np.atleast_1d(fig.subplots(rows_n, cols)).ravel()
        for ax, ((suite, seed, name), g) in zip(axes, randoms):
            scenario = scenario_of(suite, seed, name)
            for controller in controllers:
                rows = g[g["controller"] == controller]
                if rows.empty:
                    continue
                solver = _main_solver(rows)
                for i, r in enumerate(rows[rows["solver"] == solver].to_dict("records")):
                    path = paths_dir / f"{r['run_id']}.npy"
                    if path.exists():
                        p = np.load(path)
                        colour = controller_colour(controller)
                        ax.plot(p[:, 0], p[:, 1], ls=controller_dash(controller), lw=1.0,
                                color=colour, label=controller if i == 0 else None)  # fmt: skip
                        if r["status"] != "reached":  # where a failed run ended
                            ax.plot(p[-1, 0], p[-1, 1], "x", ms=5, mew=1.4, color=colour)
            if scenario is not None:
                draw_obstacles(ax, scenario.obstacles)
                ax.plot(*scenario.target[:2], "*", color="limegreen", ms=11, mec="k", zorder=6)
            ax.set(title=name, aspect="equal", xlabel="$x_1$", ylabel="$x_2$")
            ax.tick_params(labelsize=7)
        for ax in axes[len(randoms) :]:
            ax.set_axis_off()
        figure_legend(fig)
        fig.suptitle("random fields (single integrator): x marks where a failed run ended",
                     fontsize=9)  # fmt: skip
        out.append(("random_obstacles", "paths_random_fields", fig))
    return out


def _status_colour(status: str) -> str:
    return {"reached": "tab:green", "collision": "tab:red", "stalled": "tab:orange"}.get(
        status, "0.5"
    )


STUDY_FILES = ("findings.md", "leaderboard.csv", "comparisons.csv", "perf.txt")  # not sections
GRID_REPORT = "grid.md"
GRID_ORDER = 20  # grid.md's place among the parts in README.md's contents


def _bring_studies(source: Path, out: Path) -> None:
    """A report rebuilt elsewhere is complete: the run's study sections (and the figures
    they show) are copied from the run's reports directory when ``out`` has none."""
    import re
    import shutil

    if not source.is_dir() or source.resolve() == out.resolve():
        return
    for name in [*STUDY_FILES, *(section.name for section in read_sections(source))]:
        if (out / name).exists() or not (source / name).exists():
            continue
        shutil.copyfile(source / name, out / name)
        for figure in re.findall(r"\(figures/([^)]+)\)", (source / name).read_text()):
            if (source / "figures" / figure).exists():
                shutil.copyfile(source / "figures" / figure, out / "figures" / figure)


def provenance() -> list[tuple[str, str]]:
    """The command line and the git commit (when run in a repository), for the report's
    header; the versions come from the results' record (``software_statement``)."""
    import subprocess

    try:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, timeout=5
        )
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=5,
        )
        git = commit.stdout.strip() + (" (with local changes)" if dirty.stdout.strip() else "")
        git = git if commit.returncode == 0 else "not a git repository"
    except (OSError, subprocess.SubprocessError):
        git = "git not available"
    from_cli = "cdfbench" in sys.argv[0] and Path(sys.argv[0]).name in ("__main__.py", "cdfbench")
    command = " ".join(["python -m cdfbench", *sys.argv[1:]]) if from_cli else "(Python API)"
    return [("command", f"`{command}`"), ("git commit", git)]


def software_statement(results_csv: Path) -> str:
    """The versions recorded beside the results files (their ``versions.toml``): one
    statement when every file was written by the same software, else one per file."""
    root = results_csv.parent
    records = {
        str((path.parent / name).relative_to(root.parent)): versions
        for path in sorted(root.rglob("versions.toml"))
        for name, versions in recorded_tables(path.parent).items()
    }
    if not records:
        return f"not recorded (no `{root / 'versions.toml'}`)"
    distinct = {summarise_versions(v): v for v in records.values()}
    if len(distinct) == 1:
        ((text, was),) = distinct.items()
        changed = version_differences(was, running_versions())
        now = f"; the report's own software differs: {'; '.join(changed)}" if changed else ""
        return f"{text}, for every results file{now}"
    return "<br>".join(f"`{name}`: {summarise_versions(v)}" for name, v in records.items())


def _radii(runs: pd.DataFrame, column: str) -> dict[str, list[float]]:
    """The distinct values of ``column`` per suite (NaN dropped)."""
    out = {}
    for suite, values in runs.groupby("suite", sort=False)[column]:
        out[suite] = sorted({float(v) for v in pd.to_numeric(values) if v == v})
    return out


def handover_statement(runs: pd.DataFrame) -> str:
    """The hand-over policy the runs used, read from their rows: one radius per scenario
    for every controller, or the scenarios where controllers differ."""
    if not len(runs) or "handover_radius" not in runs:
        return "no runs"
    radius = pd.to_numeric(runs["handover_radius"])
    uneven = []
    for scenario, group in runs.assign(radius=radius).groupby("scenario", sort=False):
        if group["radius"].nunique(dropna=True) > 1:  # no hand-over (NaN: the nominal) is none
            per = {c: sorted(set(g.fillna(-1.0))) for c, g in group.groupby("controller")["radius"]}
            uneven.append(f"{scenario}: " + ", ".join(f"{c} {v}" for c, v in per.items()))
    if uneven:
        return "UNEVEN: controllers hand over at different radii in " + "; ".join(uneven[:5])
    by_suite = _radii(runs, "handover_radius")
    parts = ", ".join(f"{s} {'/'.join(f'{v:g}' for v in r) or 'none'}" for s, r in by_suite.items())
    never = sorted(c for c, g in runs.assign(radius=radius).groupby("controller")["radius"]
                   if g.isna().all())  # fmt: skip
    return (
        "every controller hands over to the LQR u = u_eq - K (x - x_T) (the native car "
        "CBF-QP: to its nominal, unfiltered) within the same radius of the target in each "
        f"scenario: {parts}"
        + (f"; no hand-over: {', '.join(never)} (the LQR itself)" if never else "")
    )


def write_report(
    results_csv="results/results.csv",
    out_dir="reports",
    *,
    formats=("png",),
    dpi: int = 110,
    log=None,
) -> Path:
    """Write ``out_dir/README.md`` (the study's leaderboard and findings when the run wrote
    them, links to the parts, the setup), ``grid.md`` (the grid's tables and the sections
    of the other studies' files), ``summary.csv`` and ``figures/`` (each figure in every
    one of ``formats``) from the results file; return the path of README.md. ``log``: told
    what is being written once the results file is read and checked."""
    FIGURES.update(formats=tuple(formats), dpi=dpi)
    results_csv = Path(results_csv)
    frame = _checked_results(results_csv)
    if log is not None:
        log(f"the report of {len(frame)} runs of {results_csv} into {out_dir}/ (seconds)")
    setup = _setup(frame, results_csv)  # before this report's own files change the tree
    out = Path(out_dir)
    fig_dir = out / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    _bring_studies(results_csv.parent.parent / "reports", out)
    summary = summarise(frame)
    tmp = out / "summary.csv.tmp"
    summary.to_csv(tmp, index=False)
    os.replace(tmp, out / "summary.csv")
    lines = [*_grid_tables(summary), *_failures(frame)]
    lines += _figures(summary, frame, fig_dir, results_csv.parent / "paths")
    sections = read_sections(out)
    for section in (s for s in sections if s.place == "grid"):  # each study's, as written
        lines += [f"## {section.title}", "", section.body.rstrip("\n"), ""]
    _write_atomic(out / GRID_REPORT, "\n".join(lines))
    report = out / "README.md"
    _write_atomic(report, "\n".join(_index(out, setup, sections)))
    return report


def _checked_results(results_csv: Path) -> pd.DataFrame:
    """The results file, refused when it holds no runs or two versions of one scenario."""
    frame = read_results(results_csv)
    if frame.empty:  # a 0-byte file or a header alone: nothing to tabulate
        raise ResultsError(
            f"{results_csv}: holds no runs; run `python -m cdfbench run` first (or give the "
            "results of a run that finished some)"
        )
    hashes = frame.groupby(["suite", "scenario"])["scenario_hash"].nunique()
    if (hashes > 1).any():
        names = ", ".join(f"{s}/{n}" for s, n in hashes[hashes > 1].index[:5])
        raise ResultsError(
            f"{results_csv} holds runs of different versions of the same scenario ({names}); "
            "the report will not pool them: rerun with `run --rerun`, or split the file"
        )
    return frame


def _setup(frame: pd.DataFrame, results_csv: Path) -> list[tuple[str, str]]:
    """The setup table's rows: software, machine, the grid, its runs and conventions."""
    versions = {}
    for solver, version in (
        frame[["solver", "solver_version"]].drop_duplicates().itertuples(index=False)
    ):
        if solver != "none":
            versions[solver] = version if isinstance(version, str) else ""
    first = frame.iloc[0] if len(frame) else {}
    runs = frame[frame["status"] != "not_applicable"]
    return [
        ("date", dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")),
        ("cdfbench", first.get("cdfbench_version", "")),
        ("qpsolvers", first.get("qpsolvers_version", "")),
        ("solvers", ", ".join(f"{k} {v}" for k, v in sorted(versions.items()))),
        ("python", first.get("python", "")),
        *provenance(),
        ("software of the results", software_statement(results_csv)),
        ("CPU of the report", f"{cpu_name()} ({os.cpu_count()} cores)"),
        (
            "grid",
            f"suites {sorted(frame['suite'].unique())}; controllers "
            f"{sorted(frame['controller'].unique())}; "
            f"seeds {sorted(int(s) for s in frame['seed'].unique())}",
        ),
        (
            "runs",
            f"{len(runs)} run, {len(frame) - len(runs)} not applicable (results: `{results_csv}`)",
        ),
        ("hand-over", handover_statement(runs[runs["status"] != "error"])),
        (
            "body radius",
            ", ".join(
                f"{s} {'/'.join(f'{v:g}' for v in r)}"
                for s, r in _radii(runs, "body_radius").items()
            )
            + " (0: a point, the paper's model)",
        ),
    ]


def _index(out: Path, header: list[tuple[str, str]], sections) -> list[str]:
    """README.md: the findings (when the study wrote them), the contents (grid.md and the
    parts the studies wrote), the setup."""
    index = [
        "# cdfbench report",
        "",
        "Generated by `python -m cdfbench report` from the results file; do not edit.",
        "",
    ]
    findings_md = out / "findings.md"
    if findings_md.exists():
        index += [findings_md.read_text().rstrip(), ""]
    stitched = [s.title[0].lower() + s.title[1:] for s in sections if s.place == "grid"]
    grid = ", ".join(["the grid (suites x controllers x solvers), its failures, paths",
                      *stitched])  # fmt: skip
    parts = [(s.order, s.name, s.summary) for s in sections if s.place == "part"]
    index += ["## Contents", ""]
    index += [f"- [{name}]({name}): {what}"
              for _, name, what in sorted([*parts, (GRID_ORDER, GRID_REPORT, grid)])]  # fmt: skip
    index += ["", "## Setup", "", "| | |", "|---|---|"]
    index += [f"| {k} | {v} |" for k, v in header]
    index.append("")
    return index


def _grid_tables(summary: pd.DataFrame) -> list[str]:
    """grid.md's opening and its tables, a section per suite (and its solver study)."""
    lines = [
        "# The benchmark grid",
        "",
        "Generated by `python -m cdfbench report` from the results file; do not edit. "
        "The setup is in [README.md](README.md).",
        "",
        "Success = reached the goal tolerance within the horizon. Rates carry their "
        "n and a 95% Wilson interval. Medians of time to goal are over the runs that "
        "reached (the others are counted as excluded). Solve times are per QP step, "
        "in microseconds: the median over runs of each run's median and p95; the shifted "
        "geometric mean (shift 10 us, runs that errored charged 1 s) is relative to the "
        "best row of the suite. Columns are defined in `docs/results.md`.",
        "",
    ]
    for suite in dict.fromkeys(summary["suite"]) if len(summary) else []:
        lines += [f"## {suite}", "", summary_table(summary, suite), ""]
        study = summary[(summary["suite"] == suite) & (summary["table"] == SOLVER_STUDY)]
        if len(study):
            lines += [
                "Solver study: every solver of a controller on the same runs, the starts all "
                "of them ran on (the default run gives the qpsolvers backends the first start "
                "of each scenario; `--study-starts all` gives them every start).",
                "",
                summary_table(summary, suite, SOLVER_STUDY),
                "",
            ]
    return lines


def _failures(frame: pd.DataFrame) -> list[str]:
    """The failed runs by cause, the pairs not applicable, the runs that errored."""
    lines = []
    failed = frame[~frame["status"].isin(["reached", "not_applicable", "error"])]
    if len(failed) and "failure_cause" in failed:
        table = failed.groupby(["suite", "controller"])["failure_cause"].value_counts()
        lines += [
            "## Why runs failed",
            "",
            "Each failed run of the grid by cause (`docs/study.md`, failure causes; the "
            "study's and the basin maps' failures are tabulated with them):",
            "",
            "| suite | controller | failed | causes |",
            "|---|---|---|---|",
        ]
        for (suite, controller), group in table.groupby(level=[0, 1]):
            causes = ", ".join(f"{c.replace('_', ' ')} {n}" for (_, _, c), n in group.items())
            lines.append(f"| {suite} | {controller} | {int(group.sum())} | {causes} |")
        lines.append("")
    na = frame[frame["status"] == "not_applicable"]
    if len(na):
        pairs = sorted({f"{c} on {s}" for c, s in zip(na["controller"], na["system"])})
        lines += [f"Not applicable (recorded, not run): {', '.join(pairs)}.", ""]
    errors = frame[frame["status"] == "error"]
    if len(errors):
        lines += ["Runs that ended in error:", ""]
        lines += [
            f"- {r['scenario']} / {r['controller']} / {r['solver']}: {r['error_type']}: "
            f"{r['error_msg']}"
            for r in errors.head(20).to_dict("records")
        ]
        lines += [""]
    return lines


def _figures(summary: pd.DataFrame, frame: pd.DataFrame, fig_dir: Path, paths: Path) -> list[str]:
    """The grid's figures: success rates, solve times, the paths of each scenario."""
    from cdfbench.report.plots import plot_solve_times, plot_success_rates

    lines = ["## Figures", ""]
    if len(summary):
        main = summary[summary["table"] == ALL_STARTS]
        rates = _save(plot_success_rates(main), fig_dir / "success_rates.png")
        times = _save(plot_solve_times(frame), fig_dir / "solve_times.png")
        lines += [
            f"![success rates](figures/{rates})",
            "",
            f"![solve times](figures/{times})",
            "",
        ]
    for name, stem, fig in paths_figures(frame, paths):
        file = _save(fig, fig_dir / f"{stem}.png")
        lines += [f"### Paths: {name}", "", f"![{name}](figures/{file})", ""]
    return lines
