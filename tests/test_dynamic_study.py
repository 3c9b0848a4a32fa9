"""The moving-obstacle study (issue 33): its runs pair each controller with its time term on
the same starts, and its section is computed from the runs it wrote."""

from __future__ import annotations

import re

import numpy as np
import pandas as pd
import pytest

from cdfbench.report.dynamic_tables import buys
from cdfbench.studies.dynamic_study import write_dynamic_study


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    out = tmp_path_factory.mktemp("dynamic")
    output = write_dynamic_study(
        out, out / "reports", classes=("crossing",), speeds=(0.0, 1.0), fields=2, starts=1,
        controllers=("qp_cdf", "qp_cdf_tv", "clf_cbf_qp", "clf_cbf_qp_tv", "nominal"),
        tuned=False, progress=False, log=lambda _: None, swap_agents=(2, 4), swap_instances=1,
    )  # fmt: skip
    return out, output


def test_every_controller_runs_the_same_starts_and_each_term_is_read_against_its_parent(written):
    out, output = written
    runs = pd.read_csv(output.runs[0])
    assert len(runs) == 5 * 2 * 2  # controllers x speeds x fields (one start each)
    starts = runs.groupby("controller")[["speed", "scene", "start"]].apply(
        lambda g: frozenset(map(tuple, g.to_numpy()))
    )
    assert starts.nunique() == 1
    readings = runs.groupby("controller")[["reading", "pair"]].first()
    assert readings.loc["qp_cdf_tv"].tolist() == ["time term", "qp_cdf"]
    assert readings.loc["clf_cbf_qp"].tolist() == ["frozen", "clf_cbf_qp"]
    assert (runs["params"] == "{}").all()  # tuned=False: every controller's defaults
    # at speed 0 the scene is static: the term changes nothing, run for run
    still = runs[runs["speed"] == 0].set_index(["controller", "scene", "start"]).sort_index()
    for pair in ("qp_cdf", "clf_cbf_qp"):
        assert still.loc[pair, "status"].tolist() == still.loc[f"{pair}_tv", "status"].tolist()
        np.testing.assert_array_equal(still.loc[pair, "time_to_goal"],
                                      still.loc[f"{pair}_tv", "time_to_goal"])  # fmt: skip


def test_the_section_is_computed_from_the_runs(written):
    out, output = written
    runs = pd.read_csv(output.runs[0])
    text = output.report.read_text()
    for (controller, speed), g in runs.groupby(["controller", "speed"]):
        row = re.search(rf"^\| {controller} \| [a-z ]+ \|(.*)$", text, flags=re.M).group(1)
        cells = [c.strip() for c in row.split("|") if c.strip()]
        level = sorted(runs["speed"].unique()).index(speed)
        rates = f"{100 * g['success'].mean():.1f}% / {100 * g['collided'].mean():.1f}%"
        assert cells[level] == rates
    table = buys(runs)
    assert set(table["controller"]) == {"qp_cdf_tv", "clf_cbf_qp_tv"}
    assert (table["speed"] == 1.0).all() and (table["fields"] == 2).all()
    for r in table.to_dict("records"):
        mine = runs[(runs["controller"] == r["controller"]) & (runs["speed"] == 1.0)]
        theirs = runs[(runs["controller"] == r["pair"]) & (runs["speed"] == 1.0)]
        assert r["success"] == pytest.approx(mine["success"].mean() - theirs["success"].mean())
    assert "### What the time term buys" in text
    assert "signed-rank p across fields cannot fall below 0.500" in text  # 2 fields


def test_the_figures_show_the_tracks_and_an_animation(written):
    out, output = written
    figures = out / "reports" / "figures"
    assert (figures / "dynamic_crossing_tracks.png").stat().st_size > 10_000
    assert (figures / "dynamic_crossing.gif").read_bytes()[:6] in (b"GIF87a", b"GIF89a")
    assert "figures/dynamic_crossing.gif" in output.report.read_text()


def test_the_swap_runs_every_controller_but_the_planner_and_its_table_counts_them(written):
    out, output = written
    swap = pd.read_csv(out / "results" / "dynamic" / "swap.csv")
    assert output.runs[-1] == out / "results" / "dynamic" / "swap.csv"
    assert set(swap["controller"]) == {"qp_cdf", "qp_cdf_tv", "clf_cbf_qp", "clf_cbf_qp_tv",
                                       "nominal"}  # fmt: skip
    assert sorted(set(swap["agents"])) == [2, 4] and (swap["instance"] == 0).all()
    text = output.report.read_text()
    assert "### Multi-agent position swap" in text
    for r in swap.to_dict("records"):
        row = re.search(rf"^\| {r['controller']} \| (.*) \|$", text.split("### Multi-agent")[1],
                        flags=re.M).group(1)  # fmt: skip
        cell = row.split(" | ")[[2, 4].index(r["agents"])]
        ok, hit = int(r["status"] == "reached"), int(r["status"] == "collision")
        assert cell.startswith(f"{ok} / {hit} / {1 - ok - hit};")
        assert f"gap {r['min_clearance']:.3f}" in cell
