"""The command line: exit codes and messages, no tracebacks."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from cdfbench.__main__ import main

ROOT = Path(__file__).parent.parent


def test_list(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "qp_cdf (QP)" in out and "random_obstacles" in out and "piqp" in out


def test_unknown_controller_lists_the_known(capsys, tmp_path):
    assert main(["run", "--controllers", "qp_cfd", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "controller 'qp_cfd' not in" in err and "Did you mean 'qp_cdf'" in err


def test_unknown_suite(capsys, tmp_path):
    assert main(["run", "--suite", "dufing", "--out", str(tmp_path)]) == 2
    assert "Did you mean 'duffing'" in capsys.readouterr().err


def test_solver_not_installed_says_how(capsys, tmp_path):
    import qpsolvers

    if "scs" in qpsolvers.available_solvers:
        pytest.skip("scs is installed here")
    assert main(["run", "--solvers", "scs", "--out", str(tmp_path)]) == 2
    assert "pip install 'qpsolvers[scs]'" in capsys.readouterr().err


def test_check_scenario(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('schema_version = 1\nname = "b"\n')
    good = ROOT / "examples" / "dubins_three_obstacles.toml"
    assert main(["check-scenario", str(good)]) == 0
    assert main(["check-scenario", str(good), str(bad)]) == 2
    err = capsys.readouterr().err
    assert f"{bad}: system is missing" in err and f"{bad}: target is missing" in err


def test_run_a_scenario_file_end_to_end(tmp_path):
    scene = tmp_path / "scene.toml"
    scene.write_text(
        'schema_version = 1\nname = "tiny"\ntarget = [3.0, 0.0]\n'
        "initial_states = [[0.0, 0.5]]\nhorizon = 6.0\n"
        '[system]\nname = "single_integrator"\n'
        '[[obstacles]]\nshape = "circle"\ncenter = [1.5, 0.0]\nradius = 0.4\nsensing_radius = 0.7\n'
    )
    cmd = [
        sys.executable,
        "-m",
        "cdfbench",
        "run",
        "--scenario",
        str(scene),
        "--controllers",
        "grad_rho,clf_cbf_qp",
        "--solvers",
        "piqp",
        "--out",
        str(tmp_path / "o"),
        "--no-progress",
        "--jobs",
        "1",
    ]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    report = (tmp_path / "o" / "reports" / "grid.md").read_text()
    assert "| grad_rho | none | 1 |" in report and "| clf_cbf_qp | piqp | 1 |" in report
    again = subprocess.run(
        [
            sys.executable,
            "-m",
            "cdfbench",
            "report",
            str(tmp_path / "o" / "results" / "results.csv"),
            "--out",
            str(tmp_path / "r2"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert again.returncode == 0 and (tmp_path / "r2" / "README.md").exists()


def test_report_without_results(capsys, tmp_path):
    assert main(["report", str(tmp_path / "none.csv")]) == 2
    assert "no such results file" in capsys.readouterr().err


def test_study_starts_and_qpsolvers_only_are_checked(capsys, tmp_path):
    with pytest.raises(SystemExit):
        main(["run", "--study-starts", "0", "--out", str(tmp_path)])
    assert "expected a count >= 1 or 'all'" in capsys.readouterr().err
    code = main(["run", "--qpsolvers-only", "--solvers", "cdf_exact", "--out", str(tmp_path)])
    assert code == 2
    assert "--qpsolvers-only excludes" in capsys.readouterr().err


def test_qpsolvers_only_runs_no_fast_path(tmp_path):
    code = main(["run", "--quick", "--qpsolvers-only", "--suite", "dubins", "--no-basins",
                 "--controllers", "qp_cdf,clf_cbf_qp,nominal",
                 "--no-accuracy", "--no-progress", "--out", str(tmp_path)])  # fmt: skip
    assert code == 0

    frame = pd.read_csv(tmp_path / "results" / "results.csv")
    assert set(frame["solver"]) == {"piqp", "none"}
    assert (tmp_path / "reports" / "README.md").exists()


def test_compare_pairs_main_solvers_and_maps(tmp_path, capsys):

    def write(run, main_solver, last_status, map_status):
        rows = [
            {"run_id": f"{run}{i}{s}", "suite": "s", "scenario": "a", "seed": 0,
             "start_index": i, "controller": "qp_cdf", "solver": s, "settings": "default",
             "status": last_status if (i, s) == (2, main_solver) else "reached"}
            for i in range(3)
            for s in ([main_solver, "osqp"] if i == 0 else [main_solver])
        ]  # fmt: skip
        (tmp_path / run / "results").mkdir(parents=True)
        (tmp_path / run / "reports" / "basins").mkdir(parents=True)
        pd.DataFrame(rows).to_csv(tmp_path / run / "results" / "results.csv", index=False)
        basins = pd.DataFrame({"status": ["inside", "reached", map_status]})
        basins.to_csv(tmp_path / run / "reports" / "basins" / "m.csv", index=False)

    write("fast", "cdf_exact", "reached", "stalled")
    write("slow", "piqp", "timeout", "stalled")
    assert main(["compare", str(tmp_path / "fast"), str(tmp_path / "slow")]) == 1  # one differs
    out = capsys.readouterr().out
    assert "1 paired cells and map starts differ." in out
    assert "| same solver in both | 1 | 1 |" in out  # osqp on start 0
    assert "| main solvers (a's against b's) | 3 | 2 |" in out  # cdf_exact against piqp
    assert "start 2 qp_cdf cdf_exact / piqp: reached / timeout" in out
    assert "| m | 2 | 2 (100.0%) |" in out
    assert main(["compare", str(tmp_path / "fast"), str(tmp_path / "fast")]) == 0
    assert "0 paired cells and map starts differ." in capsys.readouterr().out
    assert main(["compare", str(tmp_path / "fast"), str(tmp_path / "none")]) == 2
    other = tmp_path / "other"
    (other / "results").mkdir(parents=True)
    frame = pd.read_csv(tmp_path / "fast" / "results" / "results.csv").assign(suite="t")
    frame.to_csv(other / "results" / "results.csv", index=False)  # another suite: no pair
    capsys.readouterr()
    assert main(["compare", str(tmp_path / "fast"), str(other)]) == 1
    captured = capsys.readouterr()
    assert "Paired 0 cells" in captured.out and "nothing paired" in captured.err
    assert "unpaired: 3 of a's (a start 0 qp_cdf, a start 1 qp_cdf, a start 2 qp_cdf)" in (
        captured.out
    )


def test_one_parameter_sweep_accounts_for_every_run(tmp_path):
    code = main(["sweep", "--param", "beta=0.001,0.01", "--fields", "1", "--starts", "2",
                 "--out", str(tmp_path), "--jobs", "1", "--no-progress"])  # fmt: skip
    assert code == 0
    summary = pd.read_csv(tmp_path / "sweep_qp_cdf.csv")
    rates = ["success_rate", "stall_rate", "collision_rate", "timeout_rate", "error_rate"]
    assert list(summary["beta"]) == [0.001, 0.01] and (summary["n"] == 2).all()
    assert np.allclose(summary[rates].sum(axis=1), 1.0)  # no run here diverged (no column)
    assert "| timeout | error |" in (tmp_path / "sweep_qp_cdf.md").read_text()
    assert (tmp_path / "sweep_qp_cdf.png").stat().st_size > 5_000


def test_basins_command_writes_maps(tmp_path):
    code = main(["basins", "--suite", "duffing", "--resolution", "5", "--controllers", "qp_cdf",
                 "--out", str(tmp_path), "--jobs", "1"])  # fmt: skip
    assert code == 0
    frame = pd.read_csv(tmp_path / "basins" / "duffing_qp_cdf.csv")
    assert len(frame) == 25 and set(frame["status"]) <= {"reached", "inside", "timeout"}
    assert "duffing" in (tmp_path / "basins.md").read_text()


def test_basins_of_one_suite_keep_the_other_maps(tmp_path, capsys):
    """Issue 30: ``basins --suite duffing`` replaced basins.md with Duffing's section alone,
    and the committed maps without a word; a map redone with fewer controllers left the
    dropped controllers' CSVs behind. Maps already held are refused, before any run and
    with every file as it was, unless --replace; the other scenes' maps stay."""
    from cdfbench.report.sections import body_of, read_sections

    (tmp_path / "basins").mkdir()
    (tmp_path / "basins.md").write_text("### other_scene\n\n| a table |\n\n### duffing\n\nold\n")
    (tmp_path / "basins" / "duffing_apf.csv").write_text("stale\n")
    (tmp_path / "basins" / "other_scene_apf.csv").write_text("kept\n")

    def files():  # but the output directory's lock (decision H14), empty
        return {p: p.read_bytes() for p in tmp_path.rglob("*")
                if p.is_file() and p.name != ".cdfbench.lock"}  # fmt: skip

    before = files()
    args = ["basins", "--suite", "duffing", "--resolution", "3", "--controllers", "qp_cdf",
            "--out", str(tmp_path), "--jobs", "1"]  # fmt: skip
    assert main(args) == 2
    assert "already holds maps of duffing (duffing_apf.csv)" in capsys.readouterr().err
    assert files() == before
    assert main([*args, "--replace"]) == 0
    text = body_of(tmp_path / "basins.md")
    assert "### other_scene\n\n| a table |\n" in text  # kept, before the new one
    assert text.index("### other_scene") < text.index("### duffing")
    assert text.count("### duffing") == 1 and "old" not in text and "| qp_cdf |" in text
    assert not (tmp_path / "basins" / "duffing_apf.csv").exists()
    assert (tmp_path / "basins" / "other_scene_apf.csv").read_text() == "kept\n"
    assert [s.title for s in read_sections(tmp_path)] == ["Basin maps"]


def test_default_basin_maps_show_the_studys_controllers():
    """Decision M6: the study's controllers where it runs them (MPC-CBF everywhere it
    applies, P2), the native car CBF-QP on the car (compiled and batched, in the study)."""
    from cdfbench.studies.benchmark import default_basin_controllers
    from cdfbench.studies.study import default_controllers

    single = default_basin_controllers("single_integrator")
    assert "mpc_cbf" in single and "cbf_qp_native" in default_basin_controllers("dubins")
    assert "mpc_cbf" in default_basin_controllers("double_integrator")
    assert set(default_controllers()) == set(single)


def test_version(capsys):
    from cdfbench import __version__

    with pytest.raises(SystemExit) as caught:
        main(["--version"])
    assert caught.value.code == 0 and capsys.readouterr().out.strip() == f"cdfbench {__version__}"


def test_list_controllers_prints_every_parameter_and_its_default(capsys):
    """One set of defaults, the one a suite and a scenario file both get, printed in full."""
    import inspect

    from cdfbench.controllers import CONTROLLERS, HeadingLaw

    assert main(["list", "controllers"]) == 0
    out = capsys.readouterr().out
    blocks = {}
    for line in out.splitlines():
        if not line.startswith("  "):
            blocks[line.split(" ")[0]] = current = []
        else:
            current.append(line.strip())
    for name, cls in [*CONTROLLERS.items(), ("heading", HeadingLaw)]:
        lines = blocks[name]
        for param, p in inspect.signature(cls.__init__).parameters.items():
            if p.default is p.empty or p.kind is p.VAR_KEYWORD:
                continue
            shown = [line for line in lines if line.split(" ")[0].rstrip(":") == param]
            assert len(shown) == 1, (name, param)
            if p.default is not None:
                assert shown[0] == f"{param} = {p.default!r}"
            else:
                assert "None" not in shown[0]  # a None default says what it becomes
    assert "eta: the scenario's handover_radius" in blocks["qp_cdf"]
    assert "goal_radius: the scenario's handover_radius" in blocks["grad_rho"]


def test_ctrl_c_stops_the_workers_at_once_and_the_rerun_resumes(tmp_path):
    """SIGINT to the command (not to its workers): exit 130 at once, the finished runs
    kept, and the same command runs only the rest."""
    import os
    import signal
    import subprocess
    import sys
    import time

    command = [sys.executable, "-m", "cdfbench", "run", "--suite", "random_obstacles",
               "--fields", "2", "--starts", "4", "--solvers", "piqp", "--controllers",
               "qp_cdf,clf_cbf_qp", "--jobs", "2", "--out", str(tmp_path), "--no-accuracy",
               "--no-progress"]  # fmt: skip
    csv = tmp_path / "results" / "results.csv"

    def foreground():  # as a shell starts a foreground command: SIGINT at its default
        signal.signal(signal.SIGINT, signal.SIG_DFL)  # a background CI job inherits SIG_IGN
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})

    proc = subprocess.Popen(command, stderr=subprocess.PIPE, text=True, preexec_fn=foreground)
    deadline = time.monotonic() + 120
    while not (csv.exists() and len(csv.read_text().splitlines()) >= 2):
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.05)
    sent = time.monotonic()
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=30)
    # measured 0.2 s; the grid's 48 runs take ~12 s more, so 5 s tells "at once" from "at
    # the end" on a loaded machine too
    assert time.monotonic() - sent < 5
    stderr = proc.stderr.read()
    assert proc.returncode == 130 and "interrupted; finished runs are kept" in stderr
    assert "Traceback" not in stderr
    kept = len(csv.read_text().splitlines()) - 1
    assert 1 <= kept < 48
    again = subprocess.run(command, capture_output=True, text=True, env=os.environ)
    assert again.returncode == 0, again.stderr
    assert f"reused {kept} of 48 runs" in again.stderr
    assert len(csv.read_text().splitlines()) - 1 == 48


PLUGIN = """
import numpy as np
from cdfbench import register_controller
from cdfbench.controllers.base import Controller, QPStatus, StepInfo


class Hold(Controller):
    name = "hold"

    def reset(self, scenario):
        self.n_u = scenario.design_system.n_u

    def control(self, t, x):
        return np.zeros(self.n_u), StepInfo(QPStatus.NO_QP, mode="closed_form")


register_controller("hold", Hold)
"""


def _cli(args, tmp_path, **env):
    import os
    import subprocess
    import sys

    return subprocess.run(
        [sys.executable, "-m", "cdfbench", *args],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env={**os.environ, "PYTHONPATH": str(tmp_path), **env},
    )


def test_a_plugin_module_adds_controllers_the_cli_runs(tmp_path):
    (tmp_path / "myctl.py").write_text(PLUGIN)
    listed = _cli(["--plugin", "myctl", "list"], tmp_path)
    assert listed.returncode == 0 and "hold" in listed.stdout
    ran = _cli(["run", "--plugin", "myctl", "--controllers", "hold", "--suite", "dubins",
                "--out", "o", "--no-progress", "--no-accuracy"], tmp_path)  # fmt: skip
    assert ran.returncode == 0, ran.stderr
    assert "stalled" in (tmp_path / "o" / "results" / "results.csv").read_text()
    missing = _cli(["--plugin", "nosuch", "list"], tmp_path)
    assert missing.returncode == 2 and missing.stderr.count("\n") == 1
    assert "cannot import plugin 'nosuch': ModuleNotFoundError" in missing.stderr


BOOM = (
    PLUGIN.replace('name = "hold"', 'name = "boom"')
    .replace(
        '        return np.zeros(self.n_u), StepInfo(QPStatus.NO_QP, mode="closed_form")',
        '        raise ValueError("boom")',
    )
    .replace('register_controller("hold", Hold)', 'register_controller("boom", Hold)')
)


@pytest.mark.parametrize(
    "command",
    [
        ["scene-classes", "--classes", "corridor", "--no-sweeps", "--fields", "1",
         "--starts", "2"],
        ["robustness", "--param", "dt=0.01", "--fields", "1", "--starts", "2"],
    ],
    ids=["scene-classes", "robustness"],
)  # fmt: skip
def test_a_study_command_whose_runs_fail_exits_1_and_says_how_many(tmp_path, command):
    """Issue 30: robustness, scene-classes and scaling exited 0 with every run an error."""
    (tmp_path / "boom.py").write_text(BOOM)
    assert "raise ValueError" in BOOM
    args = ["--plugin", "boom", command[0], "--controllers", "boom", *command[1:], "--defaults",
            "--jobs", "1", "--out", "o", "--no-progress"]  # fmt: skip
    ran = _cli(args, tmp_path)
    assert ran.returncode == 1, ran.stderr
    assert f"2 of 2 {command[0]} runs ended in error" in ran.stderr
    assert "Traceback" not in ran.stderr
    accepted = _cli([*args, "--allow-errors"], tmp_path)
    assert accepted.returncode == 0, accepted.stderr


def test_a_plugin_reaches_the_dask_workers_the_grid_starts(tmp_path):
    """Issue 30: `--plugin` did not reach the workers of the LocalCluster `run --executor
    dask` starts (spawned processes, which import nothing of the parent's)."""
    pytest.importorskip("dask.distributed")
    (tmp_path / "myctl.py").write_text(PLUGIN)
    ran = _cli(["--plugin", "myctl", "run", "--controllers", "hold", "--suite", "dubins",
                "--executor", "dask", "--jobs", "2", "--out", "o", "--no-progress",
                "--no-accuracy"], tmp_path)  # fmt: skip
    assert ran.returncode == 0, ran.stderr
    rows = pd.read_csv(tmp_path / "o" / "results" / "results.csv")
    assert set(rows["controller"]) == {"hold"} and set(rows["status"]) == {"stalled"}


def test_an_installed_package_ships_controllers_by_entry_point(tmp_path):
    """A package's ``[project.entry-points."cdfbench.controllers"]`` table: the CLI sees
    its controllers without --plugin (here a dist-info on the path stands for the install)."""
    (tmp_path / "myctl.py").write_text(PLUGIN.replace('register_controller("hold", Hold)', ""))
    info = tmp_path / "myctl-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: myctl\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[cdfbench.controllers]\nhold = myctl:Hold\n")
    listed = _cli(["list"], tmp_path)
    assert listed.returncode == 0 and "hold" in listed.stdout, listed.stderr
    (info / "entry_points.txt").write_text("[cdfbench.controllers]\nhold = myctl:Nope\n")
    broken = _cli(["list"], tmp_path)
    assert broken.returncode == 2 and "entry point 'hold = myctl:Nope'" in broken.stderr


def test_reproduce_compares_a_fresh_run_with_the_reference(tmp_path, monkeypatch):
    """reproduce on a quick grid without the study (what it compares is the grid and the
    basin maps; the quick pipeline is run end to end by other tests, and three of them here
    took 460 s on a slow 2-core machine)."""
    from functools import partial

    from cdfbench.studies import benchmark

    grid_only = partial(benchmark.run_benchmark, study=False, accuracy=False)
    monkeypatch.setattr(benchmark, "run_benchmark", grid_only)
    reference = tmp_path / "ref"
    assert main(["run", "--quick", "--out", str(reference), "--no-progress", "--no-study",
                 "--no-accuracy"]) == 0  # fmt: skip
    assert main(["reproduce", "--quick", "--against", str(reference),
                 "--out", str(tmp_path / "a"), "--no-progress"]) == 0  # fmt: skip
    csv = reference / "results" / "results.csv"
    text = csv.read_text().splitlines()
    text[1] = text[1].replace(",reached,", ",stalled,", 1)
    csv.write_text("\n".join(text) + "\n")
    assert main(["reproduce", "--quick", "--against", str(reference),
                 "--out", str(tmp_path / "b"), "--no-progress"]) == 1  # fmt: skip
    assert main(["reproduce", "--quick", "--against", str(reference),
                 "--out", str(tmp_path / "b")]) == 2  # not empty  # fmt: skip


def test_quick_without_out_writes_beside_not_over_the_committed_results(monkeypatch, capsys):
    import cdfbench.studies.benchmark as benchmark

    class Ran(Exception):
        pass

    def fake(out, **options):
        raise Ran(out, options["quick"])

    monkeypatch.setattr(benchmark, "run_benchmark", fake)
    with pytest.raises(Ran) as ran:
        main(["run", "--quick", "--no-progress"])
    assert ran.value.args == ("quick", True)
    assert "--quick writes to quick/" in capsys.readouterr().err
    with pytest.raises(Ran) as ran:
        main(["run", "--quick", "--no-progress", "--out", "elsewhere"])
    assert Path(ran.value.args[0]) == Path("elsewhere")


def test_the_default_run_exits_1_when_a_study_run_ended_in_error(monkeypatch, tmp_path, capsys):
    """Issue 30 item 4: `run` counted the grid's error rows only; a study run in error was
    reported and the run exited 0."""
    import cdfbench.bench.results as results
    import cdfbench.studies.benchmark as benchmark

    study = tmp_path / "runs.csv"
    pd.DataFrame({"status": ["reached", "error", "collision"],
                  "error_type": ["", "WorkerDied", ""],
                  "error_msg": ["", "signal 9", ""]}).to_csv(study, index=False)  # fmt: skip
    written = benchmark.BenchmarkOutput(tmp_path / "results.csv", tmp_path / "README.md", [study])
    monkeypatch.setattr(benchmark, "run_benchmark", lambda out, **options: written)
    monkeypatch.setattr(results, "read_results", lambda path: pd.DataFrame({"status": ["reached"]}))
    argv = ["run", "--no-progress", "--out", str(tmp_path / "o")]
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert "1 of 3 study runs ended in error (the first: WorkerDied: signal 9)" in err
    assert main([*argv, "--allow-errors"]) == 0


def test_basins_whose_runs_end_in_error_exit_1_and_say_how_many(tmp_path, capsys):
    """Issue 30 item 4: `basins` exited 0 whatever its runs did; a map whose starts end in
    error (here a controller returning NaN: an error row since H18) exits 1 with the count,
    0 with --allow-errors."""
    from cdfbench import register_controller
    from cdfbench.controllers.base import Controller, QPStatus, StepInfo

    class NotANumber(Controller):
        name = "not_a_number"

        def reset(self, scenario):
            pass

        def control(self, t, x):
            return np.full(2, np.nan), StepInfo(QPStatus.NO_QP, mode="closed_form")

    register_controller("not_a_number", NotANumber)
    argv = ["basins", "--suite", "duffing", "--resolution", "2", "--controllers",
            "not_a_number", "--out", str(tmp_path), "--jobs", "1"]  # fmt: skip
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert "of 4 map starts ended in error" in err and "--allow-errors" in err
    assert main([*argv, "--replace", "--allow-errors"]) == 0


def test_a_reader_that_goes_away_ends_the_command_without_a_traceback():
    """`python -m cdfbench list controllers | head -1` printed a BrokenPipeError traceback
    (the reader closed the pipe first) and another at exit."""
    for argv in (["list", "controllers"], ["--help"]):  # --help: argparse's own exit
        process = subprocess.Popen([sys.executable, "-m", "cdfbench", *argv],
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE)  # fmt: skip
        process.stdout.close()  # before the command has written anything
        stderr = process.stderr.read().decode()
        # argparse swallows the failed write of --help itself: 0 there, else SIGPIPE's 141
        assert process.wait(timeout=120) in ((0, 141) if argv == ["--help"] else (141,)), argv
        assert "Traceback" not in stderr and "BrokenPipe" not in stderr, stderr
