"""The comparison study: reruns give the same tables, pieces resume and never mix, the
tuning budget is equal, and the difficulty features, Pareto fronts and performance profiles
are right on hand-built cases."""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from cdfbench.bench.difficulty import scene_features, start_features
from cdfbench.model.obstacles import Sphere
from cdfbench.model.scenario import Scenario
from cdfbench.model.systems import SingleIntegrator
from cdfbench.report.study_figures import pareto_mask, performance_profile
from cdfbench.report.study_tables import paired_table
from cdfbench.studies.study import StudySize, run_study
from cdfbench.studies.tuning import choose, configurations, search_spaces

TINY = StudySize(fields=3, starts=4, train_fields=2, train_starts=3, budget=3)
SYSTEMS = ("single_integrator", "duffing")


@pytest.fixture(scope="module")
def tiny_study(tmp_path_factory):
    out = tmp_path_factory.mktemp("study")
    run_study(out, systems=SYSTEMS, size=TINY, progress=False, log=lambda m: None)
    return out


def test_a_rerun_on_worker_processes_gives_the_same_tables(tiny_study, tmp_path, monkeypatch):
    """The fixture ran serially, each evaluation one piece; the rerun spreads its pairs over
    two worker processes, each evaluation in pieces of 2 fields and 1 (decision P11)."""
    from cdfbench.studies import pieces

    monkeypatch.setattr(pieces, "EVAL_CHUNK", 2)
    run_study(tmp_path, systems=SYSTEMS, size=TINY, progress=False, log=lambda m: None, jobs=2)
    first = pd.read_csv(tiny_study / "results" / "study" / "runs.csv")
    again = pd.read_csv(tmp_path / "results" / "study" / "runs.csv")
    timing = ["step_time_us"]  # wall-clock: the one column a rerun may change
    pd.testing.assert_frame_equal(first.drop(columns=timing), again.drop(columns=timing))
    tuning = [pd.read_csv(d / "results" / "study" / "tuning.csv") for d in (tiny_study, tmp_path)]
    pd.testing.assert_frame_equal(*tuning)

    def without_timing(path):  # the leaderboard's last column is compute per step
        return re.sub(r"\| [^|\n]* \|\n", "|\n", path.read_text())

    findings = without_timing(tiny_study / "reports" / "findings.md")
    assert findings == without_timing(tmp_path / "reports" / "findings.md")
    assert "| compute per step [us] |" in (tiny_study / "reports" / "findings.md").read_text()
    assert (tiny_study / "results" / "tuned.toml").read_text() == (
        tmp_path / "results" / "tuned.toml"
    ).read_text()


def test_every_controller_runs_the_same_starts_and_the_same_budget(tiny_study):
    runs = pd.read_csv(tiny_study / "results" / "study" / "runs.csv")
    for system, group in runs.groupby("system"):
        starts = {
            key: set(zip(g["scene"], g["start"]))
            for key, g in group.groupby(["controller", "setting"])
        }
        assert len(set(map(frozenset, starts.values()))) == 1, system  # paired
    expected = {"single_integrator": 3 * 4, "duffing": 3 * 4}
    for (system, _, _), g in runs.groupby(["system", "controller", "setting"]):
        assert len(g) == expected[system]
    tuning = pd.read_csv(tiny_study / "results" / "study" / "tuning.csv")
    budgeted = tuning[~tuning["probe"]]  # the budget; the edge probes come on top (V7)
    sizes = budgeted.groupby(["system", "controller"]).size()
    untuned = ["nominal", "planner"]  # nothing to tune: their defaults, one configuration
    assert set(sizes.drop(index=untuned, level="controller")) == {TINY.budget}
    assert set(sizes[sizes.index.get_level_values("controller").isin(untuned)]) == {1}
    probes = tuning[tuning["probe"]].groupby(["system", "controller"]).size()
    for (system, controller), count in probes.items():  # at most one per parameter
        assert count <= len(search_spaces()[controller]), (system, controller)
    tuned = tomllib.loads((tiny_study / "results" / "tuned.toml").read_text())
    chosen = tuning[tuning["chosen"]]
    for r in chosen.itertuples():
        params = tuned[r.system][r.controller]
        assert params == __import__("json").loads(r.params)


def test_pieces_resume_and_a_changed_scene_is_a_new_piece(tmp_path):
    small = StudySize(fields=2, starts=3, train_fields=1, train_starts=3, budget=2)
    quiet = {"systems": ("duffing",), "progress": False, "log": lambda m: None}
    run_study(tmp_path, size=small, **quiet)
    parts = tmp_path / "results" / "study" / "parts"
    before = {p.name: p.stat().st_mtime_ns for p in parts.glob("*.csv")}
    run_study(tmp_path, size=small, **quiet)
    after = {p.name: p.stat().st_mtime_ns for p in parts.glob("*.csv")}
    assert after == before  # nothing ran again, nothing rewritten
    bigger = StudySize(fields=2, starts=4, train_fields=1, train_starts=3, budget=2)
    run_study(tmp_path, size=bigger, replace_existing=True, **quiet)
    new = set(p.name for p in parts.glob("*.csv")) - set(before)
    runs = pd.read_csv(tmp_path / "results" / "study" / "runs.csv")
    # the evaluation scenes changed: one new piece per controller and distinct setting (a
    # tuning that chose the defaults runs the defaults' piece for both)
    assert len(new) == len(runs.drop_duplicates(["controller", "params"])) >= 3
    assert set(runs.groupby(["controller", "setting"]).size()) == {2 * 4}  # no old rows


def test_the_report_opens_with_findings_computed_from_the_runs(tiny_study):
    """The leaderboard's rates, the findings' k of n fields, recomputed here from runs.csv;
    no finding rests on a pair-level test."""
    findings = (tiny_study / "reports" / "findings.md").read_text()
    runs = pd.read_csv(tiny_study / "results" / "study" / "runs.csv")
    si = runs[(runs["system"] == "single_integrator") & (runs["setting"] == "tuned")]
    rate = si[si["controller"] == "clf_cbf_qp"]["success"].mean()
    assert f"| clf_cbf_qp | {100 * rate:.1f}% [" in findings
    per_field = si.pivot_table(index=["cluster", "start"], columns="controller",
                               values="success").groupby("cluster").mean()  # fmt: skip
    delta = per_field["qp_cdf"] - per_field["clf_cbf_qp"]
    k, n = int((delta != 0).sum()), len(delta)
    assert f"{k} of {n} fields differ" in findings or (k == 0 and "no field differs" in findings)
    bullets = [line for line in findings.splitlines() if re.match(r"- \*\*[a-z_]+\*\*, ", line)]
    assert 0 < len(bullets) <= 12
    comparisons = [b for b in bullets if "safety" not in b]
    assert all((re.search(r"p (=|<=) ", b) and "Holm" in b) or "differs" in b for b in comparisons)
    assert "McNemar" not in findings and "one family" in findings
    study = (tiny_study / "reports" / "study.md").read_text()
    for figure in ("study_pareto.png", "study_difficulty_single_integrator.png",
                   "study_profiles_duffing.png"):  # fmt: skip
        assert f"figures/{figure}" in study
        assert (tiny_study / "reports" / "figures" / figure).stat().st_size > 10_000


def test_configurations_are_seeded_in_range_and_start_with_the_defaults():
    for name, space in search_spaces().items():
        configs = configurations(name, 24)
        assert len(configs) == (24 if space else 1) and configs[0] == {}  # nominal: no knobs
        assert configs == configurations(name, 24)
        for config in configs[1:]:
            assert set(config) == set(space)
            for key, value in config.items():
                lo, hi = space[key]
                assert lo * (1 - 1e-3) <= value <= hi * (1 + 1e-3)
        # a Latin hypercube: each parameter's 23 draws fall in 23 different strata
        for key, (lo, hi) in space.items():
            u = (np.log([c[key] for c in configs[1:]]) - math.log(lo)) / math.log(hi / lo)
            strata = np.clip((u * 23).astype(int), 0, 22)
            assert len(set(strata)) >= 21  # rounding to 4 digits may move an edge draw


def test_a_new_controller_leaves_the_others_configurations_unchanged():
    from baselines.potential_field import PotentialField
    from cdfbench.controllers import ControllerSpec, register_controller

    before = {name: configurations(name, 24) for name in search_spaces()}

    class New(PotentialField):
        spec = ControllerSpec(tuning={"k_att": (1.0, 10.0)}, in_study=True)

    register_controller("aaa_new", New)
    assert "aaa_new" in search_spaces() and len(configurations("aaa_new", 24)) == 24
    for name, configs in before.items():
        assert configurations(name, 24) == configs


def test_every_system_gets_the_full_sample_and_mpc_cbf_runs_everywhere_by_default():
    """Decisions P10 and P2: the bicycle and the double integrator get the 1,000 paired
    starts of every system, and MPC-CBF runs on every system it applies to."""
    from cdfbench.studies.study import DEFAULT_SIZE, default_only_on, study_systems, system_size

    for system in study_systems():
        assert system_size(system, DEFAULT_SIZE) == DEFAULT_SIZE
    assert DEFAULT_SIZE.fields * DEFAULT_SIZE.starts == 1000
    assert default_only_on() == {}


def test_an_edge_choice_is_probed_inward_and_kept_only_when_the_probe_loses(tiny_study):
    """Decision V7: every chosen configuration left at a range's edge says how its inward
    probe lost; each probe is an earlier configuration with one parameter moved inward."""
    import json

    from cdfbench.studies.tuning import PROBE_AT, at_edge, search_space

    tuning = pd.read_csv(tiny_study / "results" / "study" / "tuning.csv", keep_default_na=False)
    assert tuning["probe"].any()  # the tiny study's choices sit at edges: probes ran
    for (system, controller), g in tuning.groupby(["system", "controller"]):
        chosen = g[g["chosen"]].iloc[0]
        edges = at_edge(controller, json.loads(chosen["params"]), system=system)
        assert chosen["at_edge"] == ",".join(edges)
        said = dict(part.split(": ", 1) for part in chosen["edge_evidence"].split("; ") if part)
        assert set(said) == set(edges)
        params = {int(r.config): json.loads(r.params) for r in g.itertuples()}
        for name in edges:  # the probe of this very choice, or the allowance was spent
            if said[name].startswith("not probed"):
                assert g["probe"].sum() == 4
                continue
            probe = int(re.match(r"probe (\d+) lost: ", said[name]).group(1))
            moved = {k for k in params[probe] if params[probe][k] != params[chosen["config"]][k]}
            assert moved == {name}
        earlier = [json.loads(p) for p in g.loc[~g["probe"], "params"]]
        for probe in g.loc[g["probe"], "params"]:
            probe = json.loads(probe)
            parents = [c for c in earlier if len(c) == len(probe)
                       and sum(c[k] != probe[k] for k in probe) == 1]  # fmt: skip
            assert parents, probe
            moved = next(k for k in probe if parents[0][k] != probe[k])
            lo, hi = search_space(controller, system)[moved]
            u = (math.log(probe[moved]) - math.log(lo)) / (math.log(hi) - math.log(lo))
            assert min(u, 1 - u) == pytest.approx(PROBE_AT, abs=1e-3)
            earlier.append(probe)


def test_why_kept_names_the_first_criterion_that_decided():
    from cdfbench.studies.tuning import why_kept

    summary = pd.DataFrame({
        "config": [0, 1, 2, 3, 4],
        "collisions": [0, 1, 0, 0, 0],
        "success": [1.0, 1.0, 0.9, 1.0, 1.0],
        "time_charged": [7.0, 7.0, 7.0, 7.5, 7.02],
        "median_clearance": [0.3, 0.5, 0.5, 0.5, 0.2],
    })  # fmt: skip
    assert why_kept(summary, 0, 1) == "1 more collisions inward"
    assert why_kept(summary, 0, 2) == "success -10.0% inward"
    assert why_kept(summary, 0, 3).startswith("time +7.1% over the plateau's best")
    assert why_kept(summary, 0, 4) == "median clearance -0.1 inward"


def test_choose_takes_the_fewest_collisions_then_the_plateau_then_the_margin():
    """Decision V3: fewest collisions, highest success, then of the times within 1% of the
    best the largest median clearance (the lower index on a full tie)."""
    from cdfbench.studies.tuning import plateau

    summary = pd.DataFrame({
        "config": [0, 1, 2, 3, 4, 5],
        "collisions": [0, 2, 0, 0, 0, 0],
        "success": [1.0, 1.0, 1.0, 1.0, 1.0, 0.9],
        "time_charged": [9.0, 5.0, 7.0, 7.05, 7.0, 6.0],
        "median_clearance": [0.3, 0.5, 0.1, 0.2, 0.1, 0.9],
    })  # fmt: skip
    # 1 is faster but collides; 5 is faster but fails more; 2, 3 (within 1%) and 4 tie
    assert plateau(summary).tolist() == [False, False, True, True, True, False]
    assert choose(summary) == 3  # the widest margin of the plateau
    summary.loc[3, "time_charged"] = 7.1  # 1.4% slower: off the plateau
    assert choose(summary) == 2  # 2 and 4 tie on everything: the lower index
    summary["edges"] = [0, 0, 1, 0, 0, 0]  # 2 has a parameter at a range's edge (V7)
    assert choose(summary) == 4  # the full tie goes to the one at no edge


def test_clearances_within_one_per_cent_tie_and_go_to_the_fewer_edges():
    """Decision V8: a median clearance 0.5% (or 1e-16) wider does not keep an edge."""
    from cdfbench.studies.tuning import CLEARANCE_TOLERANCE, why_kept

    summary = pd.DataFrame({
        "config": [0, 1, 2],
        "collisions": [0, 0, 0],
        "success": [1.0, 1.0, 1.0],
        "time_charged": [7.0, 7.0, 7.0],
        "median_clearance": [0.1, 0.1 * (1 - CLEARANCE_TOLERANCE / 2), 0.1 + 2e-16],
        "edges": [1, 0, 1],
    })  # fmt: skip
    assert choose(summary) == 1  # within 1% of the widest: the one at no edge
    assert why_kept(summary, 0, 2).startswith("a full tie inward")
    summary.loc[1, "median_clearance"] = 0.1 * (1 - 2 * CLEARANCE_TOLERANCE)
    assert choose(summary) == 0  # 2% narrower is margin given up: 0 and 2 tie, the lower
    assert why_kept(summary, 0, 1) == "median clearance -0.002 inward"
    # within 1% of the choice but not of the plateau's widest: it lost on clearance
    summary["median_clearance"] = [0.995, 0.989, 1.0]
    summary["edges"] = [1, 0, 2]
    assert choose(summary) == 0 and why_kept(summary, 0, 1).startswith("median clearance")


def test_pareto_front_of_a_hand_made_set():
    time = np.array([10.0, 12.0, 8.0, 15.0, 8.0])
    clearance = np.array([0.5, 0.6, 0.2, 0.55, 0.1])
    assert list(pareto_mask(time, clearance)) == [True, True, True, False, False]


def test_performance_profile_of_a_hand_made_table():
    costs = pd.DataFrame({"a": [1.0, 2.0, np.nan, np.nan], "b": [2.0, 2.0, 4.0, np.nan]})
    profile = performance_profile(costs, np.array([1.0, 2.0, 10.0]))
    # problem 4 nobody solved: dropped; a best on 1 and 2 (tie), fails 3; b best on 2 and 3
    assert profile["a"].tolist() == pytest.approx([2 / 3, 2 / 3, 2 / 3])
    assert profile["b"].tolist() == pytest.approx([2 / 3, 1.0, 1.0])


def two_circle_scene(starts):
    return Scenario(
        name="gap",
        system=SingleIntegrator(2),
        target=(10.0, 0.0),
        initial_states=starts,
        obstacles=(Sphere((5.0, 1.0), 0.7, 1.2), Sphere((5.0, -1.0), 0.7, 1.2)),
        u_min=-2.0,
        u_max=2.0,
    )


def test_difficulty_features_of_a_gap_between_two_circles():
    scene = two_circle_scene([(0.0, 0.0), (0.0, 1.0), (0.0, 4.0)])
    features = scene_features(scene)
    assert features["n_obstacles"] == 2 and features["ring_overlaps"] == 1  # 2 < 1.2 + 1.2
    through = start_features(scene, (0.0, 0.0))  # the line passes between the two circles
    assert through["line_blocked"] is False and through["line_ring_overlap"] is True
    assert through["narrowest_gap"] == pytest.approx(2.0 - 0.7 - 0.7)
    hit = start_features(scene, (0.0, 1.0))  # y = 1 -> 0 crosses the upper circle
    assert hit["line_blocked"] is True
    above = start_features(scene, (0.0, 4.0))  # passes above both: between no pair
    assert math.isnan(above["narrowest_gap"])
    # the covered fraction: two discs of radius 0.7 in the box of the sensing rings, starts, goal
    box = (10.0 - 0.0) * (4.0 - (-2.2))
    assert features["area_covered"] == pytest.approx(2 * math.pi * 0.7**2 / box, rel=0.03)


def test_paired_table_counts_discordant_pairs_and_holm_adjusts():
    rng = np.random.default_rng(0)
    rows = []
    for controller, rate in (("qp_cdf", 0.6), ("clf_cbf_qp", 0.95)):
        for field in range(10):
            for start in range(20):
                success = rng.random() < rate
                rows.append({
                    "controller": controller, "setting": "defaults", "scene": f"f{field}",
                    "start": start, "cluster": field, "success": success,
                    "time_to_goal": 8.0 + rng.random() if success else np.nan,
                    "min_clearance": rng.random(), "path_length": 10 + rng.random(),
                    "control_effort": 20 + rng.random(),
                })  # fmt: skip
    runs = pd.DataFrame(rows)
    table = paired_table(runs, "defaults").iloc[0]
    a = runs[runs["controller"] == "qp_cdf"]["success"].to_numpy()
    b = runs[runs["controller"] == "clf_cbf_qp"]["success"].to_numpy()
    assert (table["a_only"], table["b_only"]) == (int(np.sum(a & ~b)), int(np.sum(~a & b)))
    assert table["difference_lo"] < table["difference"] < table["difference_hi"]
    assert table["p_success_holm"] >= table["p_success"]
    assert table["mdd"] > 0 and table["time_to_goal_pairs"] == int(np.sum(a & b))


def test_docs_results_lists_every_study_column(tiny_study):
    from pathlib import Path

    doc = (Path(__file__).parent.parent / "docs" / "results.md").read_text()
    section = doc[doc.index("## The comparison study") :]
    for column in pd.read_csv(tiny_study / "results" / "study" / "runs.csv").columns:
        assert f"| `{column}` |" in section, column


def test_repeated_names_count_once_and_one_controller_has_no_paired_table(tmp_path):
    quiet = {"size": TINY, "progress": False, "log": lambda m: None}
    run_study(tmp_path, systems=("duffing", "duffing"), controllers=("qp_cdf", "qp_cdf"),
              **quiet)  # fmt: skip
    runs = pd.read_csv(tmp_path / "results" / "study" / "runs.csv")
    assert len(runs) == 2 * 3 * 4  # one system, one controller, two settings, 12 starts
    assert "Paired," not in (tmp_path / "reports" / "study.md").read_text()


def test_a_study_without_tuning_leaves_no_earlier_tuning_beside_it(tiny_study, tmp_path):
    import shutil

    shutil.copytree(tiny_study, tmp_path, dirs_exist_ok=True)
    assert (tmp_path / "results" / "tuned.toml").exists()
    run_study(tmp_path, systems=("duffing",), size=TINY, tune=False, progress=False,
              replace_existing=True, log=lambda m: None)  # fmt: skip
    assert not (tmp_path / "results" / "tuned.toml").exists()
    assert not (tmp_path / "results" / "study" / "tuning.csv").exists()
    figures = {p.name for p in (tmp_path / "reports" / "figures").glob("study_*")}
    assert figures == {"study_profiles_duffing.png"}  # the other systems' are gone


def test_a_study_of_another_scope_is_refused_and_nothing_changes(tiny_study, tmp_path):
    """Issue 30: the README's ``study --systems single_integrator`` replaced the committed
    study of every system. Now it is refused before any run, every file as it was."""
    import shutil

    from cdfbench.exceptions import CdfbenchError

    shutil.copytree(tiny_study, tmp_path, dirs_exist_ok=True)
    before = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    for change in ({"systems": ("single_integrator",)}, {"size": replace(TINY, budget=4)},
                   {"controllers": ("qp_cdf", "clf_cbf_qp")}, {"eval_seed": 7}):  # fmt: skip
        kwargs = {"systems": SYSTEMS, "size": TINY, **change}
        with pytest.raises(CdfbenchError, match="--replace to replace it") as caught:
            run_study(tmp_path, progress=False, log=lambda m: None, **kwargs)
        assert "differs in" in str(caught.value)
    after = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    assert after == before


def test_every_failed_run_has_a_cause(tiny_study):
    from cdfbench.sim.causes import CAUSES

    runs = pd.read_csv(tiny_study / "results" / "study" / "runs.csv", keep_default_na=False)
    failed = runs[runs["status"] != "reached"]
    assert len(failed)  # the tiny study has failures (QP-CDF's traps)
    assert failed["failure_cause"].isin(CAUSES).all()
    assert (runs.loc[runs["status"] == "reached", "failure_cause"] == "").all()


def test_a_probe_the_training_fields_cannot_separate_joins_the_plateau():
    """V7: a probe slower than the tolerance but not by a paired test across the training
    fields (Wilcoxon, p >= 0.05) joins the plateau; consistently slower on every field, not."""
    from cdfbench.studies.tuning import SEPARABLE_P, plateau, time_p

    rng = np.random.default_rng(0)
    fields = np.repeat([f"f{i}" for i in range(10)], 10)
    kept = pd.DataFrame({"scene": fields, "start": np.tile(range(10), 10),
                         "time_charged": rng.uniform(4.0, 6.0, 100)})  # fmt: skip
    noisy = kept.assign(time_charged=kept["time_charged"] + rng.normal(0.05, 0.5, 100))
    slower = kept.assign(time_charged=kept["time_charged"] * 1.02)
    assert time_p(kept, noisy) >= SEPARABLE_P  # 1% slower on average, noise across fields
    assert time_p(kept, slower) < SEPARABLE_P  # 2% slower on every field
    assert time_p(kept, kept) == 1.0
    one_scene = kept.assign(scene="duffing")  # the unit is then the start
    assert time_p(one_scene, one_scene.assign(time_charged=one_scene["time_charged"] + 1)) < 0.05
    summary = pd.DataFrame({"config": [0, 1], "collisions": [0, 0], "success": [1.0, 1.0],
                            "time_charged": [5.0, 5.2], "median_clearance": [0.1, 0.2],
                            "joined": [False, False]})  # fmt: skip
    assert plateau(summary).tolist() == [True, False] and choose(summary) == 0
    summary.loc[1, "joined"] = True
    assert plateau(summary).tolist() == [True, True] and choose(summary) == 1  # its margin
