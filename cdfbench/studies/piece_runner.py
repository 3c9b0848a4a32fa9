"""Run a study's pieces on local worker processes while each tuning decides what to run next.

A study's unit of work is a piece: one controller with one parameter set on a list of
scenes (:func:`cdfbench.studies.study.run_piece`). Each (system, controller) pair is a
generator that yields the pieces it needs next (its budget's configurations, then one edge
probe at a time, then its tuned evaluation) and is sent their frames, in the order asked; it
returns what the study keeps of the pair. :func:`drive` runs the generators serially, or
several pairs at a time on ``jobs`` workers: local processes, or a Dask cluster (a local one
of ``jobs`` workers, or the scheduler at an address), so every worker goes through the
pairs' Python as well as their compiled loops. Every piece is a pure function of its content
(its store key), so where and in which order pieces run changes nothing but the timings.

Faults: a piece that raises stops the study with one message naming the piece; a local
worker that dies stops it too (the pool is broken), a Dask worker that dies has its pieces
run again elsewhere, and a Dask scheduler that goes away stops it with one message. The
pieces finished before are in the store either way, and the same command resumes.
"""

from __future__ import annotations

import atexit
import functools
import logging
import pickle
from collections.abc import Callable, Generator, Sequence
from concurrent.futures import FIRST_COMPLETED, CancelledError, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from multiprocessing import get_context
from typing import NamedTuple

from cdfbench.exceptions import CdfbenchError, UnknownName

PAIRS_PER_WORKER = 3  # open pairs per worker: enough queued pieces to keep each one busy
EXECUTORS = ("serial", "processes", "dask")
DASK_WORKER_DEATHS = 3  # a piece whose Dask worker died runs again, up to this often
KEPT = "the finished pieces are stored, and the same command resumes"


class Piece(NamedTuple):
    """What a pair asks for: ``controller`` with ``params`` on ``scenes``."""

    scenes: list
    controller: str
    params: dict


class Workers(NamedTuple):
    """Where a command's pieces run: ``jobs`` workers of ``executor`` (one of
    :data:`EXECUTORS`; ``processes`` with one job runs in this process), or the Dask
    scheduler at ``scheduler`` (which implies ``dask``; its workers are its own)."""

    jobs: int = 1
    executor: str = "processes"
    scheduler: str | None = None

    @classmethod
    def of(cls, jobs: int | Workers) -> Workers:
        """``jobs`` as a checked :class:`Workers`: a count is that many local processes."""
        workers = jobs if isinstance(jobs, Workers) else cls(int(jobs))
        if workers.executor not in EXECUTORS:
            raise UnknownName("executor", workers.executor, EXECUTORS)
        return workers._replace(executor="dask") if workers.scheduler else workers

    @property
    def serial(self) -> bool:
        return self.executor == "serial" or (self.executor == "processes" and self.jobs <= 1)


def _init_worker(plugins: dict) -> None:
    """One numba thread per worker (the workers are the parallelism, decision P9), and the
    controllers the parent registered beyond the built-ins (a spawned worker starts with
    none of the parent's state)."""
    import numba

    from cdfbench.controllers.registry import CONTROLLERS

    numba.set_num_threads(1)  # per thread: a Dask worker sets it on each task's thread
    for name, cls in plugins.items():
        CONTROLLERS[name] = cls


def _on_dask_worker(plugins: dict, run: Callable, piece):
    """One piece on a Dask worker, which has no initializer of ours: the same set-up as
    :func:`_init_worker`, on the thread that runs it."""
    _init_worker(plugins)
    return run(piece)


def drive(pairs: Sequence[Generator], run: Callable[[Piece], object], *,
          jobs: int | Workers = 1,
          on_piece: Callable[[int], None] = lambda pair: None) -> list:  # fmt: skip
    """Run every pair generator to its end; returns their return values in order. ``run``
    computes one piece (a module-level function or a partial of one: it is pickled to the
    workers); ``jobs``: a count of local processes, or a :class:`Workers` (decision P11);
    ``on_piece(pair)`` is called as each piece finishes (a progress bar)."""
    workers = Workers.of(jobs)
    if workers.serial:
        return [_drive_serial(i, pair, run, on_piece) for i, pair in enumerate(pairs)]
    return _drive_pool(pairs, run, workers, on_piece)


def _drive_serial(index, pair, run, on_piece):
    """In this process, numba on one thread as in a worker: a piece's step time is the same
    quantity whatever ``--jobs`` is (decision P9)."""
    import numba

    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        return _drive_one(index, pair, run, on_piece)
    finally:
        numba.set_num_threads(threads)


def _drive_one(index, pair, run, on_piece):
    try:
        asked = next(pair)
    except StopIteration as done:  # a pair with nothing to run
        return done.value
    while True:
        frames = []
        for piece in asked:
            try:
                frames.append(run(piece))
            except Exception as exc:
                raise piece_failed(piece, exc) from exc
            on_piece(index)
        try:
            asked = pair.send(frames)
        except StopIteration as done:
            return done.value


def piece_failed(piece, exc: BaseException) -> CdfbenchError:
    """One message for a piece that raised: which piece, what it raised and where (a
    :class:`CdfbenchError` of its own, bad input, is passed on as it is)."""
    if isinstance(exc, CdfbenchError):
        return exc
    import traceback

    where = traceback.extract_tb(exc.__traceback__)
    at = f" at {where[-1].filename}:{where[-1].lineno}" if where else ""
    if isinstance(piece, Piece):
        names = sorted({getattr(s, "name", "?") for s in piece.scenes})
        scenes = names[0] if len(names) == 1 else f"{len(names)} scenes from {names[0]}"
        what = f"{piece.controller} {piece.params or 'at its defaults'} on {scenes}"
    else:
        what = type(piece).__name__
    return CdfbenchError(f"a piece failed ({what}): {type(exc).__name__}: {exc}{at}; {KEPT}")


@functools.cache
def _pool(jobs: int, plugins: tuple) -> ProcessPoolExecutor:
    """One pool of ``jobs`` workers per command, kept from phase to phase (each spawned
    worker imports the package and loads its compiled code once); ``plugins``: the
    (name, module, class name) of the controllers it was built with, so a controller
    registered later, or again under its name, gets a new pool."""
    from cdfbench.controllers.registry import registered_plugins

    # spawned, not forked: a fork of a process whose numba threads have run (OpenMP) is unsafe
    return ProcessPoolExecutor(
        max_workers=jobs,
        mp_context=get_context("spawn"),
        initializer=_init_worker,
        initargs=(registered_plugins(),),
    )


class _Dask(NamedTuple):
    """A client of a Dask cluster, its concurrent.futures view, and the LocalCluster
    started for it (None on an existing scheduler)."""

    client: object
    executor: object
    cluster: object


@functools.cache
def _dask(jobs: int, scheduler: str | None) -> _Dask:
    """One Dask client per command: a LocalCluster of ``jobs`` spawned worker processes
    with a thread each, or the scheduler at ``scheduler`` (its workers must see the store's
    directory: ``docs/cluster.md``). A worker that dies has its pieces run again, up to
    :data:`DASK_WORKER_DEATHS` times; a piece that raises is not retried (it is
    deterministic: it would raise again)."""
    try:
        import dask
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise CdfbenchError("the dask executor needs Dask: pip install -e '.[dask]'") from None
    from cdfbench.bench.executors import _connect

    with dask.config.set({"distributed.scheduler.allowed-failures": DASK_WORKER_DEATHS}):
        if scheduler:
            client, cluster = _connect(Client, scheduler), None
        else:
            cluster = LocalCluster(
                n_workers=jobs, threads_per_worker=1, processes=True, dashboard_address=None
            )
            client = Client(cluster)
    _quiet_client_logs()
    return _Dask(client, client.get_executor(pure=False), cluster)


# the client side's loggers: on a lost scheduler they print a traceback per reconnection
# attempt; every fault they report reaches the user as one message of ours (_outcome)
CLIENT_LOGGERS = ("distributed.client", "distributed.comm", "distributed.core",
                  "distributed.utils", "tornado.application")  # fmt: skip
_LOG_LEVELS: dict[str, int] = {}  # their levels before the first client


def _quiet_client_logs() -> None:
    for name in CLIENT_LOGGERS:
        log = logging.getLogger(name)
        _LOG_LEVELS.setdefault(name, log.level)
        log.setLevel(logging.CRITICAL + 1)


def _restore_client_logs() -> None:
    for name, level in _LOG_LEVELS.items():
        logging.getLogger(name).setLevel(level)
    _LOG_LEVELS.clear()


def close_pools() -> None:
    """Stop every pool's workers at once, and close the Dask clients and the clusters
    started for them (queued pieces are dropped: the finished ones are stored, and the same
    command resumes)."""
    from cdfbench.bench.executors import stop_pool

    for key in list(_POOLS):
        stop_pool(_pool(*key))
    _POOLS.clear()
    _pool.cache_clear()
    for key in list(_CLIENTS):
        dask = _dask(*key)
        dask.client.close(timeout=5)  # the pieces it was running are released with it
        if dask.cluster is not None:
            dask.cluster.close(timeout=10)
    _CLIENTS.clear()
    _dask.cache_clear()
    _restore_client_logs()


_POOLS: set[tuple] = set()  # the keys _pool was called with
_CLIENTS: set[tuple] = set()  # the keys _dask was called with
atexit.register(close_pools)


def _submitter(workers: Workers) -> tuple[Callable, int]:
    """``submit(run, piece) -> concurrent.futures.Future`` on the command's one pool of
    ``workers``, and how many workers it has; checks first that the registered plugin
    controllers can be sent."""
    from cdfbench.controllers.registry import registered_plugins

    plugins = registered_plugins()
    try:
        pickle.dumps(plugins)
    except Exception as exc:
        raise CdfbenchError(
            f"a registered controller cannot be sent to the worker processes ({exc}); define "
            "it at a module's top level, or run with --jobs 1"
        ) from None
    if workers.executor == "dask":
        key = (workers.jobs, workers.scheduler)
        _CLIENTS.add(key)
        dask = _dask(*key)
        width = max(workers.jobs, len(dask.client.scheduler_info().get("workers", ())))
        return lambda run, p: dask.executor.submit(_on_dask_worker, plugins, run, p), width
    key = (
        workers.jobs,
        tuple(sorted((n, c.__module__, c.__qualname__) for n, c in plugins.items())),
    )
    _POOLS.add(key)
    return _pool(*key).submit, workers.jobs


def _outcome(future, piece, workers: Workers):
    """The frame of a finished ``future``, or one message for what went wrong."""
    try:
        return future.result()
    except BrokenProcessPool:
        raise CdfbenchError(f"a worker process died while it ran a piece; {KEPT}") from None
    except CancelledError:  # Dask cancels every future when its scheduler goes away
        where = workers.scheduler or "of the local Dask cluster"
        raise CdfbenchError(f"lost the Dask scheduler {where}; {KEPT}") from None
    except Exception as exc:
        if type(exc).__name__ == "KilledWorker":  # distributed's; it may not be installed
            raise CdfbenchError(
                f"Dask workers died {DASK_WORKER_DEATHS + 1} times running one piece; {KEPT}"
            ) from None
        raise piece_failed(piece, exc) from exc


def _drive_pool(pairs, run, workers: Workers, on_piece):
    submit_one, jobs = _submitter(workers)
    results: list = [None] * len(pairs)
    waiting: dict[int, list] = {}  # pair -> the futures of its current request, in order
    owner: dict = {}  # future -> pair
    piece_of: dict = {}  # future -> the piece it computes

    def submit(index, asked):
        futures = [submit_one(run, piece) for piece in asked]
        waiting[index] = futures
        owner.update((f, index) for f in futures)
        piece_of.update(zip(futures, asked))

    upcoming = iter(range(len(pairs)))

    def open_next():
        for index in upcoming:
            try:
                submit(index, next(pairs[index]))
                return
            except StopIteration as done:  # a pair with nothing to run
                results[index] = done.value

    try:
        for _ in range(PAIRS_PER_WORKER * jobs):
            open_next()
        while waiting:
            if owner:
                finished, _ = wait(list(owner), return_when=FIRST_COMPLETED)
                for future in finished:
                    index = owner.pop(future)
                    _outcome(future, piece_of[future], workers)  # a fault stops it here
                    on_piece(index)
            for index, futures in list(waiting.items()):
                if any(f in owner for f in futures):
                    continue
                del waiting[index]
                for future in futures:
                    del piece_of[future]
                frames = [f.result() for f in futures]
                try:
                    submit(index, pairs[index].send(frames))
                except StopIteration as done:
                    results[index] = done.value
                    open_next()
    except BaseException:  # a piece raised, Ctrl-C: no worker goes on computing
        close_pools()
        raise
    return results


def run_pieces(pieces: Sequence, run: Callable, *, jobs: int | Workers = 1,
               on_piece: Callable[[], None] = lambda: None) -> list:  # fmt: skip
    """``run`` of every piece (a :class:`Piece`, or any picklable task), in order:
    :func:`drive` with one generator that asks for them all at once; ``on_piece()`` as each
    finishes."""

    def everything():
        return (yield list(pieces))

    return drive([everything()], run, jobs=jobs, on_piece=lambda _: on_piece())[0]


__all__ = ["EXECUTORS", "Piece", "Workers", "close_pools", "drive", "run_pieces"]
