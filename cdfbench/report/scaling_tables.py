"""The n-D scaling section: success against the dimension n with field-resampled intervals
and the paired differences against QP-CDF (the robustness tables' format), and the
per-step cost of each way beside its QP's size, from the CSVs of
:func:`cdfbench.studies.scaling_study.run_scaling`."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from cdfbench.report.plots import save_figure
from cdfbench.report.robustness_tables import plot_rates, summarise, sweep_markdown
from cdfbench.report.sections import write_section

QP_VARIABLES = {"qp_cdf": lambda n: (n + 1) * n + 1, "clf_cbf_qp": lambda n: n + 1}


def cost_markdown(costs: pd.DataFrame) -> list[str]:
    """The per-step cost table: one row per n, a column per way, the QP sizes and the ratio
    of CLF-CBF-QP to QP-CDF through the same solver."""
    ways = list(dict.fromkeys(costs["way"]))
    wide = costs.pivot(index="n", columns="way", values="seconds")[ways] * 1e6
    shared = sorted({w.split(", ")[1] for w in ways if w.startswith("clf_cbf_qp")}
                    & {w.split(", ")[1] for w in ways if w.startswith("qp_cdf")})  # fmt: skip
    lines = [
        "Median microseconds per control call at states in the sensing shells of each "
        "dimension's first field (the ways take turns per state, so machine noise hits all "
        "of them alike), through the solvers named, like for like, not the runs' own; QP "
        "variables: QP-CDF (n + 1) n + 1 (the input at the n + 1 points of the trace's "
        "differences and the margin), CLF-CBF-QP n + 1 (the input and the CLF's relaxation).",
        "",
        "| n | QP-CDF variables | CLF-CBF-QP variables | "
        + " | ".join(ways)
        + "".join(f" | CLF-CBF-QP / QP-CDF ({s})" for s in shared)
        + " |",
        "|" + "---|" * (3 + len(ways) + len(shared)),
    ]
    for n, row in wide.iterrows():
        ratios = "".join(f" | {row[f'clf_cbf_qp, {s}'] / row[f'qp_cdf, {s}']:.2f}" for s in shared)
        cells = " | ".join(f"{row[w]:.1f}" for w in ways)
        sizes = f"{QP_VARIABLES['qp_cdf'](n)} | {QP_VARIABLES['clf_cbf_qp'](n)}"
        lines.append(f"| {n} | {sizes} | {cells}{ratios} |")
    return lines + [""]


def write_scaling_report(runs_csv, costs_csv, out: Path, *, formats=("png",), dpi=150) -> Path:
    """``out`` (``reports/scaling.md``), its figure beside it in ``figures/``."""
    out = Path(out)
    fig_dir = out.parent / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    runs = pd.read_csv(runs_csv)
    costs = pd.read_csv(costs_csv)
    tuned = sorted(c for c, g in runs.groupby("controller") if (g["params"] != "{}").any())
    rest = sorted(set(runs["controller"]) - set(tuned))
    which = (f"{', '.join(tuned)} with the parameters each chose on the planar random "
             "training fields (no tuning per n)" if tuned else "")  # fmt: skip
    if rest:
        which += ("; " if which else "") + f"{', '.join(rest)} with their defaults"
    solvers = runs.groupby(["controller", "dimension"])["solver"].agg(
        lambda s: ", ".join(sorted(set(s)))
    )
    switched = [
        f"{name} through " + ", ".join(f"{v} at n = {n}" for n, v in g.droplevel(0).items())
        for name, g in solvers.groupby(level=0)
        if g.nunique() > 1
    ]
    fig = plot_rates(summarise(runs), "n-D single integrator: rates against the dimension n")
    name = save_figure(fig, fig_dir, "scaling_dimension", formats, dpi)
    one = runs[runs["controller"] == runs["controller"].iloc[0]]
    blocked = one.groupby("dimension")["line_blocked"].mean()
    shares = ", ".join(f"{100 * v:.0f}% at n = {n}" for n, v in blocked.items())
    lines = [
        "## The n-D single integrator: scaling with the dimension",
        "",
        "Random sphere fields whose obstacles and starts keep near the axis to the goal "
        f"(`docs/study.md`, n-D scaling; decisions N1-N2): the straight way is blocked from "
        f"{shares} of the starts. Controllers: {which}."
        + (f" Solvers: {'; '.join(switched)} (the same QP)." if switched else ""),
        "",
    ]
    lines += sweep_markdown(runs, name, title="### Success against the dimension n")
    lines += ["### Per-step cost against the dimension n", ""] + cost_markdown(costs)
    write_section(
        out,
        "\n".join(lines),
        title="n-D scaling",
        summary="the n-D single integrator",
        place="part",
        order=40,
    )
    return out


__all__ = ["cost_markdown", "write_scaling_report"]
