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
