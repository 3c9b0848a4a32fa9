"""The Dask executor on a real LocalCluster: a worker killed mid-grid loses nothing."""

from __future__ import annotations

import os
import signal
import threading

import pandas as pd
import pytest

from cdfbench.bench.grid import build_grid, run_grid
from cdfbench.bench.results import REPRODUCIBLE_COLUMNS

distributed = pytest.importorskip("distributed")

GRID = {
    "random_obstacles": {
        "n_fields": 2,
        "n_starts": 2,
        "systems": ("single_integrator",),
        "horizon": 15.0,
    }
}


def grid():
    return build_grid(
        suites=["random_obstacles"],
        controllers=["qp_cdf", "clf_cbf_qp", "grad_rho"],
        solvers=["piqp"],
        suite_options=GRID,
    )


def test_dask_with_a_killed_worker_equals_serial(tmp_path):
    from dask.distributed import Client, LocalCluster

    cells = grid()
    serial = pd.read_csv(run_grid(cells, tmp_path / "serial", executor="serial", progress=False))
    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        # the workers' pids, from a client closed before run_grid opens its own: with two
        # live clients in one process, run_grid's future.result() once raised "bound to a
        # different event loop" (once in a full suite run; not reproduced in 3 runs alone)
        with Client(cluster) as client:
            pids = list(client.run(os.getpid).values())
        assert len(pids) == 2

        def kill_one_worker():  # once runs are in flight, kill a worker process outright
            while (
                not (tmp_path / "dask" / "results.csv").exists()
                or len((tmp_path / "dask" / "results.csv").read_text().splitlines()) < 3
            ):
                threading.Event().wait(0.05)
            os.kill(pids[0], signal.SIGKILL)

        killer = threading.Thread(target=kill_one_worker, daemon=True)
        killer.start()
        path = run_grid(
            cells,
            tmp_path / "dask",
            executor="dask",
            scheduler=cluster.scheduler_address,
            progress=False,
        )
        killer.join(timeout=60)
        assert not killer.is_alive()
        with pytest.raises(ProcessLookupError):
            os.kill(pids[0], 0)  # the worker is really gone
    distributed_rows = pd.read_csv(path)
    assert distributed_rows["run_id"].is_unique and len(distributed_rows) == len(cells)
    pd.testing.assert_frame_equal(
        serial[REPRODUCIBLE_COLUMNS], distributed_rows[REPRODUCIBLE_COLUMNS], check_exact=True
    )


def test_dask_local_cluster_executor(tmp_path):
    cells = grid()[:4]
    frame = pd.read_csv(run_grid(cells, tmp_path, executor="dask", jobs=2, progress=False))
    serial = pd.read_csv(run_grid(cells, tmp_path / "serial", executor="serial", progress=False))
    assert len(frame) == 4 and frame["status"].notna().all()
    pd.testing.assert_frame_equal(
        serial[REPRODUCIBLE_COLUMNS], frame[REPRODUCIBLE_COLUMNS], check_exact=True
    )


def test_a_scheduler_without_workers_is_refused_quickly(tmp_path):
    import time

    from cdfbench.exceptions import CdfbenchError

    cluster = distributed.LocalCluster(n_workers=0, dashboard_address=None, processes=False)
    try:
        start = time.perf_counter()
        with pytest.raises(CdfbenchError, match="has no workers"):
            run_grid(grid()[:2], tmp_path, executor="dask", scheduler=cluster.scheduler_address,
                     progress=False)  # fmt: skip
        assert time.perf_counter() - start < 15
    finally:
        cluster.close()


def test_an_unreachable_scheduler_gets_a_message_within_seconds(tmp_path):
    import time

    from cdfbench.exceptions import CdfbenchError

    start = time.perf_counter()
    with pytest.raises(CdfbenchError, match="cannot reach the Dask scheduler"):
        run_grid(grid()[:2], tmp_path, executor="dask", scheduler="tcp://127.0.0.1:9",
                 progress=False)  # fmt: skip
    assert time.perf_counter() - start < 15
