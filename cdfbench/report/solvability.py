"""How many starts a point could solve at all, read from the runs' ``solvable`` column.

A success rate of 0% says nothing if no path exists; the shortest-path feature
(:mod:`cdfbench.model.shortest_paths`, decision V5) says whether one does. Where some start
has none, success is also given among the solvable starts, so a method is not charged for
a scene's impossibility.
"""

from __future__ import annotations

import pandas as pd

PHRASE = "for a point; a car's turning limits aside"


def _solvable(runs: pd.DataFrame) -> pd.Series:
    """The ``solvable`` column as floats (1, 0; NaN: not computed), whether it was read
    as numbers or as True/False."""
    column = runs["solvable"].map({True: 1.0, False: 0.0, "True": 1.0, "False": 0.0})
    return column.where(column.notna(), pd.to_numeric(runs["solvable"], errors="coerce"))


def _flags(runs: pd.DataFrame) -> pd.Series:
    """One solvable flag per (scene, start); NaN rows (not computed) dropped."""
    starts = runs.drop_duplicates(["scene", "start"])
    return _solvable(starts).dropna().astype(bool)


def solvable_lines(runs: pd.DataFrame, levels=()) -> list[str]:
    """The sentence under a table: how many of its starts are solvable (per level of
    ``levels`` where they differ) and, where any is not, each controller's success among
    the solvable ones. Nothing where solvability was not computed (the Duffing: its drift,
    not the geometry, decides the paths)."""
    if "solvable" not in runs.columns:
        return []
    groups = runs.groupby(list(levels), sort=False) if levels else [((), runs)]
    parts, unsolvable = [], False
    for key, group in groups:
        flags = _flags(group)
        if not len(flags):
            continue
        name = ", ".join(f"{lv} {v}" for lv, v in zip(levels, key if isinstance(key, tuple)
                                                      else (key,)))  # fmt: skip
        parts.append(f"{name + ': ' if name else ''}{int(flags.sum()):,} of {len(flags):,}")
        unsolvable |= not flags.all()
    if not parts:
        return []
    lines = [f"Solvable ({PHRASE}; shortest collision-free paths, decision V5): "
             + "; ".join(parts) + " starts."]  # fmt: skip
    if unsolvable:
        solvable = runs[_solvable(runs) == 1.0]
        rates = solvable.groupby(["controller"], sort=False)["success"].mean()
        lines[0] += (
            " Success among the solvable starts: "
            + ", ".join(f"{c} {100 * r:.1f}%" for c, r in rates.items())
            + "."
        )
    return [*lines, ""]
