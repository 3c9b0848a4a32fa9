"""``reports/study.md`` and ``reports/findings.md`` from the study's files: the tables of
:mod:`cdfbench.report.study_tables`, the opening of :mod:`cdfbench.report.findings`, the
figures of :mod:`cdfbench.report.study_figures`."""

from __future__ import annotations

import json
import math
from collections import namedtuple
from pathlib import Path

import pandas as pd

from cdfbench.report.findings import (
    findings_markdown,
    leaderboard_markdown,
    leaderboard_rows,
    primary_family,
)
from cdfbench.report.plots import save_figure
from cdfbench.report.sections import write_section
from cdfbench.report.solvability import solvable_lines
from cdfbench.report.study_figures import plot_difficulty, plot_pareto, plot_profiles
from cdfbench.report.study_tables import (
    BARRIER_REFERENCE,
    EQUAL_RATES,
    HL_RESAMPLES,
    REFERENCE,
    RESAMPLES,
    SETTINGS,
    _num,
    _pct,
    _profiles,
    barrier_rivals,
    causes_markdown,
    controller_summary,
    navigation_kappa_markdown,
    pair_level_markdown,
    paired_markdown,
    paired_table,
    summary_markdown,
    tuning_table,
)


def write_study_report(study_dir, reports_dir, *, formats=("png",), dpi=150,
                       map_=None) -> Path:  # fmt: skip
    """Write ``reports/study.md`` (tables, figures) and ``reports/findings.md`` (the
    leaderboard and the findings that open the report) from the study's files; return the
    path of study.md. ``map_(function, tasks)``: the systems' sections (their bootstraps
    and figures, a minute and a half of one core) computed elsewhere, in order, as the
    study's workers do; default here, one after another."""
    study_dir, reports = Path(study_dir), Path(reports_dir)
    fig_dir = reports / "figures"
    runs = pd.read_csv(study_dir / "runs.csv", low_memory=False)  # one type per column
    meta = json.loads((study_dir / "study.json").read_text())
    tuning_csv = study_dir / "tuning.csv"
    tuning = pd.read_csv(tuning_csv) if meta["tuned"] and tuning_csv.exists() else None
    for old in fig_dir.glob("study_*.*"):  # figures of an earlier study's systems
        old.unlink()
    figures = (fig_dir, formats, dpi)
    sections, reported, boards, runs_by_system, setting_of = [], {}, {}, {}, {}
    systems = list(dict.fromkeys(runs["system"]))
    by_system = {system: runs[runs["system"] == system] for system in systems}
    tasks = [(system, by_system[system], meta, figures) for system in systems]
    parts = (map_ or _serial)(_system_task, tasks)
    for system, part in zip(systems, parts, strict=True):
        sys_runs = by_system[system]
        sections += part.lines
        setting_of[system], runs_by_system[system] = part.setting, sys_runs
        reported[system], boards[system] = part.reported, part.board
    family = primary_family(reported)
    head = [
        *leaderboard_markdown(boards, setting_of),
        *findings_markdown(family, runs_by_system, setting_of, boards),
    ]
    tuning_lines = [] if tuning is None else _tuning_section(tuning, meta, figures)
    kappa_csv = study_dir / "nav_kappa.csv"
    kappa_lines = navigation_kappa_markdown(pd.read_csv(kappa_csv)) if kappa_csv.exists() else []
    body = [
        "## Comparison study",
        "",
        "Every controller on the same (scene, start) pairs, per system; "
        "columns are defined in `docs/results.md` (study section).",
        "",
        *sections,
        *kappa_lines,
        *tuning_lines,
    ]
    reports.mkdir(parents=True, exist_ok=True)
    write_opening_tables(boards, setting_of, family, reports)
    (reports / "findings.md").write_text("\n".join(head) + "\n")
    path = reports / "study.md"
    write_section(
        path,
        "\n".join(body),
        title="Comparison study",
        place="part",
        order=10,
        summary="the comparison study: every controller per system, all paired tables, tuning",
    )
    return path


def _serial(function, tasks) -> list:
    return [function(task) for task in tasks]


def _system_task(task) -> SystemSection:
    """:func:`_system_section` of one ``(system, runs, meta, figures)`` task (on a worker)."""
    return _system_section(*task)


# one system's part of the study report: its lines, the setting it reports (the last
# run: tuned, or defaults), its paired table against QP-CDF there, its leaderboard rows
SystemSection = namedtuple("SystemSection", "lines setting reported board")


def _system_section(system: str, sys_runs: pd.DataFrame, meta: dict, figures) -> SystemSection:
    """One system's tables and figures (``figures``: directory, formats, dpi)."""
    summary = controller_summary(sys_runs)
    settings = [s for s in SETTINGS if s in set(sys_runs["setting"])]
    paired = {
        s: paired_table(sys_runs, s) for s in settings if REFERENCE in set(sys_runs["controller"])
    }
    last = settings[-1]
    clusters = sys_runs["cluster"].nunique()
    per = len(sys_runs) // max(1, len(summary))
    unit = "starts of the one scene" if system == "duffing" else "fields"
    sized = meta.get("sizes", {}).get(system, meta["size"])
    lines = [
        f"### {system}",
        "",
        f"{per:,} starts per row: "
        + (
            f"{sized['fields'] * sized['starts']:,} seeded starts of the paper's scene"
            if system == "duffing"
            else f"{sized['fields']} fields x {sized['starts']} starts"
        )
        + f", seed {meta['eval_seed']}. Intervals: 95% percentile bootstrap over the "
        f"{clusters} {unit} ({RESAMPLES} resamples); {EQUAL_RATES}.",
        "",
        *solvable_lines(sys_runs[sys_runs["setting"] == last]),
        *summary_markdown(summary),
        "",
    ]
    lines += _paired_lines(paired, unit, per)
    versus = barrier_rivals(sys_runs["controller"])
    if BARRIER_REFERENCE in set(sys_runs["controller"]) and versus:
        against_clf = paired_table(sys_runs, last, BARRIER_REFERENCE, versus)
        lines += [
            f"Paired, {last} parameters, {BARRIER_REFERENCE} against the other baselines "
            f"(differences are {BARRIER_REFERENCE} minus the other; columns as above):",
            "",
            *paired_markdown(against_clf, BARRIER_REFERENCE),
            "",
        ]
    lines += _mdd_lines(paired, per, clusters, unit)
    tuned = tuning_table(sys_runs) if "tuned" in settings else None
    if tuned is not None and len(tuned):
        lines += [
            "Tuned against defaults, each controller on the same starts:",
            "",
            *paired_markdown(tuned.rename(columns={"controller": "c"}), "tuned", "c"),
            "",
        ]
    causes = causes_markdown(sys_runs)
    if causes:
        lines += [
            "Failed runs by cause (a trap of rho, a boundary equilibrium, sliding along the "
            "infeasible set, a periodic tail, creeping, moving, or stopped elsewhere; "
            "thresholds in `docs/study.md`):",
            "",
            *causes,
            "",
        ]
    lines += _system_figures(system, sys_runs[sys_runs["setting"] == last], last, figures)
    board = leaderboard_rows(sys_runs, summary, last)
    return SystemSection(lines, last, paired.get(last), board)


def _paired_lines(paired: dict, unit: str, per: int) -> list[str]:
    """The paired tables against QP-CDF, each setting's primary and pair-level ones."""
    lines = []
    for setting, table in paired.items():
        if not len(table):
            continue
        lines += [
            f"Paired, {setting} parameters (differences are {REFERENCE} minus the other). "
            f"Success by the primary analysis: the interval inverts the sign-flip test "
            f"across the {unit}, which gives the p; fields differ: those whose mean "
            f"paired difference is not 0, and which way. Metric columns: Hodges-Lehmann "
            f"shift [bootstrap 95% CI over the {unit}, {HL_RESAMPLES} resamples] (pairs "
            f"both reached), the signed-rank p across the {unit}. Holm within the table, "
            "per kind (the success tests; the metrics' tests; the pair-level tests):",
            "",
            *paired_markdown(table),
            "",
            f"Supplementary, pair-level ({setting}): these tests take the {per:,} starts "
            f"as independent, which the starts of one field are not (they share its "
            "obstacles), so their p-values overstate the evidence; Holm within the table:",
            "",
            *pair_level_markdown(table),
            "",
        ]
    return lines


def _mdd_lines(paired: dict, per: int, clusters: int, unit: str) -> list[str]:
    """The largest minimum detectable difference of the paired tables."""
    mdds = [m for t in paired.values() if len(t) for m in t["mdd"] if math.isfinite(m)]
    if not mdds:
        return []
    return [
        f"MDD: the smallest difference in success rate these {per:,} pairs detect at "
        "alpha 0.05 with power 0.8 by a Wald test with the field bootstrap's standard "
        "error (2.80 SE; '-' where no pair is discordant); at most "
        f"{100 * max(mdds):.1f} pp here: the {clusters} {unit}, not the {per:,} starts, set "
        "it.",
        "",
    ]


def _system_figures(system: str, shown: pd.DataFrame, setting: str, figures) -> list[str]:
    """Success by difficulty (not for the one Duffing scene) and performance profiles."""
    fig_dir, formats, dpi = figures
    lines = []
    if system != "duffing":
        fig = plot_difficulty(shown, f"{system}: success by difficulty ({setting})")
        name = save_figure(fig, fig_dir, f"study_difficulty_{system}", formats, dpi)
        lines += [f"![difficulty {system}](figures/{name})", ""]
    fig = plot_profiles(_profiles(shown), f"{system}: performance profiles ({setting})")
    name = save_figure(fig, fig_dir, f"study_profiles_{system}", formats, dpi)
    return lines + [f"![profiles {system}](figures/{name})", ""]


def _tuning_section(tuning: pd.DataFrame, meta: dict, figures) -> list[str]:
    """The tuning rule, each system's chosen configurations, and the Pareto fronts."""
    fig_dir, formats, dpi = figures
    size = meta["size"]
    chosen = tuning[tuning["chosen"]]
    tuning_lines = [
        "### Tuning",
        "",
        f"Every controller ran {size['budget']} configurations (its defaults and a seeded "
        f"Latin hypercube over the ranges of `docs/study.md`) on "
        f"{size['train_fields']} x {size['train_starts']} training starts (seeds "
        f"{', '.join(map(str, meta.get('train_seeds', [meta['train_seed']])))}). The "
        "plateau: the configurations with the fewest collisions, then the highest success, "
        "whose mean time (failures charged at the horizon) is within "
        f"{meta.get('time_tolerance', 0.01):.0%} of the best of them, which the training "
        "set cannot tell apart; of those, the largest median clearance is chosen "
        "(decision V3)"
        + (
            f", clearances within {meta['clearance_tolerance']:.0%} of the largest "
            "counting as equal (decision V8)"
            if "clearance_tolerance" in meta
            else ""
        )
        + ". A choice with a parameter at its range's edge (the outer 5% of the "
        "log range) is probed: that parameter moved to 15% of the range from its near bound, "
        "on the same training starts, and the choice made again, a full tie going to the "
        "configuration with fewer parameters at an edge and a probe whose time the training "
        "fields cannot separate from the choice's (Wilcoxon signed-rank across fields, "
        "p >= 0.05) joining the plateau (at most 4 probes per "
        "controller, on top of the budget); an edge stays only when its probe loses, or "
        "when the probes ran out (decision V7). "
        "Written to `results/tuned.toml`.",
        "",
        "| system | controller | chosen parameters | at a range's edge, and why | training "
        "success | collisions | mean time, failures at the horizon [s] | plateau (configs; "
        "each parameter's range over it) | time paid for the margin [s] |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in chosen.to_dict("records"):
        params = json.loads(r["params"]) or "defaults"
        edge = r["at_edge"] if isinstance(r["at_edge"], str) and r["at_edge"] else "-"
        why = r.get("edge_evidence")
        if edge != "-" and isinstance(why, str) and why:
            edge = why  # each edge parameter with how its inward probe lost (V7)
        tuning_lines.append(
            f"| {r['system']} | {r['controller']} | {params} | {edge} | "
            f"{_pct(r['success'])} | {r['collisions']} | {_num(r['time_charged'])} | "
            f"{r.get('plateau_ranges', '-')} | {_num(r.get('time_for_margin', math.nan))} |"
        )
    tuning_lines += [
        "",
        "A wide plateau means the training set cannot single out one configuration: the "
        "tuned row is one of many equally good ones, chosen for its margin.",
    ]
    name = save_figure(plot_pareto(tuning), fig_dir, "study_pareto", formats, dpi)
    return tuning_lines + ["", f"![tuning Pareto fronts](figures/{name})", ""]


LEADERBOARD_COLUMNS = ["system", "setting", "controller", "success", "success_lo", "success_hi",
                       "collided", "collided_hi", "time_success_median", "regime",
                       "min_clearance_median", "step_time_us", "best"]  # fmt: skip
COMPARISON_COLUMNS = ["system", "against", "n", "success_a", "success_b", "difference",
                      "difference_lo", "difference_hi", "fields", "fields_a", "fields_b",
                      "p_success_fields", "p_family", "a_only", "b_only", "p_success"]  # fmt: skip


def write_opening_tables(boards, settings, family, reports: Path) -> None:
    """The leaderboard and the primary family as data (``leaderboard.csv``,
    ``comparisons.csv``), for ``report --latex`` and anyone re-deriving the findings."""
    rows = [{"system": s, "setting": settings[s], **r} for s, rs in boards.items() for r in rs]
    board = pd.DataFrame(rows).reindex(columns=LEADERBOARD_COLUMNS)
    board.to_csv(reports / "leaderboard.csv", index=False)
    family.reindex(columns=COMPARISON_COLUMNS).to_csv(reports / "comparisons.csv", index=False)
