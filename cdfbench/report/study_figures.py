"""The study's figures: tuning Pareto fronts, success against difficulty, performance
profiles. Each takes the study's tables (``results/study/``) and returns a Figure."""

from __future__ import annotations

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.ticker import NullFormatter

from cdfbench.report.plots import MAX_COLUMNS, controller_colour, controller_dash, panel_grid

DISTANCE = "state units"


def pareto_mask(time: np.ndarray, clearance: np.ndarray) -> np.ndarray:
    """The configurations no other beats on both: shorter (or equal) time and larger (or
    equal) clearance, one of them strictly."""
    time, clearance = np.asarray(time, float), np.asarray(clearance, float)
    keep = np.ones(time.size, dtype=bool)
    for i in range(time.size):
        better = (time <= time[i]) & (clearance >= clearance[i])
        strictly = (time < time[i]) | (clearance > clearance[i])
        keep[i] = not np.any(better & strictly)
    return keep


def plot_pareto(tuning: pd.DataFrame) -> Figure:
    """Per system, every configuration's mean time (failures charged at the horizon)
    against its median minimum clearance; the front drawn, defaults and choice marked."""
    systems = list(dict.fromkeys(tuning["system"]))
    cols = min(MAX_COLUMNS, len(systems))
    rows_n = -(-len(systems) // cols)
    fig = Figure(figsize=(3.9 * cols, 3.4 * rows_n + 0.9), layout="constrained")
    for ax, system in zip(panel_grid(fig, len(systems)), systems):
        everything = tuning[tuning["system"] == system]
        rows = everything[everything["success"] > 0]  # a configuration that never reached
        hidden = len(everything) - len(rows)  # has no time; its clearance says nothing
        for name, group in rows.groupby("controller", sort=False):
            colour = controller_colour(name)
            t, c = group["time_charged"].to_numpy(), group["median_clearance"].to_numpy()
            ax.scatter(t, c, s=14, color=colour, alpha=0.45)
            front = pareto_mask(t, c)
            order = np.argsort(t[front])
            ax.plot(t[front][order], c[front][order], color=colour, ls=controller_dash(name),
                    lw=1.2, label=name)  # fmt: skip
            default = group["config"].to_numpy() == 0
            ax.scatter(t[default], c[default], marker="s", s=40, facecolor="none",
                       edgecolor=colour, lw=1.4)  # fmt: skip
            chosen = group["chosen"].to_numpy(bool)
            ax.scatter(t[chosen], c[chosen], marker="*", s=120, color=colour, edgecolor="k",
                       lw=0.6, zorder=5)  # fmt: skip
        ax.scatter([], [], marker="s", facecolor="none", edgecolor="k", label="defaults")
        ax.scatter([], [], marker="*", s=80, color="0.6", edgecolor="k", label="chosen")
        ax.set_title(system + (f"\n({hidden} never reached: not drawn)" if hidden else ""),
                     fontsize=9)  # fmt: skip
        ax.set_xlabel("mean time, failures at the horizon [s]", fontsize=8)
        ax.set_ylabel(f"median min clearance [{DISTANCE}]", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    figure_legend(fig)
    return fig


def figure_legend(fig, columns: int = 6, extra=()) -> None:
    """One legend for the whole figure, below the panels (outside every data area), of
    the labels the panels drew, each once, and of the ``extra`` handles."""
    seen = {h.get_label(): h for h in extra}
    for ax in fig.axes:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            seen.setdefault(label, handle)
    if seen:
        fig.legend(list(seen.values()), list(seen), loc="outside lower center",
                   ncols=min(columns, len(seen)), fontsize=7, frameon=False)  # fmt: skip


GAP_BINS = (0.0, 0.25, 0.5, 1.0, np.inf)


def difficulty_bins(runs: pd.DataFrame) -> dict[str, pd.Series]:
    """Each run's bin of each difficulty feature (the figure's x axes)."""
    gap = pd.cut(runs["narrowest_gap"], GAP_BINS, right=False,
                 labels=["<0.25", "0.25-0.5", "0.5-1", ">=1"])  # fmt: skip
    gap = gap.cat.add_categories("none").fillna("none")
    overlaps = runs["ring_overlaps"].clip(upper=4).astype("Int64").astype(str).replace("4", "4+")
    area = pd.cut(runs["area_covered"], (0.0, 0.1, 0.15, 0.2, 1.0), right=False,
                  labels=["<0.1", "0.1-0.15", "0.15-0.2", ">=0.2"])  # fmt: skip
    return {
        "line to the goal blocked": runs["line_blocked"].map({True: "yes", False: "no"}),
        "fraction of the area covered": area.astype(str).replace("nan", "none"),
        "overlapping pairs of sensing rings": overlaps,
        "the line to the goal crosses two rings": runs["line_ring_overlap"].map(
            {True: "yes", False: "no"}
        ),
        f"narrowest gap passed [{DISTANCE}]": gap,
        "obstacles": runs["n_obstacles"].astype(str),
    }


def plot_difficulty(runs: pd.DataFrame, title: str) -> Figure:
    """Success rate by bin of each difficulty feature, one line per controller; the tick
    labels carry each bin's number of starts."""
    bins = difficulty_bins(runs)
    fig = Figure(figsize=(12.5, 7.6), layout="constrained")
    axes = fig.subplots(2, 3, sharey=True).ravel()
    for ax, (feature, labels) in zip(axes, bins.items()):
        frame = runs.assign(_bin=labels.to_numpy())
        order = sorted(frame["_bin"].dropna().unique(), key=_bin_key)
        for name, group in frame.groupby("controller", sort=False):
            rate = group.groupby("_bin")["success"].mean().reindex(order)
            ax.plot(range(len(order)), rate.to_numpy(), marker="o", ms=3,
                    color=controller_colour(name), ls=controller_dash(name),
                    label=name)  # fmt: skip
        counts = frame[frame["controller"] == frame["controller"].iloc[0]]["_bin"].value_counts()
        ax.set_xticks(range(len(order)), [f"{b}\n(n={counts.get(b, 0)})" for b in order],
                      fontsize=8)  # fmt: skip
        ax.set(xlabel=feature, ylim=(-0.03, 1.03))
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("success rate")
    axes[3].set_ylabel("success rate")
    fig.suptitle(title)
    figure_legend(fig)
    return fig


def _bin_key(label: str):
    order = {"no": 0, "yes": 1, "<0.25": 0, "0.25-0.5": 1, "0.5-1": 2, ">=1": 3, "none": 4,
             "<0.1": 0, "0.1-0.15": 1, "0.15-0.2": 2, ">=0.2": 3}  # fmt: skip
    if label in order:
        return (0, order[label])
    return (1, float(label.rstrip("+")))


def performance_profile(costs: pd.DataFrame, taus: np.ndarray) -> pd.DataFrame:
    """Dolan and More's profile: ``costs`` has one column per controller and one row per
    problem (NaN: failed); returns, per tau, the fraction of problems on which each
    controller is within a factor tau of the best. Problems no controller solved are
    dropped."""
    solved = costs.dropna(how="all")
    best = solved.min(axis=1)
    ratios = solved.div(best, axis=0).fillna(np.inf)
    return pd.DataFrame(
        {name: [(ratios[name] <= tau).mean() for tau in taus] for name in ratios.columns},
        index=taus,
    )


def plot_profiles(panels: dict[str, pd.DataFrame], title: str) -> Figure:
    """One panel per cost table (e.g. time to goal, compute time per step)."""
    fig = Figure(figsize=(5.0 * len(panels), 4.3), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(panels)))
    for ax, (label, costs) in zip(axes, panels.items()):
        finite = costs.replace([np.inf, -np.inf], np.nan)
        ratio_max = (finite.max(axis=1) / finite.min(axis=1)).max()
        top = max(2.0, float(ratio_max) * 1.1 if np.isfinite(ratio_max) else 2.0)
        taus = np.geomspace(1.0, top, 200)
        profile = performance_profile(costs, taus)
        for name in profile.columns:
            ax.step(taus, profile[name], where="post", color=controller_colour(name),
                    ls=controller_dash(name), label=name)  # fmt: skip
        ax.set(
            xscale="log",
            xlabel="tau: within this factor of the best",
            ylabel="fraction of problems",
            title=f"{label} ({len(costs.dropna(how='all'))} problems)",
            ylim=(-0.02, 1.02),
        )
        ticks = []  # no closer than an eighth of the axis (log scale): labels never touch
        for t in (1, 1.1, 1.25, 1.5, 2, 3, 5, 10, 20, 50, 100, 1000):
            if t <= top and (not ticks or np.log(t / ticks[-1]) >= np.log(top) / 8):
                ticks.append(t)
        ax.set_xticks(ticks, [f"{t:g}" for t in ticks])
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.grid(alpha=0.3, which="both")
    fig.suptitle(title)
    figure_legend(fig)
    return fig
