"""Where a grid's cells run: in this process, in local processes, or on a Dask cluster.

Each executor yields (run_id, row, path) as runs finish, in whatever order they finish;
the harness writes each at once.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

from cdfbench.exceptions import CdfbenchError

EXECUTORS = ("serial", "processes", "dask")
DASK_RETRIES = 3  # a cell whose worker died is run again on another, up to this often


def _job(cell, traces_dir):
    from cdfbench.harness import run_cell

    return cell.run_id, run_cell(cell, traces_dir)


def run_serial(cells, traces_dir) -> Iterator:
    for cell in cells:
        run_id, (row, path) = _job(cell, traces_dir)
        yield run_id, row, path


def run_processes(cells, traces_dir, jobs: int) -> Iterator:
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        pending = {pool.submit(_job, c, traces_dir) for c in cells}
        while pending:
            finished, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in finished:
                run_id, (row, path) = future.result()
                yield run_id, row, path


def run_dask(cells, traces_dir, jobs: int, scheduler: str | None = None) -> Iterator:
    """On an existing scheduler (``scheduler`` address) or a LocalCluster of ``jobs`` worker
    processes. A worker that dies takes its running cells with it; the scheduler runs them
    again elsewhere (``distributed.scheduler.allowed-failures``), so none is lost, and each
    future is read once, so none is written twice."""
    try:
        import dask
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise CdfbenchError("the dask executor needs Dask: pip install -e '.[dask]'") from None
    with dask.config.set({"distributed.scheduler.allowed-failures": DASK_RETRIES}):
        if scheduler:
            client, cluster = Client(scheduler), None
        else:
            cluster = LocalCluster(
                n_workers=jobs, threads_per_worker=1, processes=True, dashboard_address=None
            )
            client = Client(cluster)
        try:
            futures = [
                client.submit(
                    _job,
                    cell,
                    traces_dir,
                    key=f"cdfbench-{cell.run_id}",
                    pure=False,
                    retries=DASK_RETRIES,
                )
                for cell in cells
            ]
            for future in as_completed(futures):
                run_id, (row, path) = future.result()
                yield run_id, row, path
        finally:
            client.close()
            if cluster is not None:
                cluster.close()


def execute(cells: Sequence, traces_dir, executor: str, jobs: int, scheduler=None) -> Iterator:
    if executor not in EXECUTORS:
        from cdfbench.exceptions import UnknownName

        raise UnknownName("executor", executor, EXECUTORS)
    if executor == "serial" or (executor == "processes" and jobs <= 1):
        return run_serial(cells, traces_dir)
    if executor == "processes":
        return run_processes(cells, traces_dir, jobs)
    return run_dask(cells, traces_dir, jobs, scheduler)
