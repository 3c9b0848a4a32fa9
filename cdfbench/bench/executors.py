"""Where a grid's cells run: in this process, in local processes, or on a Dask cluster.

Each executor calls ``run_cell(cell, traces_dir) -> (row, path)`` on every cell and yields
(run_id, row, path) as runs finish, in whatever order they finish; the grid writes each at
once. The executors receive ``run_cell`` instead of importing the grid (no import cycle), so
it must be a module-level function that pickles by reference.
"""

from __future__ import annotations

import signal
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool

from cdfbench.exceptions import CdfbenchError, UnknownName

EXECUTORS = ("serial", "processes", "dask")
DASK_RETRIES = 3  # a cell whose worker died is run again on another, up to this often
DASK_CONNECT_TIMEOUT = 5.0  # s to reach a scheduler, and then to see its first worker


def watch_parent(interval: float = 1.0) -> None:
    """In a worker process: end it when its parent is gone (a SIGKILL of the command left
    its workers running for an hour, 100-190 MB each), and on SIGTERM. A daemon thread
    polls the parent's pid: a reparented worker exits at once."""
    import os
    import threading
    import time

    # a forked worker inherits the command's SIGTERM handler (SIGTERM as Ctrl-C): then the
    # parent's terminate() raised KeyboardInterrupt in it instead of ending it
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    parent = os.getppid()

    def watch():
        while os.getppid() == parent:
            time.sleep(interval)
        os._exit(1)

    threading.Thread(target=watch, name="cdfbench-watch-parent", daemon=True).start()


def _job(run_cell: Callable, cell, traces_dir):
    return cell.run_id, run_cell(cell, traces_dir)


def _dask_job(plugins: dict, run_cell: Callable, cell, traces_dir):
    """:func:`_job` on a Dask worker, a process of its own that imported none of the parent's
    plugins: the controllers they registered are registered here first."""
    from cdfbench.controllers.registry import CONTROLLERS

    for name, cls in plugins.items():  # each class pickles by reference: its module imports
        CONTROLLERS.setdefault(name, cls)
    return _job(run_cell, cell, traces_dir)


def run_serial(run_cell: Callable, cells, traces_dir) -> Iterator:
    for cell in cells:
        run_id, (row, path) = _job(run_cell, cell, traces_dir)
        yield run_id, row, path


def run_processes(run_cell: Callable, cells, traces_dir, jobs: int, crashed=None) -> Iterator:
    """In ``jobs`` local processes. On Ctrl-C (or any exit before the end) the queued runs
    are cancelled and the workers terminated at once, not waited for: the finished runs
    are already written, and the same command resumes.

    A worker that dies (a native crash, the kernel's OOM killer) breaks the pool and takes
    the runs in flight with it: those run again, each alone in a worker of its own, and one
    that kills its worker alone is ``crashed(cell, reason)``'s row (an error row, so one
    crashing run never loses the grid); the rest go on in a new pool. ``crashed`` None: the
    grid stops with the error."""
    queue = deque(cells)
    while queue:
        suspects = yield from _until_broken(run_cell, queue, traces_dir, jobs)
        for cell in suspects:
            yield from _alone(run_cell, cell, traces_dir, crashed)


def _until_broken(run_cell: Callable, queue: deque, traces_dir, jobs: int):
    """Run ``queue``'s cells (taken from it) with at most 2 ``jobs`` in flight, so that a
    worker's death names few suspects; return the cells in flight when the pool broke."""
    pool = ProcessPoolExecutor(max_workers=jobs, initializer=watch_parent)
    flight: dict = {}
    try:
        while queue or flight:
            while queue and len(flight) < 2 * jobs:
                cell = queue.popleft()
                flight[pool.submit(_job, run_cell, cell, traces_dir)] = cell
            finished, _ = wait(flight, return_when=FIRST_COMPLETED)
            broken = []
            for future in finished:
                cell = flight.pop(future)
                try:
                    run_id, (row, path) = future.result()
                except BrokenProcessPool:
                    broken.append(cell)
                    continue
                yield run_id, row, path
            if broken:
                return broken + list(flight.values())
        return []
    finally:
        stop_pool(pool)


def _alone(run_cell: Callable, cell, traces_dir, crashed) -> Iterator:
    """``cell`` in a worker of its own: its row, or ``crashed``'s if the worker dies."""
    pool = ProcessPoolExecutor(max_workers=1, initializer=watch_parent)
    try:
        future = pool.submit(_job, run_cell, cell, traces_dir)
        workers = list(getattr(pool, "_processes", {}).values())  # the pool forgets them
        try:
            run_id, (row, path) = future.result()
        except BrokenProcessPool:
            if crashed is None:
                raise CdfbenchError(f"a worker died running {cell.run_id}") from None
            for process in workers:
                process.join(timeout=1.0)
            yield cell.run_id, crashed(cell, _death([p.exitcode for p in workers])), None
            return
        yield run_id, row, path
    finally:
        stop_pool(pool)


def _death(codes) -> str:
    """What killed a worker, from its exit code (negative: the signal's number)."""
    code = next((c for c in codes if c), None)
    if code is None:
        return "its worker process died"
    if code < 0:
        try:
            return f"its worker process was killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"its worker process was killed by signal {-code}"
    return f"its worker process exited with status {code}"


def stop_pool(pool: ProcessPoolExecutor) -> None:
    """Cancel ``pool``'s queued work and terminate its workers at once, not waiting for
    the running ones."""
    workers = list(getattr(pool, "_processes", {}).values())  # before shutdown forgets
    pool.shutdown(wait=False, cancel_futures=True)
    for process in workers:
        if process.is_alive():
            process.terminate()


def run_dask(
    run_cell: Callable, cells, traces_dir, jobs: int, scheduler: str | None = None, crashed=None
) -> Iterator:
    """On an existing scheduler (``scheduler`` address) or a LocalCluster of ``jobs`` worker
    processes. A worker that dies takes its running cells with it; the scheduler runs them
    again elsewhere (``distributed.scheduler.allowed-failures``), so none is lost, and each
    future is read once, so none is written twice. A cell whose workers died as often as
    the scheduler allows (a cell queued on the same worker as one that crashes it dies
    with it) runs again alone in a local process, as in :func:`run_processes`: its row, or
    ``crashed(cell, reason)``'s if it kills that process too."""
    from cdfbench.controllers.registry import registered_plugins

    plugins = registered_plugins()
    client, cluster = start_dask(jobs, scheduler)
    from dask.distributed import as_completed
    from distributed import KilledWorker

    try:
        futures = {
            client.submit(
                _dask_job,
                plugins,
                run_cell,
                cell,
                traces_dir,
                key=f"cdfbench-{cell.run_id}",
                pure=False,
                retries=DASK_RETRIES,
            ): cell
            for cell in cells
        }
        for future in as_completed(futures):
            try:
                run_id, (row, path) = future.result()
            except KilledWorker:  # it, or a cell queued beside it, killed the workers
                yield from _alone(run_cell, futures[future], traces_dir, crashed)
                continue
            yield run_id, row, path
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def start_dask(jobs: int, scheduler: str | None = None):
    """(client, cluster): a client of the scheduler at ``scheduler`` (cluster None), or of a
    new LocalCluster of ``jobs`` worker processes with a thread each, on which a task whose
    worker died runs again up to :data:`DASK_RETRIES` times (an existing scheduler keeps its
    own ``distributed.scheduler.allowed-failures``)."""
    try:
        import dask
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise CdfbenchError("the dask executor needs Dask: pip install -e '.[dask]'") from None
    with dask.config.set({"distributed.scheduler.allowed-failures": DASK_RETRIES}):
        if scheduler:
            return _connect(Client, scheduler), None
        cluster = LocalCluster(
            n_workers=jobs, threads_per_worker=1, processes=True, dashboard_address=None
        )
        return Client(cluster), cluster


def _connect(Client, address: str):
    """A client of the scheduler at ``address`` that has a worker, or a clear error within
    about 2 x DASK_CONNECT_TIMEOUT (an unreachable address; a scheduler with no workers)."""
    try:
        client = Client(address, timeout=f"{DASK_CONNECT_TIMEOUT}s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise CdfbenchError(
            f"cannot reach the Dask scheduler at {address} within {DASK_CONNECT_TIMEOUT:g} s "
            f"({type(exc).__name__}); is `dask scheduler` running there?"
        ) from None
    try:
        client.wait_for_workers(1, timeout=DASK_CONNECT_TIMEOUT)
    except (OSError, TimeoutError):
        client.close()
        raise CdfbenchError(
            f"the Dask scheduler at {address} has no workers (none joined within "
            f"{DASK_CONNECT_TIMEOUT:g} s): start some with `dask worker {address}`"
        ) from None
    return client


def execute(
    run_cell: Callable,
    cells: Sequence,
    traces_dir,
    executor: str,
    jobs: int,
    scheduler=None,
    crashed=None,
) -> Iterator:
    """Run ``run_cell`` on every cell with the named executor (one of :data:`EXECUTORS`);
    ``crashed(cell, reason)``: the row of a cell that kills its worker process."""
    if executor not in EXECUTORS:
        raise UnknownName("executor", executor, EXECUTORS)
    if executor == "serial" or (executor == "processes" and jobs <= 1):
        return run_serial(run_cell, cells, traces_dir)
    if executor == "processes":
        return run_processes(run_cell, cells, traces_dir, jobs, crashed)
    return run_dask(run_cell, cells, traces_dir, jobs, scheduler, crashed)
