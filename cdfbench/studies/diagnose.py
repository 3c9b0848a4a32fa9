"""Why runs fail: the density's critical points, QP-CDF's infeasible set, and the
closed-loop certificate of every controller, on a scene.

Theorem 1 of the paper needs div(rho (f + g u)) >= 0 for the control applied; the QP's
trace coupling constrains auxiliary blocks, not that field, so the condition is measured
here, as div(rho F) / rho = div F + grad log rho . F (central differences of the applied
field F(x) = f(x) + g(x) u(x), step :data:`CERTIFICATE_STEP`, checked against the analytic
divergence in the tests). The planar controllers of the car are diagnosed on its plane.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pandas as pd

from cdfbench.controllers import make_controller
from cdfbench.controllers.base import QPStatus
from cdfbench.exceptions import CdfbenchError
from cdfbench.model.critical_points import critical_points

CERTIFICATE_STEP = 1e-4  # central-difference step of the divergence (state units)
RESOLUTION = 100
CERTIFIED = ("qp_cdf", "clf_cbf_qp", "grad_rho")  # the controllers of the design system


def design_controller(scenario, name: str, **params):
    """Controller ``name`` built for the scenario's design system (the car's plane), reset."""
    from cdfbench.studies.defaults import default_solver

    design = scenario.design()
    controller = make_controller(name, design, solver=default_solver(name, True, design), **params)
    controller.reset(design)
    return controller


def grid(scenario, resolution: int, region=None):
    """(points (N, 2), shape, free mask): the plane's grid, free = outside every grown
    obstacle (2-D design systems only)."""
    from cdfbench.studies.defaults import default_region

    design = scenario.design()
    if design.system.n_x != 2:
        raise ValueError(f"the grid maps need a 2-D design system, not {design.system.n_x}-D")
    (x_lo, x_hi), (y_lo, y_hi) = region or default_region(scenario)
    X, Y = np.meshgrid(np.linspace(x_lo, x_hi, resolution), np.linspace(y_lo, y_hi, resolution))
    points = np.column_stack([X.ravel(), Y.ravel()])
    free = np.ones(len(points), dtype=bool)
    for ob in design.grown_obstacles:
        free &= np.asarray(ob.c(points)) > 0
    return points, X.shape, free


def infeasible_set(scenario, points, free) -> np.ndarray:
    """Where QP-CDF's hard QP has no solution under the box bounds (its exact solver's
    test), on the free points; False elsewhere."""
    controller = design_controller(scenario, "qp_cdf")
    out = np.zeros(len(points), dtype=bool)
    for i in np.flatnonzero(free):
        _, info = controller.control(0.0, points[i])
        out[i] = info.qp_status is QPStatus.INFEASIBLE
    return out


def applied_field(controller, system, x) -> np.ndarray:
    u, _ = controller.control(0.0, x)
    return system.f(x) + system.g(x) @ np.asarray(u, dtype=float)


def certificate(controller, system, density, x, step: float = CERTIFICATE_STEP) -> float:
    """div(rho F) / rho at x for the applied field F = f + g u(x): the sign of the
    theorem's condition (rho > 0 off the obstacles)."""
    x = np.asarray(x, dtype=float)
    div = 0.0
    for i in range(x.size):
        e = np.zeros(x.size)
        e[i] = step
        div += (applied_field(controller, system, x + e)[i]
                - applied_field(controller, system, x - e)[i]) / (2 * step)  # fmt: skip
    return float(div + density.grad_log_rho(x) @ applied_field(controller, system, x))


def certificate_map(scenario, name: str, density, points, mask) -> np.ndarray:
    """:func:`certificate` of controller ``name`` at the masked points; NaN elsewhere. A
    controller with ``control_many`` (a closed form) is evaluated on all points at once."""
    controller = design_controller(scenario, name)
    system = scenario.design().system
    out = np.full(len(points), np.nan)
    idx = np.flatnonzero(mask)
    if not len(idx):
        return out
    X = points[idx]
    many = getattr(controller, "control_many", None)
    if many is None:
        out[idx] = [certificate(controller, system, density, x) for x in X]
        return out

    def field(Y):
        U = many(Y)
        return np.array([system.f(y) + system.g(y) @ u for y, u in zip(Y, U)])

    div = np.zeros(len(X))
    for i in range(X.shape[1]):
        E = np.zeros_like(X)
        E[:, i] = CERTIFICATE_STEP
        div += (field(X + E)[:, i] - field(X - E)[:, i]) / (2 * CERTIFICATE_STEP)
    out[idx] = div + np.einsum("ij,ij->i", density.grad_log_rho(X), field(X))
    return out


def diagnose(scenario, out_dir, *, resolution: int = RESOLUTION, controllers=None) -> dict:
    """Critical points, the infeasible set and the certificates of one scene; writes
    ``out_dir/diagnosis/`` (CSV rows are appended per scene by :func:`write_diagnosis`)
    and returns the rows and the maps."""
    from cdfbench.controllers import is_applicable

    clock = time.perf_counter()
    qp_cdf = design_controller(scenario, "qp_cdf")
    density = qp_cdf.density
    points = [
        {"scenario": scenario.name, **p, "x": json.dumps([round(v, 6) for v in p["x"]]),
         "hessian_eigenvalues": json.dumps([float(f"{v:.6g}") for v in p["hessian_eigenvalues"]])}
        for p in critical_points(density)
    ]  # fmt: skip
    maps = {}
    summary = {"scenario": scenario.name, "traps": sum(p["kind"] == "maximum" for p in points),
               "saddles": sum(p["kind"] == "saddle" for p in points)}  # fmt: skip
    if scenario.design().system.n_x == 2:
        xy, shape, free = grid(scenario, resolution)
        infeasible = infeasible_set(scenario, xy, free)
        summary["infeasible_fraction"] = float(infeasible[free].mean())
        design = scenario.design()
        handover = design.distance_to_goal(xy) > scenario.handover_radius
        mask = free & handover  # inside the hand-over the LQR (Assumption 2) applies
        names = [c for c in (controllers or CERTIFIED) if c in CERTIFIED]
        for name in names:
            if not is_applicable(name, design):
                continue
            values = certificate_map(scenario, name, density, xy, mask)
            maps[name] = values
            summary[f"certificate_fails_{name}"] = float(np.mean(values[mask] < 0))
        maps["_grid"] = (xy, shape, free, infeasible)
    summary["seconds"] = time.perf_counter() - clock
    return {"points": points, "summary": summary, "maps": maps, "density": density}


def plot_diagnosis(scenario, result):
    """log rho with its critical points and QP-CDF's infeasible set; then, per controller,
    where the certificate holds (>= 0) and fails."""
    from matplotlib.colors import ListedColormap
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch

    from cdfbench.report.plots import MAX_COLUMNS, draw_obstacles, panel_grid
    from cdfbench.report.study_figures import figure_legend

    xy, shape, free, infeasible = result["maps"]["_grid"]
    names = [n for n in result["maps"] if n != "_grid"]
    cols = min(MAX_COLUMNS, 1 + len(names))
    fig = Figure(figsize=(4.2 * cols, 3.9 * -(-(1 + len(names)) // cols) + 0.6),
                 layout="constrained")  # fmt: skip
    axes = panel_grid(fig, 1 + len(names))
    X, Y = xy[:, 0].reshape(shape), xy[:, 1].reshape(shape)
    with np.errstate(divide="ignore"):
        log10_rho = result["density"].log_rho(xy) / np.log(10)
    ax = axes[0]
    finite = log10_rho[np.isfinite(log10_rho)]
    mesh = ax.pcolormesh(X, Y, np.ma.masked_invalid(log10_rho).reshape(shape), shading="auto",
                         cmap="viridis", vmin=np.percentile(finite, 1),
                         vmax=np.percentile(finite, 99))  # fmt: skip
    fig.colorbar(mesh, ax=ax, label=r"$\log_{10}\rho$")
    ax.contourf(X, Y, infeasible.reshape(shape).astype(float), levels=[0.5, 1.5],
                colors=["#ff7f00"], alpha=0.55)  # fmt: skip
    marks = {
        "maximum": ("X", "red", "trap (local max of rho)"),
        "saddle": ("^", "white", "saddle"),
        "minimum": ("o", "black", "minimum"),
        "degenerate": ("s", "grey", "degenerate"),
    }
    for kind, (marker, colour, label) in marks.items():
        pts = [json.loads(p["x"]) for p in result["points"] if p["kind"] == kind]
        if pts:
            pts = np.array(pts)
            ax.scatter(pts[:, 0], pts[:, 1], marker=marker, s=60, c=colour, edgecolor="k",
                       zorder=9, label=label)  # fmt: skip
    ax.scatter([], [], marker="s", c="#ff7f00", alpha=0.55, label="QP-CDF infeasible")
    titles = [f"{scenario.name}:\nrho, critical points, infeasible set"]
    for ax, name in zip(axes[1:], names):
        values = result["maps"][name]
        code = np.where(np.isnan(values), np.nan, (values < 0).astype(float))
        ax.imshow(code.reshape(shape), origin="lower", interpolation="nearest", aspect="equal",
                  extent=(X.min(), X.max(), Y.min(), Y.max()), vmin=0, vmax=1,
                  cmap=ListedColormap(["#a6dba0", "#d7191c"]))  # fmt: skip
        share = result["summary"][f"certificate_fails_{name}"]
        titles.append(f"{name}: div(rho F) < 0 on {share:.1%}")
    for ax, title in zip(axes, titles):
        draw_obstacles(ax, scenario.design().obstacles)
        ax.plot(*scenario.target[:2], "*", color="yellow", ms=13, mec="k", zorder=10)
        ax.set_title(title, fontsize=9)
        ax.set(xlabel="$x_1$", ylabel="$x_2$", aspect="equal",
               xlim=(X.min(), X.max()), ylim=(Y.min(), Y.max()))  # fmt: skip
    extra = [Patch(color="#a6dba0", label="div(rho F) >= 0"),
             Patch(color="#d7191c", label="div(rho F) < 0")] if names else []  # fmt: skip
    figure_legend(fig, columns=4, extra=extra)
    return fig


def write_diagnosis(scenarios, out_dir, *, resolution=RESOLUTION, controllers=None,
                    formats=("png",), dpi=150, log=print) -> Path:  # fmt: skip
    """Diagnose every scenario (scenes with the same obstacles and target once) and write
    ``out_dir/diagnosis/critical_points.csv``, ``summary.csv`` and one figure per scene."""
    from cdfbench.report.plots import save_figure

    moving = [s.name for s in scenarios if s.moving]
    if moving:  # its traps and infeasible set are of a density that changes in time
        raise CdfbenchError(f"diagnose reads static scenes; {', '.join(moving[:3])} "
                            "has moving obstacles")  # fmt: skip
    out = Path(out_dir) / "diagnosis"
    out.mkdir(parents=True, exist_ok=True)
    seen, points, summaries = set(), [], []
    for scenario in scenarios:
        design = scenario.design()
        shapes = [o.spec() for o in design.grown_obstacles]
        key = json.dumps([shapes, list(map(float, design.target))], sort_keys=True, default=repr)
        if key in seen:
            continue
        seen.add(key)
        result = diagnose(scenario, out_dir, resolution=resolution, controllers=controllers)
        points += result["points"]
        summaries.append(result["summary"])
        if "_grid" in result["maps"]:
            save_figure(plot_diagnosis(scenario, result), out, f"diagnosis_{scenario.name}",
                        formats, dpi)  # fmt: skip
        log(_summary_line(result["summary"]))
    columns = ["scenario", "kind", "x", "log_rho", "grad_norm", "hessian_eigenvalues", "rings"]
    pd.DataFrame(points, columns=columns).to_csv(out / "critical_points.csv", index=False)
    pd.DataFrame(summaries).to_csv(out / "summary.csv", index=False)
    write_diagnosis_section(Path(out_dir))
    return out


def write_diagnosis_section(reports_dir: Path) -> Path:
    """The report's diagnosis section (``diagnosis.md``), from ``diagnosis/summary.csv`` and
    the figures beside it."""
    from cdfbench.report.sections import write_section

    summary_rows = pd.read_csv(reports_dir / "diagnosis" / "summary.csv")
    fails = [c for c in summary_rows.columns if c.startswith("certificate_fails_")]
    lines = [
        "Written by `python -m cdfbench diagnose` (`docs/study.md`, failure causes): the "
        "critical points of QP-CDF's density (`diagnosis/critical_points.csv`), where its "
        "QP is infeasible, and the share of the free grid (outside the hand-over ball) "
        "where div(rho (f + g u)) < 0 for the control each controller applies.",
        "",
        "| scene | traps | saddles | QP-CDF infeasible | certificate fails: "
        + " / ".join(c.removeprefix("certificate_fails_") for c in fails)
        + " |",
        "|---|---|---|---|---|",
    ]
    for r in summary_rows.to_dict("records"):
        shares = " / ".join(f"{r[c]:.1%}" for c in fails)
        lines.append(
            f"| {r['scenario']} | {r['traps']} | {r['saddles']} | "
            f"{r.get('infeasible_fraction', float('nan')):.1%} | {shares} |"
        )
    lines.append("")
    for r in summary_rows.to_dict("records"):
        figure = f"diagnosis/diagnosis_{r['scenario']}.png"
        if (reports_dir / figure).exists():
            lines += [f"![diagnosis {r['scenario']}]({figure})", ""]
    return write_section(reports_dir / "diagnosis.md", "\n".join(lines), title="Diagnosis",
                         summary="", place="grid", order=20)  # fmt: skip


def _summary_line(summary: dict) -> str:
    parts = [f"{summary['scenario']}: {summary['traps']} traps, {summary['saddles']} saddles"]
    if "infeasible_fraction" in summary:
        parts.append(f"QP-CDF infeasible on {summary['infeasible_fraction']:.1%} of the free grid")
    for key, value in summary.items():
        if key.startswith("certificate_fails_"):
            parts.append(
                f"{key.removeprefix('certificate_fails_')} certificate fails on {value:.1%}"
            )
    parts.append(f"{summary['seconds']:.1f} s")
    return "; ".join(parts)
