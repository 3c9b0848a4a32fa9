"""The solver-accuracy table of the report, from ``results/accuracy.csv``."""

from __future__ import annotations

import pandas as pd


def accuracy_markdown(table: pd.DataFrame) -> str:
    lines = [
        "| solver | settings | states | max \\|u - u_ref\\| | median | status differs |",
        "|---|---|---|---|---|---|",
    ]
    for r in table.to_dict("records"):
        lines.append(
            f"| {r['solver']} | {r['settings']} | {r['states']} | "
            f"{r['max_deviation']:.1e} | {r['median_deviation']:.1e} | "
            f"{r['status_mismatches']} |"
        )
    ref = table["reference"].iloc[0] if len(table) else ""
    return "\n".join(lines) + f"\n\nReference: {ref}; settings presets in `cdfbench/solvers/qp.py`."


def write_accuracy_section(accuracy_csv, reports_dir):
    """grid.md's solver-accuracy section (``reports_dir/accuracy.md``) from the table `run`
    measured into ``accuracy_csv``."""
    from pathlib import Path

    from cdfbench.report.sections import write_section

    body = ("Largest deviation of each solver's QP-CDF control from a high-accuracy "
            "reference on the same states (paper scenarios and a random field), by settings "
            f"preset; measured by `run`, stored in `{accuracy_csv}`.\n\n"
            + accuracy_markdown(pd.read_csv(accuracy_csv)))  # fmt: skip
    return write_section(Path(reports_dir) / "accuracy.md", body, title="Solver accuracy",
                         summary="", place="grid", order=40)  # fmt: skip
