"""The study's pieces on every executor (issue 32): local processes, a local Dask cluster
and an existing scheduler give the serial runs; a worker killed, a piece that raises and a
scheduler that goes away lose nothing and double nothing, and the same command resumes."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time

import pandas as pd
import pytest

from cdfbench.__main__ import main
from cdfbench.studies import piece_runner, pieces
from cdfbench.studies.piece_runner import Workers, close_pools
from cdfbench.studies.study import StudySize, run_study

distributed = pytest.importorskip("distributed")

SIZE = StudySize(fields=3, starts=3, train_fields=2, train_starts=2, budget=3)
CONTROLLERS = ("qp_cdf", "apf", "nominal")
SCOPE = dict(systems=("single_integrator",), controllers=CONTROLLERS, size=SIZE,
             progress=False, log=lambda m: None)  # fmt: skip
ARGS = ["study", "--systems", "single_integrator", "--controllers", ",".join(CONTROLLERS),
        "--fields", "3", "--starts", "3", "--train-fields", "2", "--train-starts", "2",
        "--budget", "3", "--no-progress"]  # fmt: skip


def runs(out) -> pd.DataFrame:
    """The study's runs, but for the step time (a timing: the one column that may move)."""
    return pd.read_csv(out / "results" / "study" / "runs.csv").drop(columns=["step_time_us"])


def tuning(out) -> pd.DataFrame:
    return pd.read_csv(out / "results" / "study" / "tuning.csv")


def stored(out) -> dict:
    """The store's pieces and when each was written."""
    parts = (out / "results" / "study" / "parts").glob("*.csv")
    return {p.name: p.stat().st_mtime_ns for p in parts}


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    out = tmp_path_factory.mktemp("serial")
    run_study(out, jobs=1, **SCOPE)
    return out


@pytest.fixture(autouse=True)
def _no_pool_left():
    yield
    close_pools()


class WhenStored(threading.Thread):
    """Calls ``then()`` once ``count`` pieces are in ``out``'s store; ``seen``: how many
    there were by then."""

    def __init__(self, out, count: int, then, timeout: float = 120.0):
        super().__init__(daemon=True)
        self.out, self.count, self.then, self.timeout, self.seen = out, count, then, timeout, None
        self.start()

    def run(self):
        deadline = time.monotonic() + self.timeout
        while len(stored(self.out)) < self.count and time.monotonic() < deadline:
            time.sleep(0.01)
        self.seen = len(stored(self.out))
        self.then()


def assert_same_study(serial, out) -> None:
    pd.testing.assert_frame_equal(runs(serial), runs(out), check_exact=True)
    pd.testing.assert_frame_equal(tuning(serial), tuning(out), check_exact=True)


def test_a_local_dask_cluster_gives_the_serial_runs(serial, tmp_path):
    """`study --executor dask --jobs 2`, and the API's Workers on a second cluster."""
    assert main([*ARGS, "--executor", "dask", "--jobs", "2", "--out", str(tmp_path / "cli")]) == 0
    assert_same_study(serial, tmp_path / "cli")
    run_study(tmp_path / "api", jobs=Workers(2, "dask"), **SCOPE)
    close_pools()  # the command's end: its cluster closes
    assert_same_study(serial, tmp_path / "api")


def test_an_existing_scheduler_with_a_worker_killed_mid_study_gives_the_serial_runs(
    serial, tmp_path
):
    """`study --scheduler ADDRESS`: a worker killed once pieces are stored has its pieces
    run again elsewhere; nothing is lost or written twice."""
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:  # fmt: skip
        with distributed.Client(cluster) as client:  # closed before the study's own opens
            pids = list(client.run(os.getpid).values())
        killer = WhenStored(tmp_path, 2, lambda: os.kill(pids[0], signal.SIGKILL))
        assert main([*ARGS, "--scheduler", cluster.scheduler_address,
                     "--out", str(tmp_path)]) == 0  # fmt: skip
        killer.join(timeout=5)
    with pytest.raises(ProcessLookupError):
        os.kill(pids[0], 0)  # the worker is really gone
    assert killer.seen < len(stored(tmp_path))  # the study went on after the kill
    key = ["system", "controller", "setting", "scene", "start"]
    assert not runs(tmp_path).duplicated(key).any()  # nothing written twice
    assert_same_study(serial, tmp_path)


def test_a_killed_local_worker_stops_the_study_and_the_same_command_resumes(
    serial, tmp_path, capfd
):
    def kill_a_worker():  # one of the command's pool's, not another test's process
        (pool,) = piece_runner._POOLS.values()
        os.kill(next(iter(pool._processes)), signal.SIGKILL)

    killer = WhenStored(tmp_path, 1, kill_a_worker)
    assert main([*ARGS, "--jobs", "2", "--out", str(tmp_path)]) == 2
    killer.join(timeout=5)
    assert "a worker process died" in capfd.readouterr().err
    before = stored(tmp_path)
    assert before and not (tmp_path / "results" / "study" / "runs.csv").exists()
    assert main([*ARGS, "--jobs", "2", "--out", str(tmp_path)]) == 0
    after = stored(tmp_path)
    assert {name: after[name] for name in before} == before  # kept, not run again
    assert_same_study(serial, tmp_path)


def test_a_piece_that_raises_stops_the_study_with_one_message_and_it_resumes(
    serial, tmp_path, capfd, monkeypatch
):
    calls = []
    run_scene = pieces.run_scene

    def third_fails(scene, name, params, **options):
        calls.append(name)
        if len(calls) == 3:
            raise RuntimeError("a fault in the third scene")
        return run_scene(scene, name, params, **options)

    monkeypatch.setattr(pieces, "run_scene", third_fails)
    assert main([*ARGS, "--jobs", "1", "--out", str(tmp_path)]) == 2
    err = capfd.readouterr().err
    assert err.count("cdfbench: error") == 1 and "error: a piece failed (qp_cdf {" in err
    assert "RuntimeError: a fault in the third scene" in err and "resumes" in err
    assert "Traceback" not in err
    before = stored(tmp_path)
    monkeypatch.setattr(pieces, "run_scene", run_scene)
    assert main([*ARGS, "--jobs", "1", "--out", str(tmp_path)]) == 0
    after = stored(tmp_path)
    assert before and {name: after[name] for name in before} == before
    assert_same_study(serial, tmp_path)


@pytest.mark.parametrize("lost", ["scheduler", "workers"])
def test_a_scheduler_or_every_worker_gone_stops_the_study_with_one_message(
    serial, tmp_path, capfd, monkeypatch, lost
):
    """A scheduler killed mid-study, or its one worker (a batch job's walltime): one
    message, no traceback, and the study resumed elsewhere loses and doubles nothing."""
    monkeypatch.setattr(piece_runner, "NO_WORKERS_TIMEOUT", 2.0)
    address_file = tmp_path / "scheduler.json"
    quiet = dict(stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    scheduler = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler",
                                  "--scheduler-file", str(address_file), "--port", "0",
                                  "--no-dashboard"], **quiet)  # fmt: skip
    worker = None
    try:
        deadline = time.monotonic() + 60
        while not address_file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        time.sleep(0.2)  # the file written whole
        address = json.loads(address_file.read_text())["address"]
        worker = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address,
                                   "--nworkers", "1", "--nthreads", "1", "--no-dashboard"],
                                  start_new_session=True, **quiet)  # fmt: skip

        def kill():
            if lost == "scheduler":
                scheduler.kill()
            else:  # the nanny and the worker process it started
                os.killpg(worker.pid, signal.SIGKILL)

        killer = WhenStored(tmp_path, 1, kill)
        code = main([*ARGS, "--scheduler", address, "--out", str(tmp_path)])
        killer.join(timeout=5)
    finally:
        scheduler.kill()
        if worker is not None and worker.poll() is None:
            os.killpg(worker.pid, signal.SIGKILL)
        for process in (scheduler, worker):
            if process is not None:
                process.wait()
    assert code == 2
    err = capfd.readouterr().err
    said = f"lost the Dask scheduler {address}" if lost == "scheduler" else "no Dask worker for 2 s"
    assert said in err and err.count("cdfbench: error") == 1
    assert "Traceback" not in err  # the client's reconnection attempts are not printed
    before = stored(tmp_path)
    assert before
    assert main([*ARGS, "--jobs", "1", "--out", str(tmp_path)]) == 0  # resumed elsewhere
    after = stored(tmp_path)
    assert {name: after[name] for name in before} == before
    assert_same_study(serial, tmp_path)


def test_a_worker_with_other_sources_refuses_the_piece(tmp_path):
    """A cluster node with another checkout would store its runs under the command's keys."""
    from cdfbench.exceptions import CdfbenchError
    from cdfbench.jit_cache import code_fingerprint
    from cdfbench.studies.piece_runner import Piece
    from cdfbench.studies.pieces import stored_piece
    from cdfbench.studies.study import study_scenes

    piece = Piece(study_scenes("single_integrator", 100, 1, 1), "nominal", {})
    with pytest.raises(CdfbenchError, match="other code than the command"):
        stored_piece(tmp_path, True, piece, code="0" * 16)
    assert not list(tmp_path.glob("*.csv"))  # nothing run, nothing stored
    assert len(stored_piece(tmp_path, True, piece, code=code_fingerprint())) == 1


def test_every_error_of_ours_comes_back_whole_from_a_worker():
    """An exception a worker cannot send back breaks a process pool: bad input would be
    reported as a dead worker."""
    import pickle

    from cdfbench import exceptions

    samples = {exceptions.UnknownName: ("controller", "qp_cfd", ["qp_cdf"]),
               exceptions.InfeasibleQP: (None, 1.0, [0.5, 2.0])}  # fmt: skip
    for cls in vars(exceptions).values():
        if isinstance(cls, type) and issubclass(cls, exceptions.CdfbenchError):
            error = cls(*samples.get(cls, ("a message",)))
            again = pickle.loads(pickle.dumps(error))
            assert type(again) is cls and str(again) == str(error)


def fails_on_two(task):
    """A task for the pool that raises on one input (module level: workers import it)."""
    if task == 2:
        raise ValueError("two is not allowed")
    return task


def test_a_task_that_raises_on_a_worker_names_where():
    from cdfbench.exceptions import CdfbenchError
    from cdfbench.studies.piece_runner import run_pieces

    with pytest.raises(CdfbenchError, match="ValueError: two is not allowed at ") as raised:
        run_pieces([1, 2, 3], fails_on_two, jobs=2)
    assert "test_study_executors.py:" in str(raised.value)  # the worker's frame, not ours


def test_an_unreachable_scheduler_is_one_message(tmp_path, capfd, monkeypatch):
    from cdfbench.bench import executors

    monkeypatch.setattr(executors, "DASK_CONNECT_TIMEOUT", 1.0)
    assert main([*ARGS, "--scheduler", "tcp://127.0.0.1:9", "--out", str(tmp_path)]) == 2
    err = capfd.readouterr().err
    assert err.count("cdfbench: error: cannot reach the Dask scheduler") == 1
    assert "Traceback" not in err


def test_a_pair_that_asks_for_nothing_finishes_on_a_pool():
    """An empty request gets its empty answer at once, as in the serial path."""
    from cdfbench.studies.piece_runner import drive, run_pieces

    def asks_nothing_then_one():
        first = yield []
        second = yield [5]
        return first, second

    assert drive([asks_nothing_then_one()], fails_on_two, jobs=2) == [([], [5])]
    assert run_pieces([], fails_on_two, jobs=2) == []


@pytest.mark.parametrize(
    "damage",
    ["half_rows", "unknown_status", "other_start", "no_column", "empty", "garbage"],
)
def test_a_damaged_stored_piece_is_run_again_not_used(tmp_path, capfd, damage):
    """A piece cut to half its rows, an edited status or start, a lost column, an empty or
    garbage file: said on stderr with the file's name, run again, and the study gets the
    runs it would have got (issue 30: a cut piece changed the findings, exit 0)."""
    from cdfbench.studies.pieces import PartStore, run_piece
    from cdfbench.studies.study import study_scenes

    scenes = study_scenes("single_integrator", 100, 2, 3)
    store = PartStore(tmp_path)
    whole = run_piece(scenes, "nominal", {}, store)
    (path,) = tmp_path.glob("*.csv")
    frame = pd.read_csv(path)
    text = {
        "half_rows": lambda: frame.iloc[: len(frame) // 2].to_csv(index=False),
        "unknown_status": lambda: frame.assign(status="banana").to_csv(index=False),
        "other_start": lambda: frame.assign(start=frame["start"] + 1).to_csv(index=False),
        "no_column": lambda: frame.drop(columns="min_clearance").to_csv(index=False),
        "empty": lambda: "",
        "garbage": lambda: '\x00\x01"unterminated\n,,\n',
    }[damage]()
    path.write_text(text)
    capfd.readouterr()
    again = run_piece(scenes, "nominal", {}, store)
    err = capfd.readouterr().err
    assert f"the stored piece {path} is damaged" in err and "running it again" in err
    timing = ["step_time_us"]
    pd.testing.assert_frame_equal(again.drop(columns=timing), whole.drop(columns=timing))
    assert len(pd.read_csv(path)) == len(whole)  # replaced whole
    capfd.readouterr()
    run_piece(scenes, "nominal", {}, store)
    assert "damaged" not in capfd.readouterr().err
