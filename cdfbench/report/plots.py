"""Figures, drawn with matplotlib's object API (no pyplot state, no display needed)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Circle as CirclePatch
from matplotlib.patches import Ellipse as EllipsePatch

from cdfbench.model.density import Density
from cdfbench.model.obstacles import Ellipse, Sphere

# one colour and one dash per controller in every figure (each controller's spec.colour and
# spec.dash): the colours colour-blind safe (Okabe and Ito's palette, then Tol's muted), the
# dashes telling apart the pairs that share a hue (qp_cdf and apf blue, clf_cbf_qp and its
# rotated variant orange); a controller without one takes the next spare pair
SPARE_COLOURS = ("#44AA99", "#117733", "#999933", "#AA4499", "#DDCC77", "#888888")
SPARE_DASHES = ("-", "--", "-.", ":")
FORMATS = ("png", "svg", "pdf")


def controller_style(name: str) -> tuple[str, object]:
    """(colour, dash) of a controller: its spec's, else (a plugin without one) the next
    spare pair in the order of the registered names without a style, so no two
    registered controllers share both."""
    from cdfbench.controllers.registry import CONTROLLERS, spec_of

    spec = spec_of(name)
    if spec.colour is not None:
        return spec.colour, spec.dash
    others = sorted(n for n in set(CONTROLLERS) | {name} if spec_of(n).colour is None)
    k = others.index(name)
    return SPARE_COLOURS[k % len(SPARE_COLOURS)], SPARE_DASHES[k // len(SPARE_COLOURS) % 4]


def controller_colour(name: str) -> str:
    return controller_style(name)[0]


def controller_dash(name: str):
    return controller_style(name)[1]


def save_figure(fig, directory, stem: str, formats: Sequence[str] = ("png",), dpi: int = 150):
    """Write ``fig`` as ``directory/stem.<format>`` for each format (atomically) and return
    the file name of the first, for the markdown to link."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    for fmt in formats:
        tmp = directory / f"{stem}.tmp.{fmt}"
        fig.savefig(tmp, dpi=dpi, format=fmt)
        os.replace(tmp, directory / f"{stem}.{fmt}")
    return f"{stem}.{formats[0]}"


def draw_obstacles(ax, obstacles, sensing: bool = True) -> None:
    """Obstacles in grey, sensing boundaries dashed (2-D shapes only; a moving one where it
    is at t = 0)."""
    from cdfbench.model.moving import Moving

    for ob in obstacles:
        ob = ob.shape if isinstance(ob, Moving) else ob
        if isinstance(ob, Sphere) and ob.center.size == 2:
            ax.add_patch(CirclePatch(ob.center, ob.radius, color="0.55", zorder=3))
            if sensing:
                ax.add_patch(
                    CirclePatch(
                        ob.center,
                        ob.sensing_radius,
                        fill=False,
                        ls="--",
                        color="0.35",
                        lw=0.8,
                        zorder=3,
                    )
                )
        elif isinstance(ob, Ellipse) and ob.center.size == 2:
            angle = np.degrees(ob.angle)
            ax.add_patch(
                EllipsePatch(ob.center, *(2 * ob.axes), angle=angle, color="0.55", zorder=3)
            )
            if sensing:
                ax.add_patch(
                    EllipsePatch(
                        ob.center,
                        *(2 * ob.sensing_axes),
                        angle=angle,
                        fill=False,
                        ls="--",
                        color="0.35",
                        lw=0.8,
                        zorder=3,
                    )
                )


def plot_density(
    density: Density,
    xlim,
    ylim,
    *,
    title: str = "",
    resolution: int = 300,
    labels=("$x_1$", "$x_2$"),
) -> Figure:
    """log10 rho over a 2-D region (rho spans decades), obstacles and target marked."""
    xs = np.linspace(*xlim, resolution)
    ys = np.linspace(*ylim, resolution)
    X, Y = np.meshgrid(xs, ys)
    with np.errstate(divide="ignore"):
        log10_rho = density.log_rho(np.stack([X, Y], axis=-1)) / np.log(10)
    finite = log10_rho[np.isfinite(log10_rho)]
    fig = Figure(figsize=(5.2, 4.2), layout="constrained")
    ax = fig.add_subplot()
    mesh = ax.pcolormesh(
        X,
        Y,
        np.ma.masked_invalid(log10_rho),
        shading="auto",
        cmap="viridis",
        vmin=np.percentile(finite, 1),
        vmax=np.percentile(finite, 99.5),
    )
    fig.colorbar(mesh, ax=ax, label=r"$\log_{10} \rho(x)$")
    draw_obstacles(ax, density.obstacles)
    ax.plot(*density.target[:2], marker="*", color="limegreen", ms=14, mec="k", zorder=4)
    ax.set(xlim=xlim, ylim=ylim, xlabel=labels[0], ylabel=labels[1], title=title, aspect="equal")
    return fig


def plot_paths(
    trajectories: Sequence,
    scenario,
    *,
    labels: Sequence[str] | None = None,
    xlim=None,
    ylim=None,
    title: str = "",
    drift=None,
    ax=None,
) -> Figure:
    """Paths in the plane of the goal coordinates, with obstacles, starts and target."""
    fig = None
    if ax is None:
        fig = Figure(figsize=(5.2, 4.4), layout="constrained")
        ax = fig.add_subplot()
    dims = list(scenario.system.position_dims)[:2]
    if drift is not None and xlim is not None and ylim is not None:
        X, Y = np.meshgrid(np.linspace(*xlim, 40), np.linspace(*ylim, 40))
        F = np.array([drift(np.array([a, b])) for a, b in zip(X.ravel(), Y.ravel())])
        ax.streamplot(
            X,
            Y,
            F[:, 0].reshape(X.shape),
            F[:, 1].reshape(X.shape),
            color="0.8",
            density=1.1,
            linewidth=0.6,
            arrowsize=0.7,
            zorder=1,
        )
    draw_obstacles(ax, scenario.obstacles)
    for i, traj in enumerate(trajectories):
        label = labels[i] if labels else None
        ax.plot(traj.x[:, dims[0]], traj.x[:, dims[1]], lw=1.4, label=label, zorder=5,
                color=f"C{i % 10}")  # fmt: skip
        ax.plot(traj.x[0, dims[0]], traj.x[0, dims[1]], "o", ms=4, color="k", zorder=6)
    ax.plot(*scenario.target[:2], marker="*", color="limegreen", ms=14, mec="k", zorder=7)
    if xlim is not None:
        ax.set_xlim(xlim)
    if ylim is not None:
        ax.set_ylim(ylim)
    ax.set(aspect="equal", title=title, xlabel="$x_1$", ylabel="$x_2$")
    if labels:
        ax.legend(fontsize=7, loc="best")
    return fig if fig is not None else ax.figure


def plot_duffing_figure(trajectories, scenario, labels, smooth: float = 0.2) -> Figure:
    """The paper's Fig. 2: (a) trajectories over the drift field, (b) their controls, one
    row per start: the control of every step (thin; QP-CDF chatters against the bounds near
    the obstacle) and its moving mean over ``smooth`` seconds (thick)."""
    from scipy.ndimage import uniform_filter1d

    fig = Figure(figsize=(11, 5.4), layout="constrained")
    left, right = fig.subfigures(1, 2, width_ratios=(1.0, 1.15))
    ax_paths = left.subplots()
    plot_paths(
        trajectories,
        scenario,
        labels=labels,
        xlim=(-2.2, 2.2),
        ylim=(-2.2, 2.4),
        drift=scenario.system.f,
        ax=ax_paths,
        title="(a) QP-CDF trajectories",
    )
    axes = np.atleast_1d(right.subplots(len(trajectories), 1, sharex=True))
    window = max(1, round(smooth / scenario.dt))
    for i, (ax, traj, label) in enumerate(zip(axes, trajectories, labels)):
        colour = f"C{i}"
        u = traj.u[:, 0]
        ax.plot(traj.t[:-1], u, lw=0.4, color=colour, alpha=0.35)
        ax.plot(traj.t[:-1], uniform_filter1d(u, window), lw=1.3, color=colour, label=label)
        ax.set_ylim(-2.3, 2.3)
        ax.set_yticks([-2, 0, 2])
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6, loc="upper right", handlelength=1.0, framealpha=0.8)
    axes[-1].set_xlabel("t [s]")
    right.supylabel("u (bounds +-2)", fontsize=9)
    right.suptitle(f"(b) control: every step (thin), {smooth:g} s moving mean (thick)",
                   fontsize=10)  # fmt: skip
    return fig


def plot_dubins_figure(trajectory, scenario) -> Figure:
    """The paper's Fig. 3: (a) the car's path in the plane, (b) theta over time."""
    fig = Figure(figsize=(10, 3.8), layout="constrained")
    ax_path, ax_theta = fig.subplots(1, 2, width_ratios=(1.4, 1.0))
    plot_paths(
        [trajectory],
        scenario,
        xlim=(-1, 11.5),
        ylim=(-4, 4.5),
        ax=ax_path,
        title="(a) path in the plane",
    )
    ax_theta.plot(trajectory.t, trajectory.x[:, 2], lw=1.2)
    ax_theta.set(xlabel="t [s]", ylabel=r"$\theta$ [rad]", title=r"(b) heading $\theta$")
    ax_theta.grid(alpha=0.3)
    return fig


MAX_COLUMNS = 4  # panels a row, in every multi-panel figure


def panel_grid(fig, count: int, **kwargs):
    """``count`` axes in rows of at most ``MAX_COLUMNS``, the unused ones switched off."""
    cols = min(MAX_COLUMNS, max(1, count))
    rows = -(-max(1, count) // cols)
    axes = np.atleast_1d(fig.subplots(rows, cols, squeeze=False, **kwargs)).ravel()
    for ax in axes[count:]:
        ax.set_axis_off()
    return axes[:count]


def plot_success_rates(summary) -> Figure:
    """Success rate with its 95% Wilson interval, one horizontal bar per controller (its
    main solver: the one that ran the most starts), a panel per suite. The controller
    names are the bar labels, so no legend covers the bars; the solvers compare in
    ``solve_times.png``."""
    suites = list(dict.fromkeys(summary["suite"]))
    main = (summary.sort_values("n", ascending=False, kind="stable")
            .drop_duplicates(["suite", "controller"]))  # fmt: skip
    longest = max((main.groupby("suite").size().max() if len(main) else 1), 1)
    cols = min(MAX_COLUMNS, max(1, len(suites)))
    rows_n = -(-max(1, len(suites)) // cols)
    fig = Figure(figsize=(3.6 * cols + 1.2, (0.28 * longest + 1.1) * rows_n),
                 layout="constrained")  # fmt: skip
    for ax, suite in zip(panel_grid(fig, len(suites)), suites):
        rows = main[main["suite"] == suite].iloc[::-1]  # the first controller on top
        rate = rows["success_rate"].to_numpy()
        # a Wilson bound can round past the rate by an ulp: matplotlib refuses negative bars
        err = np.clip(np.vstack([rate - rows["success_lo"], rows["success_hi"] - rate]), 0, None)
        colours = [controller_colour(c) for c in rows["controller"]]
        ax.barh(range(len(rows)), rate, xerr=err, capsize=2, color=colours, alpha=0.85)
        ax.set_yticks(range(len(rows)), list(rows["controller"]), fontsize=7)
        ax.set(title=suite, xlim=(0, 1.0), xlabel="success rate (95% CI)")
        ax.tick_params(axis="x", labelsize=7)
        ax.grid(axis="x", alpha=0.3)
    return fig


def plot_solve_times(frame) -> Figure:
    """Distribution of per-run median solve times, by controller and solver (log scale)."""
    qp = frame[(frame["solver"] != "none") & frame["solve_time_median_us"].notna()]
    groups = list(qp.groupby(["controller", "solver"], sort=True))
    fig = Figure(figsize=(max(6.0, 0.7 * len(groups) + 2), 3.8), layout="constrained")
    ax = fig.add_subplot()
    if groups:
        boxes = ax.boxplot(
            [g["solve_time_median_us"].to_numpy() for _, g in groups],
            whis=(5, 95),
            patch_artist=True,
        )
        for box, ((controller, _), _) in zip(boxes["boxes"], groups):
            box.set(facecolor=controller_colour(controller), alpha=0.6)
        ax.set_xticks(  # the labels name each box: no legend over the data
            range(1, len(groups) + 1),
            [f"{c}\n{s}" for (c, s), _ in groups],
            rotation=70,
            fontsize=7,
        )
    ax.set(
        yscale="log",
        xlabel="controller, solver",
        ylabel="median solve time per step [us]",
        title="solve time per QP step (per-run medians; whiskers p5-p95)",
    )
    ax.grid(axis="y", alpha=0.3, which="both")
    return fig
