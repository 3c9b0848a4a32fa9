"""The scene classes in the study: the same starts for every controller, a table per
class, and the intensity and gap sweeps."""

from __future__ import annotations

import pandas as pd
import pytest

from cdfbench import suite_scenarios
from cdfbench.controllers import is_applicable
from cdfbench.exceptions import CdfbenchError, UnknownName
from cdfbench.studies.scene_study import CLASSES, CONTROLLERS, SWEEPS, write_scene_study


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("scenes")
    written = write_scene_study(out, out / "reports", fields=2, starts=2, tuned=False,
                                progress=False, log=lambda m: None)  # fmt: skip
    statuses = pd.concat([pd.read_csv(path)["status"] for path in written.runs])
    assert set(statuses) <= {"reached", "collision", "stalled", "timeout"}
    return out, written.report


def test_every_class_has_every_applicable_controller_on_the_same_starts(study):
    out, _ = study
    runs = pd.read_csv(out / "results" / "scene_classes" / "classes.csv")
    assert list(dict.fromkeys(runs["scene_class"])) == list(CLASSES)
    for _, group in runs.groupby("scene_class"):
        starts = {c: set(zip(g["scene"], g["start"])) for c, g in group.groupby("controller")}
        assert set(starts) == set(CONTROLLERS)  # every one applies to planar scenes
        assert len({frozenset(s) for s in starts.values()}) == 1  # the same starts
        assert len(next(iter(starts.values()))) == 4  # 2 fields x 2 starts
    assert runs["status"].isin(["reached", "collision", "stalled", "timeout"]).all()


def test_the_symmetry_probe_runs_apart_and_is_never_pooled(study):
    out, report = study
    classes = pd.read_csv(out / "results" / "scene_classes" / "classes.csv")
    probes = pd.read_csv(out / "results" / "scene_classes" / "probes.csv")
    assert "head_on_axis" not in set(classes["scene_class"])
    assert set(probes["scene_class"]) == {"head_on_axis"} and (probes["start"] == 0).all()
    assert probes.groupby("controller").size().eq(2).all()  # 2 fields, one start each
    assert set(probes["controller"]) == set(CONTROLLERS)
    text = report.read_text()
    section = text[text.index("### Measure-zero starts") :]
    assert "| controller | reached | stalled | collision | timeout | other |" in section
    assert "success" not in section.split("\n\n### ")[0].split("Outcome counts")[1]


def test_the_sweeps_run_every_level_on_their_own_scenes(study):
    out, report = study
    for suite, (option, values) in SWEEPS.items():
        if suite not in CLASSES:  # the moving classes, asked for by name (test_moving.py)
            continue
        runs = pd.read_csv(out / "results" / "scene_classes" / f"{suite}__{option}.csv")
        assert sorted(runs[option].unique()) == sorted(values)
        assert runs.groupby(option)["scene"].nunique().eq(2).all()
        assert (out / "reports" / "figures" / f"scene_{suite}__{option}.png").exists()
    from cdfbench.report.sections import body_of, read_sections

    text = body_of(report)
    assert text.startswith("## Scene classes")
    assert [s.title for s in read_sections(report.parent) if s.name == report.name] == [
        "Scene classes"
    ]
    for heading in ("### Head-on", "### U-trap open away", "### U-trap open towards",
                    "### Corridor", "### Poisson forest", "against the forest's intensity",
                    "against the gap width"):  # fmt: skip
        assert heading in text


def test_the_forest_grows_with_the_intensity(study):
    counts = [sum(len(s.obstacles) for s in suite_scenarios("poisson_forest", 100, n_fields=4,
              n_starts=2, intensity=v)) for v in SWEEPS["poisson_forest"][1]]  # fmt: skip
    assert counts == sorted(counts) and counts[-1] > 3 * counts[0]


def test_bad_names_are_refused():
    with pytest.raises(CdfbenchError, match="no scene class 'u_trp'.*did you mean 'u_trap'"):
        write_scene_study(None, "/tmp", classes=["u_trp"])
    with pytest.raises(UnknownName):
        write_scene_study(None, "/tmp", controllers=["bogus"])
    head_on = suite_scenarios("head_on")[0]
    assert all(is_applicable(c, head_on) for c in CONTROLLERS)


def test_every_run_carries_its_scenes_difficulty_features(study):
    from cdfbench.bench.difficulty import FEATURES

    out, _ = study
    runs = pd.read_csv(out / "results" / "scene_classes" / "classes.csv")
    assert set(FEATURES) <= set(runs.columns)
    head_on = runs[runs["scene_class"] == "head_on"]
    assert head_on["line_blocked"].all() and (head_on["n_obstacles"] == 1).all()
    text = (out / "reports" / "scene_classes.md").read_text()
    headers = [line for line in text.splitlines() if "| controller | success |" in line]
    levels = {line.split(" | ")[0].lstrip("| ") for line in headers}
    assert headers and all(line.split(" | ")[1] == "controller" for line in headers)
    assert levels == {"scene_class", "gap", "intensity"}  # never a difficulty feature
