"""The harness end to end on tiny grids: rows, columns, determinism, resume, the report."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from cdfbench.bench.grid import build_grid, run_grid
from cdfbench.bench.results import COLUMN_NAMES, REPRODUCIBLE_COLUMNS, ResultsFile
from cdfbench.controllers import register_controller
from cdfbench.controllers.base import Controller, QPStatus, StepInfo
from cdfbench.exceptions import ResultsError
from cdfbench.report.markdown import write_report

TINY = {
    "random_obstacles": {
        "n_fields": 1,
        "n_starts": 1,
        "systems": ("single_integrator",),
        "horizon": 15.0,
    }
}


def tiny_grid(controllers=("qp_cdf", "grad_rho")):
    return build_grid(
        suites=["random_obstacles"],
        controllers=list(controllers),
        solvers=["piqp"],
        seeds=[0, 1],
        suite_options=TINY,
    )


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("tiny")
    cells = tiny_grid()
    csv = run_grid(cells, out / "results", progress=False)
    return cells, csv, out


def test_tiny_grid_rows_and_columns(tiny_run):
    cells, csv, _ = tiny_run
    frame = pd.read_csv(csv)
    assert list(frame.columns) == COLUMN_NAMES
    assert len(frame) == 4 == len(cells)
    assert set(frame["controller"]) == {"qp_cdf", "grad_rho"}
    assert set(frame["seed"]) == {0, 1}
    assert set(frame["solver"]) == {"piqp", "none"}
    assert frame["status"].isin(["reached", "collision", "stalled", "timeout"]).all()
    assert frame["run_id"].is_unique


def test_same_grid_gives_identical_outcomes(tiny_run, tmp_path):
    cells, csv, _ = tiny_run
    again = run_grid(tiny_grid(), tmp_path / "again", progress=False)
    a, b = pd.read_csv(csv), pd.read_csv(again)
    pd.testing.assert_frame_equal(
        a[REPRODUCIBLE_COLUMNS], b[REPRODUCIBLE_COLUMNS], check_exact=True
    )
    assert np.allclose(a["min_clearance"], b["min_clearance"], rtol=0, atol=0)


def test_resumed_run_equals_uninterrupted(tiny_run, tmp_path):
    cells, csv, _ = tiny_run
    out = tmp_path / "resumed"
    run_grid(cells[:1], out, progress=False)  # "interrupted" after one run
    with open(out / "results.csv", "a") as fh:
        fh.write("deadbeef,random_obstacles,torn")  # a torn line, as a crash leaves
    resumed = run_grid(cells, out, progress=False)
    a, b = pd.read_csv(csv), pd.read_csv(resumed)
    pd.testing.assert_frame_equal(
        a[REPRODUCIBLE_COLUMNS], b[REPRODUCIBLE_COLUMNS], check_exact=True
    )


def test_existing_cells_are_skipped_unless_rerun(tiny_run, tmp_path):
    cells, csv, _ = tiny_run
    out = tmp_path / "skip"
    run_grid(cells[:2], out, progress=False)
    first = pd.read_csv(out / "results.csv")
    run_grid(cells[:2], out, progress=False)
    assert pd.read_csv(out / "results.csv")["wall_time_s"].tolist() == first["wall_time_s"].tolist()
    run_grid(cells[:2], out, rerun=True, progress=False)
    after = pd.read_csv(out / "results.csv")
    assert len(after) == 2 and after["wall_time_s"].tolist() != first["wall_time_s"].tolist()


def test_processes_give_the_serial_outcomes(tiny_run, tmp_path):
    cells, csv, _ = tiny_run
    parallel = run_grid(cells, tmp_path / "par", jobs=2, progress=False)
    a, b = pd.read_csv(csv), pd.read_csv(parallel)
    pd.testing.assert_frame_equal(
        a[REPRODUCIBLE_COLUMNS], b[REPRODUCIBLE_COLUMNS], check_exact=True
    )


def test_report_contains_its_table(tiny_run):
    _, csv, out = tiny_run
    index = write_report(csv, out / "reports").read_text()
    assert "[grid.md](grid.md)" in index and "## Setup" in index
    report = (out / "reports" / "grid.md").read_text()
    assert "## random_obstacles" in report
    assert "| qp_cdf | piqp | 2 |" in report and "| grad_rho | none | 2 |" in report
    assert (out / "reports" / "summary.csv").exists()
    assert (out / "reports" / "figures" / "success_rates.png").exists()


def test_not_applicable_is_recorded(tmp_path):
    cells = build_grid(suites=["duffing"], controllers=["grad_rho"], solvers=["piqp"])
    frame = pd.read_csv(run_grid(cells, tmp_path, progress=False))
    assert (frame["status"] == "not_applicable").all() and len(frame) == 7


class StraightLine(Controller):
    """A user's controller: full speed towards the goal, from a test module."""

    name = "straight_line"

    def reset(self, scenario):
        self.target = scenario.target

    def control(self, t, x):
        d = self.target - x[:2]
        return 2.0 * d / max(np.linalg.norm(d), 1e-9), StepInfo(QPStatus.NO_QP, mode="closed_form")


def test_user_controller_runs_through_the_harness(tmp_path):
    register_controller("straight_line", StraightLine)
    cells = build_grid(suites=["dubins"], controllers=["straight_line"])
    frame = pd.read_csv(run_grid(cells, tmp_path, progress=False))
    assert len(frame) == 1 and frame["solver"].iloc[0] == "none"
    # the straight line crosses an obstacle: the heading law's guard stops the car in front
    assert frame["status"].iloc[0] == "stalled" and frame["min_clearance"].iloc[0] > 0
    # stopped where the line meets the circle off its centre: the pull to the goal and the
    # circle's normal are not opposed (cosine -0.87 > -0.9), so not a boundary equilibrium
    assert frame["failure_cause"].iloc[0] == "stopped_elsewhere"


def test_a_run_that_raises_is_an_error_row(tmp_path):
    class Broken(StraightLine):
        name = "broken"

        def control(self, t, x):
            raise RuntimeError("boom")

    register_controller("broken", Broken)
    cells = build_grid(suites=["dubins"], controllers=["broken", "grad_rho"])
    frame = pd.read_csv(run_grid(cells, tmp_path, progress=False))
    broken = frame[frame["controller"] == "broken"].iloc[0]
    assert broken["status"] == "error" and broken["error_type"] == "RuntimeError"
    assert "boom" in broken["error_msg"]
    assert frame[frame["controller"] == "grad_rho"]["status"].iloc[0] == "reached"


def test_torn_line_is_dropped(tmp_path):
    path = tmp_path / "r.csv"
    results = ResultsFile(path)
    results.start()
    results.append({"run_id": "a", "status": "reached"})
    with open(path, "a") as fh:
        fh.write("b,partial")
    try:  # a torn row kept would be read as a damaged one: the check must fail, not crash
        kept = results.read()["run_id"].tolist()
    except ResultsError as exc:
        pytest.fail(f"the torn last row was kept: {exc}")
    assert kept == ["a"]
    results.start()
    assert path.read_text().endswith("\n") and "partial" not in path.read_text()


def test_traces_are_written(tmp_path):
    cells = build_grid(suites=["dubins"], controllers=["grad_rho"])
    run_grid(cells, tmp_path, traces=True, progress=False)
    (trace,) = list((tmp_path / "traces").glob("*.npz"))
    data = np.load(trace)
    n = len(data["u"])
    assert data["x"].shape == (n + 1, 3) and data["t"].shape == (n + 1,)
    assert data["qp_status"].shape == (n,) and str(data["status"]) == "reached"
    assert trace.stem == cells[0].run_id


def test_solver_study_runs_the_other_solvers_on_the_first_starts():
    options = {"random_obstacles": {**TINY["random_obstacles"], "n_starts": 3}}
    cells = build_grid(
        suites=["random_obstacles"],
        controllers=["qp_cdf", "clf_cbf_qp"],
        solvers=["piqp", "osqp", "cdf_exact"],
        suite_options=options,
        study_starts=1,
    )
    by = {}
    for c in cells:
        by.setdefault((c.controller, c.solver), set()).add(c.start_index)
    assert by == {
        ("qp_cdf", "cdf_exact"): {0, 1, 2},  # its own solver: every start
        ("qp_cdf", "piqp"): {0},
        ("qp_cdf", "osqp"): {0},
        ("clf_cbf_qp", "piqp"): {0, 1, 2},  # no own solver: the first listed
        ("clf_cbf_qp", "osqp"): {0},
    }
    assert len(build_grid(suites=["random_obstacles"], controllers=["qp_cdf"],
                          solvers=["piqp", "cdf_exact"], suite_options=options)) == 6  # fmt: skip


def test_report_compares_solvers_on_the_same_runs():
    from cdfbench.report.markdown import ALL_STARTS, SOLVER_STUDY, summarise

    rows = []
    for start in range(3):
        for solver in ("cdf_exact", "piqp") if start == 0 else ("cdf_exact",):
            status = "stalled" if (solver, start) == ("cdf_exact", 2) else "reached"
            rows.append(
                {
                    "suite": "s",
                    "scenario": "a",
                    "seed": 0,
                    "start_index": start,
                    "controller": "qp_cdf",
                    "solver": solver,
                    "settings": "default",
                    "status": status,
                    "time_to_goal": 1.0,
                    "min_clearance": 0.1,
                    "qp_infeasible_steps": 0,
                    "n_steps": 10,
                    "solve_time_median_us": 5.0,
                    "solve_time_p95_us": 6.0,
                }  # fmt: skip
            )
    summary = summarise(pd.DataFrame(rows)).set_index(["table", "solver"])
    assert summary.loc[(ALL_STARTS, "cdf_exact"), "n"] == 3
    assert (ALL_STARTS, "piqp") not in summary.index  # it ran on one start of three
    assert summary.loc[(SOLVER_STUDY, "piqp"), "n"] == 1
    assert summary.loc[(SOLVER_STUDY, "cdf_exact"), "n"] == 1  # the same start only
    assert summary.loc[(ALL_STARTS, "cdf_exact"), "success_rate"] == pytest.approx(2 / 3)


def test_every_solver_of_our_own_records_a_version():
    from cdfbench.bench.grid import SOLVER_PACKAGES, _versions, own_solvers

    for solver in own_solvers():
        assert solver in SOLVER_PACKAGES
        assert _versions(solver)["solver_version"]  # numba's, not empty


def test_run_ids_tell_apart_every_field_of_a_cell():
    """Presets, solvers, seeds and starts each give their own run id (a resume must never
    take one cell's row for another's)."""
    cells = build_grid(
        suites=["random_obstacles"],
        controllers=["qp_cdf"],
        solvers=["piqp", "osqp"],
        seeds=[0, 1],
        settings=("default", "high_accuracy"),
        suite_options={"random_obstacles": {"n_fields": 1, "n_starts": 2}},
    )
    keys = {(c.scenario.name, c.seed, c.start_index, c.solver, c.settings) for c in cells}
    # seeds, systems (planar, car facing the goal, car at random headings), starts, solvers, presets
    assert len(keys) == len(cells) == 2 * 3 * 2 * 2 * 2
    assert len({c.run_id for c in cells}) == len(cells)


def test_results_file_keeps_every_float_bit(tmp_path):
    row = {name: "" for name in COLUMN_NAMES}
    values = {"min_clearance": 0.1 + 0.2, "time_to_goal": 1 / 3, "wall_time_s": 2.0**-40}
    row.update(run_id="r1", status="reached", success=True, collided=False, **values)
    results = ResultsFile(tmp_path / "results.csv")
    results.start()
    results.append(row)
    frame = results.read()
    for name, value in values.items():
        assert frame[name].iloc[0] == value  # exact: the CSV holds repr()


def test_a_results_file_of_another_version_is_refused_before_any_run(tmp_path):
    """Its rows cannot be mixed with this version's: refused with what to do, or set aside
    (never deleted) by a rerun."""
    from cdfbench.exceptions import ResultsError

    old = tmp_path / "results.csv"
    old.write_text("run_id,status\nabc,reached\n")
    cells = build_grid(suites=["dubins"], controllers=["grad_rho"])
    with pytest.raises(ResultsError, match=r"--rerun, which sets it aside as results.csv.stale"):
        run_grid(cells, tmp_path, progress=False)
    assert not (tmp_path / "paths").exists() or not any((tmp_path / "paths").iterdir())
    run_grid(cells, tmp_path, progress=False, rerun=True)
    assert (tmp_path / "results.csv.stale").read_text() == "run_id,status\nabc,reached\n"
    assert list(pd.read_csv(tmp_path / "results.csv").columns) == COLUMN_NAMES


def test_docs_results_lists_every_column_as_the_code_defines_it():
    from pathlib import Path

    from cdfbench.bench.results import COLUMNS

    doc = (Path(__file__).parent.parent / "docs" / "results.md").read_text()
    for name, dtype, unit, meaning in COLUMNS:
        text = meaning.replace(" | ", " / ").replace("|", "/")  # a table cell holds no bar
        assert f"| `{name}` | {dtype} | {unit or '-'} | {text} |" in doc, name


def test_the_report_assembles_the_sections_the_studies_wrote(tiny_run, tmp_path):
    """report/markdown.py knows no study by name: a section file a study writes
    (report.sections.write_section) is linked from README.md (a part) or stitched into
    grid.md (a grid section) in its order, and a rebuilt report elsewhere brings it."""
    from cdfbench.report.sections import read_sections, write_section

    _, csv, out = tiny_run
    reports = out / "reports"
    write_section(reports / "zz_part.md", "# Mine\n\nmy table", title="Mine",
                  summary="a study of my own", place="part", order=5)  # fmt: skip
    write_section(reports / "zz_grid.md", "my map", title="My maps", summary="",
                  place="grid", order=99)  # fmt: skip
    index = write_report(csv, reports).read_text()
    contents = index[index.index("## Contents") : index.index("## Setup")]
    assert contents.index("[zz_part.md](zz_part.md): a study of my own") < contents.index(
        "[grid.md](grid.md)"
    )
    assert "my maps" in contents  # grid.md's line names the sections it holds
    grid = (reports / "grid.md").read_text()
    assert "## My maps\n\nmy map\n" in grid
    assert grid.index("## My maps") > grid.index("## random_obstacles")
    elsewhere = tmp_path / "elsewhere"
    write_report(csv, elsewhere)  # a report rebuilt from the run's results
    assert {s.name for s in read_sections(elsewhere)} >= {"zz_part.md", "zz_grid.md"}
    for name in ("zz_part.md", "zz_grid.md"):
        (reports / name).unlink()


def test_the_grid_report_writes_no_other_command_s_section():
    """The solver accuracy, performance and paper sections are written by `run`'s accuracy
    phase, `perf` and `paper` as section files; report/markdown.py builds none of them."""
    from cdfbench.report import markdown

    source = Path(markdown.__file__).read_text()
    for title in ("Solver accuracy", "## Performance", "The paper's figures", "accuracy.csv",
                  "Basin maps", "Frame invariance", "Diagnosis"):  # fmt: skip
        assert title not in source, title


class Flaky(StraightLine):
    """Raises until the fault is fixed (a class attribute the test flips)."""

    name = "flaky"
    fixed = False

    def control(self, t, x):
        if not Flaky.fixed:
            raise RuntimeError("a fault fixed since")
        return super().control(t, x)


def test_a_resume_runs_the_error_rows_again(tmp_path):
    """A row that ended in error is not reused on resume (issue 30: "reused 2 of 2"): it
    runs again, the new row replaces it, and the runs that ended otherwise are reused."""
    register_controller("flaky", Flaky)
    cells = build_grid(suites=["dubins"], controllers=["flaky", "grad_rho"])
    first = ResultsFile(run_grid(cells, tmp_path, progress=False)).read()
    assert dict(zip(first["controller"], first["status"]))["flaky"] == "error"
    Flaky.fixed = True
    try:
        said: list[str] = []
        second = ResultsFile(run_grid(cells, tmp_path, progress=False, log=said.append)).read()
    finally:
        Flaky.fixed = False
    assert len(second) == 2 and dict(zip(second["controller"], second["status"]))["flaky"] == (
        "stalled"
    )
    assert any("running again 1 runs that ended in error" in m for m in said)
    assert any("reused 1 of 2 runs" in m for m in said)
    kept = second.set_index("controller").loc["grad_rho", "wall_time_s"]
    assert kept == first.set_index("controller").loc["grad_rho", "wall_time_s"]  # reused


def test_an_edited_plugin_does_not_reuse_its_old_rows(tmp_path, monkeypatch):
    """A run id carries the source of a controller's module when it is not cdfbench's
    (issue 30: a plugin edited from speed 2 to 1 was "reused 6 of 6" with the old times);
    a built-in's is the version's, so the committed results stay reusable."""
    import importlib
    import os
    import sys

    from cdfbench.bench.grid import plugin_fingerprint

    source = (
        "import numpy as np\n"
        "from cdfbench.controllers.base import Controller, QPStatus, StepInfo\n\n"
        "class GoEdited(Controller):\n"
        "    name = 'go_edited'\n"
        "    def reset(self, scenario):\n"
        "        self.target = scenario.target\n"
        "    def control(self, t, x):\n"
        "        d = self.target - x[:2]\n"
        "        return SPEED * d / max(np.linalg.norm(d), 1e-9), StepInfo(QPStatus.NO_QP)\n"
    )
    module_file = tmp_path / "plugin_being_edited.py"
    module_file.write_text("SPEED = 2.0\n" + source)
    monkeypatch.syspath_prepend(str(tmp_path))
    module = importlib.import_module("plugin_being_edited")
    register_controller("go_edited", module.GoEdited)
    plugin_fingerprint.cache_clear()
    before = build_grid(suites=["dubins"], controllers=["go_edited"])[0].run_id
    module_file.write_text("SPEED = 1.0\n" + source)
    os.utime(module_file, (1e9, 1e9))  # another mtime: the source is read again
    plugin_fingerprint.cache_clear()
    after = build_grid(suites=["dubins"], controllers=["go_edited"])[0].run_id
    assert before != after
    assert plugin_fingerprint("qp_cdf") is None and plugin_fingerprint("apf") is None
    sys.modules.pop("plugin_being_edited", None)


def test_a_row_cut_mid_file_is_refused_and_a_torn_last_row_is_said(tmp_path, capfd):
    """A row with fewer fields than the header (cut mid-file, after its status) was read
    as a run with NaN metrics; a torn last row was dropped without a word."""
    from cdfbench.bench import results as results_module

    path = tmp_path / "results.csv"
    results = ResultsFile(path)
    results.start()
    for run_id in ("a", "b"):
        results.append({"run_id": run_id, "status": "reached", "min_clearance": 0.5})
    lines = path.read_text().splitlines(keepends=True)
    cut = lines[1][: lines[1].index("reached") + len("reached")] + "\n"
    path.write_text(lines[0] + cut + lines[2])
    with pytest.raises(ResultsError, match=r"its row 1 has not the \d+ fields of the header"):
        results.read()
    path.write_text(lines[0] + lines[1] + lines[2][:20])  # torn by a crash mid-write
    results_module._TORN_SAID.discard(path)
    capfd.readouterr()
    assert results.read()["run_id"].tolist() == ["a"]
    results.read()
    err = capfd.readouterr().err
    assert err.count("its last row was cut by a crash mid-write") == 1  # said once


def test_a_results_file_that_is_a_symbolic_link_is_refused(tmp_path):
    """Issue 30: the rows were appended through a symlink to a file outside --out."""
    outside = tmp_path / "outside.csv"
    outside.write_text("")
    out = tmp_path / "out"
    out.mkdir()
    (out / "results.csv").symlink_to(outside)
    cells = build_grid(suites=["duffing"], controllers=["nominal"])[:1]
    with pytest.raises(ResultsError, match="is a symbolic link"):
        run_grid(cells, out, progress=False)
    assert outside.read_text() == ""
