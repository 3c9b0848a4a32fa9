"""Injected faults end a run with a recorded status; the rest of the grid goes on."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import qpsolvers

from cdfbench import Scenario, SingleIntegrator, Sphere, UserSystem, make_controller, rollout
from cdfbench.bench.grid import build_grid, run_grid
from cdfbench.controllers.base import QPStatus
from cdfbench.report.markdown import write_report


def plane(system=None, **kwargs):
    return Scenario(
        name=kwargs.pop("name", "plane"),
        system=system or SingleIntegrator(2),
        target=(4.0, 0.0),
        initial_states=((0.0, 0.3),),
        obstacles=(Sphere((2.0, 0.0), 0.5, 0.8),),
        horizon=3.0,
        controllers={"qp_cdf": {"nominal": "lqr", "eta": 0.05}},
        **kwargs,
    )


def explode(*args, **kwargs):
    raise RuntimeError("solver exploded")


class FakeSolution:
    def __init__(self, x, found=True):
        self.x, self.found = x, found


@pytest.mark.parametrize(
    "fault, message",
    [
        (
            lambda *a, **k: (_ for _ in ()).throw(RuntimeError("solver exploded")),
            "raised RuntimeError",
        ),
        (lambda *a, **k: FakeSolution(None, found=False), "found no solution"),
        (lambda *a, **k: FakeSolution(np.full(a[0].P.shape[0], np.nan)), "non-finite"),
    ],
    ids=["raises", "nothing", "nan"],
)
def test_solver_faults_are_recorded(monkeypatch, fault, message):
    monkeypatch.setattr(qpsolvers, "solve_problem", fault)
    scenario = plane()
    traj = rollout(
        scenario, make_controller("qp_cdf", scenario, solver="piqp"), scenario.initial_states[0]
    )
    assert traj.status in ("stalled", "timeout")  # u = 0: the integrator stops, safely
    assert all(i.qp_status is QPStatus.SOLVER_ERROR and i.fallback_used for i in traj.infos)
    assert message in traj.infos[0].message
    assert np.all(traj.u == 0.0)


def test_non_finite_state_is_diverged():
    system = UserSystem(
        lambda x: np.array([np.nan if x[0] > 1.0 else 1.0, 0.0]),
        lambda x: np.zeros((2, 2)),
        n_x=2,
        n_u=2,
    )
    scenario = plane(system)
    from cdfbench.controllers.base import Controller, StepInfo

    class Zero(Controller):
        name = "zero"

        def reset(self, scenario):
            pass

        def control(self, t, x):
            return np.zeros(2), StepInfo(QPStatus.NO_QP, mode="closed_form")

    traj = rollout(scenario, Zero(), scenario.initial_states[0])
    assert traj.status == "diverged"


def test_a_raising_user_system_is_an_error_row_and_the_grid_goes_on(tmp_path):
    def f(x):
        if x[0] > 0.5:
            raise ValueError("model out of range")
        return np.zeros(2)

    broken = plane(UserSystem(f, lambda x: np.eye(2), n_x=2, n_u=2), name="broken")
    good = plane(name="good")
    cells = build_grid(
        suites=[], scenarios=[broken, good], controllers=["grad_rho", "qp_cdf"], solvers=["piqp"]
    )
    frame = pd.read_csv(run_grid(cells, tmp_path / "r", progress=False))
    bad = frame[frame["scenario"] == "broken"]
    assert set(bad["status"]) == {"error"} or "not_applicable" in set(bad["status"])
    errors = bad[bad["status"] == "error"]
    assert len(errors) >= 1 and (errors["error_type"] == "ValueError").all()
    assert errors["error_msg"].str.contains("model out of range").all()
    assert set(frame[frame["scenario"] == "good"]["status"]) <= {"reached", "stalled", "timeout"}
    write_report(tmp_path / "r" / "results.csv", tmp_path / "rep")
    report = (tmp_path / "rep" / "grid.md").read_text()
    assert "Runs that ended in error" in report and "model out of range" in report


def _crashing_drift(x):
    """A model that kills the process running it beyond x1 = 0.5 (a native crash, as a
    segfault in a compiled extension would)."""
    if x[0] > 0.5:
        os.kill(os.getpid(), signal.SIGKILL)
    return np.zeros(2)


def _identity(x):
    return np.eye(2)


def test_a_run_that_kills_its_worker_is_an_error_row_and_the_grid_goes_on(tmp_path):
    """Issue 30: a native crash in one run broke the process pool, aborted the grid with 0
    rows and did so again on every resume. Now the runs in flight run again alone; the one
    that kills its worker alone is an error row, every other run is written."""
    crashing = plane(UserSystem(_crashing_drift, _identity, n_x=2, n_u=2), name="crashing")
    good = plane(name="good")
    cells = build_grid(suites=[], scenarios=[crashing, good], controllers=["grad_rho", "qp_cdf"],
                       solvers=["piqp"])  # fmt: skip
    frame = pd.read_csv(run_grid(cells, tmp_path / "r", progress=False, jobs=2))
    assert sorted(frame["run_id"]) == sorted(c.run_id for c in cells)
    died = frame[frame["error_type"] == "WorkerDied"]
    assert len(died) >= 1 and set(died["scenario"]) == {"crashing"}
    assert died["error_msg"].str.contains("killed by SIGKILL").all()
    assert set(frame[frame["scenario"] == "good"]["status"]) <= {"reached", "stalled", "timeout"}


def test_a_run_that_kills_its_dask_workers_is_an_error_row_and_the_grid_goes_on(tmp_path):
    """The same on Dask: the scheduler runs the cell again on a restarted worker until its
    allowed failures are spent, then its future raises KilledWorker, which aborted the
    grid. A cell queued on the same worker dies with it as often; each runs again alone,
    and only the one that crashes alone is an error row."""
    pytest.importorskip("distributed")
    crashing = plane(UserSystem(_crashing_drift, _identity, n_x=2, n_u=2), name="crashing")
    good = plane(name="good")
    cells = build_grid(suites=[], scenarios=[crashing, good], controllers=["qp_cdf"],
                       solvers=["piqp"])  # fmt: skip
    results = run_grid(cells, tmp_path / "r", progress=False, jobs=1, executor="dask")
    frame = pd.read_csv(results)
    assert sorted(frame["run_id"]) == sorted(c.run_id for c in cells)
    died = frame[frame["error_type"] == "WorkerDied"]
    assert list(died["scenario"]) == ["crashing"]
    assert died["error_msg"].str.contains("killed by SIGKILL").all()
    assert set(frame[frame["scenario"] == "good"]["status"]) <= {"reached", "stalled", "timeout"}


def test_a_second_writer_into_one_out_is_refused_and_a_dead_holder_frees_it(tmp_path, capsys):
    """Issue 30: two commands writing one --out interleaved their rows. The second is now
    refused with one message and changes nothing; a holder killed by SIGKILL leaves no lock."""
    import subprocess
    import sys

    from cdfbench.__main__ import main
    from cdfbench.bench.lock import output_lock

    argv = ["basins", "--suite", "duffing", "--resolution", "2", "--controllers", "nominal",
            "--out", str(tmp_path), "--jobs", "1"]  # fmt: skip
    with output_lock(tmp_path):
        assert main(argv) == 2
        assert "is writing into" in capsys.readouterr().err
        assert [p.name for p in tmp_path.iterdir()] == [".cdfbench.lock"]
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time\nfrom cdfbench.bench.lock import output_lock\n"
         f"with output_lock({str(tmp_path)!r}):\n    print('held', flush=True)\n"
         "    time.sleep(60)"],
        stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    assert holder.stdout.readline().strip() == "held"
    assert main(argv) == 2
    holder.send_signal(signal.SIGKILL)
    holder.wait()
    assert main(argv) == 0  # the kernel dropped the dead holder's lock
    assert (tmp_path / "basins" / "duffing_nominal.csv").exists()


def test_nested_writers_exclude_each_other_and_siblings_do_not(tmp_path, monkeypatch):
    """``run`` writes ``.``, ``basins`` ``reports/``: one holds the other off; two
    commands writing ``o1/`` and ``o2/`` run side by side."""
    from cdfbench.bench.lock import output_lock
    from cdfbench.exceptions import CdfbenchError

    monkeypatch.chdir(tmp_path)
    with output_lock("reports"):
        with pytest.raises(CdfbenchError, match="is writing into"):
            with output_lock("."):
                pass
    with output_lock("."):
        with pytest.raises(CdfbenchError, match="is writing into"):
            with output_lock("reports/sweep"):
                pass
    with output_lock("o1"), output_lock("o2"), output_lock("o3/deeper"):
        pass  # siblings: no conflict


def test_a_command_that_fails_leaves_no_output_directory(tmp_path):
    from cdfbench.__main__ import main

    out = tmp_path / "new"
    assert main(["study", "--systems", "bogus", "--out", str(out)]) == 2
    assert not out.exists()


def test_a_refused_command_leaves_no_directory_and_frames_locks_its_results(tmp_path, monkeypatch):
    from cdfbench.__main__ import _output_directories, make_parser
    from cdfbench.bench.lock import output_lock
    from cdfbench.exceptions import CdfbenchError

    monkeypatch.chdir(tmp_path)
    with output_lock("."):
        with pytest.raises(CdfbenchError, match="is writing into"):
            with output_lock("new/deeper"):
                pass
    assert not (tmp_path / "new").exists()  # created for the attempt, removed with it
    args = make_parser().parse_args(["frames", "--results", "o1/results", "--out", "o1/rep"])
    assert _output_directories(args) == ["o1/rep", "o1/results"]
    (tmp_path / "o2" / "results").mkdir(parents=True)
    (tmp_path / "o2" / "results" / "results.csv").write_text("x\n")
    args = make_parser().parse_args(["report", "o2/results"])
    assert _output_directories(args) == ["o2/reports"]  # where cmd_report writes


def _gone(pid: int) -> bool:
    """No such process, or a zombie nobody reaps (a container's init may not)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] == "Z"
    except FileNotFoundError:
        return True


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads /proc")
def test_a_worker_ends_when_its_parent_is_killed():
    """Issue 30: after a SIGKILL of the command its --jobs workers stayed alive for an hour
    (100-190 MB each); a worker watching its parent (executors.watch_parent) ends."""
    import subprocess
    import sys
    import time

    child = ("from cdfbench.bench.executors import watch_parent\nimport time\n"
             "watch_parent(0.1)\nprint('watching', flush=True)\ntime.sleep(60)")  # fmt: skip
    middle = subprocess.Popen(
        [sys.executable, "-c", "import subprocess, sys, time\n"
         f"c = subprocess.Popen([sys.executable, '-c', {child!r}])\n"
         "print(c.pid, flush=True)\ntime.sleep(60)"],
        stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    pid = int(middle.stdout.readline())
    time.sleep(1.5)  # the child is watching
    assert not _gone(pid)
    middle.send_signal(signal.SIGKILL)
    middle.wait()
    deadline = time.monotonic() + 10
    while not _gone(pid) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert _gone(pid)


def test_sigterm_is_ctrl_c(tmp_path):
    """SIGTERM printed nothing (exit -15); now the same line as Ctrl-C and exit 130."""
    import subprocess
    import sys

    command = subprocess.Popen(
        [sys.executable, "-m", "cdfbench", "basins", "--suite", "duffing", "--resolution", "60",
         "--controllers", "qp_cdf", "--jobs", "1", "--out", str(tmp_path)],
        stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    assert "basin maps of duffing" in command.stderr.readline()  # running: the handler is set
    command.send_signal(signal.SIGTERM)
    err = command.stderr.read()
    assert command.wait(timeout=60) == 130
    assert "interrupted" in err and "Traceback" not in err
