"""The leaderboard and the primary comparisons as booktabs LaTeX tables, ready to
``\\input`` (``python -m cdfbench report --latex DIR``), from the CSVs the study writes
beside its report (``leaderboard.csv``, ``comparisons.csv``), through pandas' Styler."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pandas as pd

from cdfbench.exceptions import CdfbenchError
from cdfbench.report.findings import MONTE_CARLO_FLOOR, _clearance
from cdfbench.report.primary import EXACT_FIELDS


def _pct(x) -> str:
    return f"{100 * x:.1f}" if isinstance(x, float) and math.isfinite(x) else "--"


def _pp(x) -> str:
    if not (isinstance(x, float) and math.isfinite(x)):
        return "--"
    return f"{round(100 * x, 1) + 0.0:+.1f}"  # never -0.0


def _p(x) -> str:
    if not (isinstance(x, float) and math.isfinite(x)):
        return "--"
    return f"{x:.1e}" if x < 1e-3 else f"{x:.3f}"


def _slug(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "_", name).strip("_")


def _tex(frame: pd.DataFrame, caption: str, label: str) -> str:
    """``caption`` is LaTeX already but for the names in it (their underscores)."""
    caption = caption.replace("_", "\\_")
    styler = frame.style.hide(axis="index").format(escape="latex")
    styler = styler.format_index(escape="latex", axis=1)  # the headers' % and _
    return styler.to_latex(hrules=True, caption=caption, label=label, position="htbp",
                           column_format="l" + "r" * (frame.shape[1] - 1))  # fmt: skip


def leaderboard_table(rows: pd.DataFrame) -> pd.DataFrame:
    return pd.DataFrame({
        "controller": rows["controller"],
        "success [%]": [f"{_pct(s)} [{_pct(lo)}, {_pct(hi)}]" + (" best" if best else "")
                        for s, lo, hi, best in zip(rows["success"], rows["success_lo"],
                                                   rows["success_hi"], rows["best"])],
        "collisions [%]": [f"{_pct(c)} (up to {_pct(hi)})"
                           for c, hi in zip(rows["collided"], rows["collided_hi"])],
        "time [s]": [f"{t:.3g} ({'N' if r == 'nominal' else 'S' if r == 'saturated' else '?'})"
                     if math.isfinite(t) else "--"
                     for t, r in zip(rows["time_success_median"], rows["regime"])],
        "clearance": [_clearance(c) for c in rows["min_clearance_median"]],
        "step [us]": [f"{t:.3g}" for t in rows["step_time_us"]],
    })  # fmt: skip


def comparisons_table(rows: pd.DataFrame) -> pd.DataFrame:
    return pd.DataFrame({
        "against": rows["against"],
        "difference [pp]": [f"{_pp(d)} [{_pp(lo)}, {_pp(hi)}]" for d, lo, hi in
                            zip(rows["difference"], rows["difference_lo"], rows["difference_hi"])],
        "fields differ (QP-CDF / other)": [f"{a + b} of {n} ({a} / {b})" for a, b, n in
                          zip(rows["fields_a"], rows["fields_b"], rows["fields"])],
        "sign-flip p": [  # beyond EXACT_FIELDS differing fields: Monte Carlo, with a floor
            f"{_p(MONTE_CARLO_FLOOR)} (floor)" if a + b > EXACT_FIELDS and p <= MONTE_CARLO_FLOOR
            * (1 + 1e-9) else _p(p)
            for p, a, b in zip(rows["p_success_fields"], rows["fields_a"], rows["fields_b"])
        ],
        "Holm p": [_p(p) for p in rows["p_family"]],
    })  # fmt: skip


def write_latex(reports_dir, out_dir) -> list[Path]:
    """One ``leaderboard_<system>.tex`` and one ``comparisons_<system>.tex`` per system."""
    reports, out = Path(reports_dir), Path(out_dir)
    sources = [reports / "leaderboard.csv", reports / "comparisons.csv"]
    missing = [str(p) for p in sources if not p.is_file()]
    if missing:
        raise CdfbenchError(
            f"no study tables to write as LaTeX ({', '.join(missing)} missing): run "
            "`python -m cdfbench study` (or the default run) first"
        )
    board, comparisons = (pd.read_csv(p) for p in sources)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for system, rows in board.groupby("system", sort=False):
        setting = rows["setting"].iloc[0]
        rows = rows.assign(_neg=-rows["success"]).sort_values(["_neg", "controller"])
        path = out / f"leaderboard_{_slug(system)}.tex"
        path.write_text(_tex(leaderboard_table(rows), f"{system} ({setting}): success and "
                             "collisions with 95\\% intervals over the fields; time to goal, "
                             "median of the runs reached (N: tracks the LQR nominal, S: "
                             "saturated gain; compare within one).",
                             f"tab:leaderboard-{_slug(system)}"))  # fmt: skip
        written.append(path)
    for system, rows in comparisons.groupby("system", sort=False):
        path = out / f"comparisons_{_slug(system)}.tex"
        path.write_text(_tex(comparisons_table(rows), f"{system}: QP-CDF's success minus each "
                             "baseline's on the same starts; the interval inverts the "
                             "sign-flip test across fields (a p marked floor: at most the "
                             "Monte Carlo floor); Holm over every comparison of the study.",
                             f"tab:comparisons-{_slug(system)}"))  # fmt: skip
        written.append(path)
    return written
