"""Figures of runs among moving obstacles: the paths with the obstacles' tracks, the robot
and the obstacles marked at the same instants, and an animation of the same runs (a GIF
through matplotlib's Pillow writer)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Circle as CirclePatch

from cdfbench.model.moving import Moving, at_time
from cdfbench.report.plots import controller_colour, controller_dash

MARK_EVERY = 1.0  # seconds between the simultaneous marks of the robot and the obstacles


def _extent(scenario, runs, t_end: float):
    """The axis limits that hold the paths and the obstacles over [0, t_end]."""
    points = [traj.x[:, :2] for _, traj in runs]
    for ob in scenario.obstacles:
        radius = getattr(getattr(ob, "shape", ob), "radius", 0.0)
        for t in np.linspace(0.0, t_end, 50):
            centre = at_time(ob, t).center[:2]
            points.append(np.array([centre - radius, centre + radius]))
    both = np.vstack(points + [np.atleast_2d(scenario.target[:2])])
    low, high = both.min(axis=0) - 0.5, both.max(axis=0) + 0.5
    return (low[0], high[0]), (low[1], high[1])


def plot_pairs(summary, title: str) -> Figure:
    """Success against speed in small multiples: one panel per frozen controller with its
    time term beside it (solid: frozen; dash-dot: with the term), and one for the others,
    each line with its field-resampled 95% interval. ``summary``: rows of
    :func:`cdfbench.report.robustness_tables.summarise` with ``reading`` and ``pair``."""
    from cdfbench.report.study_figures import figure_legend

    paired = sorted(set(summary.loc[summary["reading"] == "time term", "pair"]),
                    key=list(dict.fromkeys(summary["controller"])).index)  # fmt: skip
    panels = [[p, *summary.loc[(summary["pair"] == p) & (summary["controller"] != p),
                               "controller"].unique()] for p in paired]  # fmt: skip
    rest = [c for c in dict.fromkeys(summary["controller"]) if not any(c in g for g in panels)]
    panels += [rest] if rest else []
    fig = Figure(figsize=(2.6 * len(panels) + 0.6, 3.2), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(panels), sharey=True))
    speeds = sorted(summary["speed"].unique())
    for ax, group in zip(axes, panels):
        for name in group:
            g = summary[summary["controller"] == name].sort_values("speed")
            mean = g["success"].to_numpy(float)
            low = np.nan_to_num(mean - g["success_lo"].to_numpy(float))
            high = np.nan_to_num(g["success_hi"].to_numpy(float) - mean)
            if group is rest:
                dash = controller_dash(name)
            else:  # in a pair's panel: frozen solid, with the term dash-dot
                dash = "-" if name == group[0] else "-."
            ax.errorbar(g["speed"], mean, yerr=[low, high], marker="o", ms=3, capsize=2,
                        color=controller_colour(name), ls=dash, label=name)  # fmt: skip
        ax.set_title(group[0] if group is not rest else "without a twin", fontsize=8)
        ax.set(xticks=speeds, xlabel="speed / bound", ylim=(-0.03, 1.03))
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("success rate")
    fig.suptitle(title, fontsize=9)
    figure_legend(fig)
    return fig


def plot_tracks(scenario, runs, title: str) -> Figure:
    """``runs``: (controller, Trajectory) pairs on ``scenario``. The obstacles drawn where
    they start (solid) and every :data:`MARK_EVERY` s after (outlines) until the last run
    ends; their centres' tracks as grey lines; each path with dots at the same instants
    and a cross where it collided."""
    fig = Figure(figsize=(7.5, 4.2), layout="constrained")
    ax = fig.add_subplot()
    t_end = max(traj.t[-1] for _, traj in runs)
    marks = np.arange(0.0, t_end + 1e-9, MARK_EVERY)
    for ob in scenario.obstacles:
        shape = ob.shape if isinstance(ob, Moving) else ob
        track = np.array([at_time(ob, t).center[:2] for t in np.linspace(0.0, t_end, 200)])
        ax.plot(track[:, 0], track[:, 1], color="0.6", lw=0.8, zorder=2)
        for i, t in enumerate(marks):
            centre = at_time(ob, t).center[:2]
            ax.add_patch(CirclePatch(centre, shape.radius, zorder=3, lw=0.6,
                                     fill=i == 0, color="0.55" if i == 0 else "0.75"))  # fmt: skip
    for name, traj in runs:
        colour, dash = controller_colour(name), controller_dash(name)
        ax.plot(traj.x[:, 0], traj.x[:, 1], color=colour, ls=dash, lw=1.4, label=name, zorder=5)
        at = np.minimum(np.round(marks / scenario.dt).astype(int), len(traj.x) - 1)
        ax.plot(traj.x[at, 0], traj.x[at, 1], "o", ms=2.5, color=colour, zorder=6)
        if traj.status == "collision":
            ax.plot(*traj.x[-1, :2], "x", ms=9, mew=2, color=colour, zorder=7)
    ax.plot(*scenario.target[:2], marker="*", color="limegreen", ms=14, mec="k", zorder=7)
    xlim, ylim = _extent(scenario, runs, t_end)
    ax.set(xlim=xlim, ylim=ylim, aspect="equal", xlabel="$x_1$", ylabel="$x_2$")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, loc="upper left", ncol=2)
    return fig


def animate_runs(scenario, runs, path, *, fps: int = 12, frame_time: float = 0.1,
                 dpi: int = 60) -> Path:  # fmt: skip
    """Write a GIF of ``runs`` ((controller, Trajectory) pairs on ``scenario``): the obstacles
    where they are at each frame, each robot with its trail, one frame every ``frame_time``
    seconds of simulated time. Written atomically."""
    from matplotlib.animation import FuncAnimation, PillowWriter
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    path = Path(path)
    t_end = max(traj.t[-1] for _, traj in runs)
    fig = Figure(figsize=(6.0, 3.4), layout="constrained")
    FigureCanvasAgg(fig)  # the writer grabs frames from a drawing canvas
    ax = fig.add_subplot()
    xlim, ylim = _extent(scenario, runs, t_end)
    ax.set(xlim=xlim, ylim=ylim, aspect="equal")
    ax.plot(*scenario.target[:2], marker="*", color="limegreen", ms=12, mec="k", zorder=7)
    discs = []
    for ob in scenario.obstacles:
        shape = ob.shape if isinstance(ob, Moving) else ob
        discs.append((ob, ax.add_patch(CirclePatch(shape.center[:2], shape.radius,
                                                   color="0.55", zorder=3))))  # fmt: skip
    robots = []
    for name, traj in runs:
        colour = controller_colour(name)
        (trail,) = ax.plot([], [], color=colour, ls=controller_dash(name), lw=1.2, label=name)
        (dot,) = ax.plot([], [], "o", ms=5, color=colour, zorder=6)
        robots.append((traj, trail, dot))
    ax.legend(fontsize=7, loc="upper left", ncol=2)
    clock = ax.text(0.99, 0.02, "", transform=ax.transAxes, ha="right", fontsize=8)
    every = max(1, round(frame_time / scenario.dt))
    steps = np.arange(0, int(round(t_end / scenario.dt)) + 1, every)

    def draw(k):
        for ob, disc in discs:
            disc.center = at_time(ob, k * scenario.dt).center[:2]
        for traj, trail, dot in robots:
            upto = min(k, len(traj.x) - 1)
            trail.set_data(traj.x[: upto + 1, 0], traj.x[: upto + 1, 1])
            dot.set_data([traj.x[upto, 0]], [traj.x[upto, 1]])
            dot.set_marker("x" if upto < k and traj.status == "collision" else "o")
        clock.set_text(f"t = {k * scenario.dt:.1f} s")
        return []

    animation = FuncAnimation(fig, draw, frames=steps, blit=False)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp.gif")
    animation.save(tmp, writer=PillowWriter(fps=fps), dpi=dpi)
    os.replace(tmp, path)
    return path


__all__ = ["animate_runs", "plot_tracks"]
