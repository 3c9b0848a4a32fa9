"""Run a study's pieces on workers (local processes or a Dask cluster) while each tuning
decides what to run next.

A study's unit of work is a piece: one controller with one parameter set on a list of
scenes (:func:`cdfbench.studies.pieces.run_piece`). Each (system, controller) pair is a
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
from concurrent.futures import CancelledError, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from multiprocessing import get_context
from typing import NamedTuple

from cdfbench.bench.executors import EXECUTORS
from cdfbench.exceptions import CdfbenchError, UnknownName

PAIRS_PER_WORKER = 3  # open pairs per worker: enough queued pieces to keep each one busy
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


def _init_pool_worker(plugins: dict) -> None:
    """A local pool's worker: :func:`_init_worker`, and it ends with its parent."""
    from cdfbench.bench.executors import watch_parent

    _init_worker(plugins)
    watch_parent()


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


def describe(piece) -> str:
    """A task in a few words, for a message: a study piece's controller, parameters and
    scenes, a basin map's controller and scene, or the task's type."""
    if isinstance(piece, Piece):
        names = sorted({getattr(s, "name", "?") for s in piece.scenes})
        scenes = names[0] if len(names) == 1 else f"{len(names)} scenes from {names[0]}"
        return f"{piece.controller} {piece.params or 'at its defaults'} on {scenes}"
    scenario = getattr(piece, "scenario", None)
    if scenario is not None and hasattr(piece, "controller"):
        return f"{piece.controller} on {getattr(scenario, 'name', '?')}"
    return type(piece).__name__


def _where(exc: BaseException) -> str:
    """Where ``exc`` was raised: its innermost frame, or, for one sent back by a process
    pool, the last frame of the worker's traceback (kept as text in its cause)."""
    import re
    import traceback

    remote = re.findall(r'File "([^"]+)", line (\d+)', str(exc.__cause__ or ""))
    if remote:
        return f" at {remote[-1][0]}:{remote[-1][1]}"
    frames = traceback.extract_tb(exc.__traceback__)
    return f" at {frames[-1].filename}:{frames[-1].lineno}" if frames else ""


def piece_failed(piece, exc: BaseException) -> CdfbenchError:
    """One message for a task that raised: which, what it raised and where (a
    :class:`CdfbenchError` of its own, bad input, is passed on as it is)."""
    if isinstance(exc, CdfbenchError):
        return exc
    after = f"; {KEPT}" if isinstance(piece, Piece) else ""  # only a study's pieces are kept
    return CdfbenchError(
        f"a piece failed ({describe(piece)}): {type(exc).__name__}: {exc}{_where(exc)}{after}"
    )


def _pool(jobs: int, plugins: tuple) -> ProcessPoolExecutor:
    """A pool of ``jobs`` spawned workers, kept from phase to phase in :data:`_POOLS`
    (each worker imports the package and loads its compiled code once); ``plugins``: the
    (name, module, class name) of the controllers it was built with, so a controller
    registered later, or again under its name, gets a new pool."""
    from cdfbench.controllers.registry import registered_plugins

    # spawned, not forked: a fork of a process whose numba threads have run (OpenMP) is unsafe
    return ProcessPoolExecutor(
        max_workers=jobs,
        mp_context=get_context("spawn"),
        initializer=_init_pool_worker,
        initargs=(registered_plugins(),),
    )


class _Dask(NamedTuple):
    """A client of a Dask cluster, its concurrent.futures view, and the LocalCluster
    started for it (None on an existing scheduler)."""

    client: object
    executor: object
    cluster: object


def _dask(jobs: int, scheduler: str | None) -> _Dask:
    """The command's one Dask client: a LocalCluster of ``jobs`` spawned worker processes
    with a thread each, or the scheduler at ``scheduler`` (its workers must see the store's
    directory: ``docs/cluster.md``). A worker that dies has its pieces run again
    (:func:`cdfbench.bench.executors.start_dask`); a piece that raises is not retried (it
    is deterministic: it would raise again)."""
    key = (jobs, scheduler)
    if key in _CLIENTS:
        return _CLIENTS[key]
    from cdfbench.bench.executors import start_dask

    client, cluster = start_dask(jobs, scheduler)
    _quiet_client_logs()
    _CLIENTS[key] = _Dask(client, client.get_executor(pure=False), cluster)
    return _CLIENTS[key]


# the client side's loggers: on a lost scheduler they print a traceback per reconnection
# attempt, which reaches the user as one message of ours (_fault)
CLIENT_LOGGERS = ("distributed.client", "tornado.application")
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
    command resumes; on an existing scheduler a piece already running finishes there). Each
    is closed whatever happens to the others, and nothing here raises: it runs after the
    error the user is to see."""
    from cdfbench.bench.executors import stop_pool

    closers = [functools.partial(stop_pool, pool) for pool in _POOLS.values()]
    for dask in _CLIENTS.values():
        closers.append(functools.partial(dask.client.close, timeout=5))
        if dask.cluster is not None:
            closers.append(functools.partial(dask.cluster.close, timeout=10))
    _POOLS.clear()
    _CLIENTS.clear()
    interrupted = None
    for close in closers:  # every one, even past a second Ctrl-C, which is raised after
        try:
            close()
        except Exception:  # a pool half gone: nothing left to stop
            pass
        except BaseException as exc:
            interrupted = exc
    _restore_client_logs()
    if interrupted is not None:
        raise interrupted


_POOLS: dict[tuple, ProcessPoolExecutor] = {}  # the command's process pools, by their keys
_CLIENTS: dict[tuple, _Dask] = {}  # the command's Dask clients, by (jobs, scheduler)
atexit.register(close_pools)


def _submitter(workers: Workers) -> tuple[Callable, int, Callable[[], int]]:
    """``submit(run, piece) -> concurrent.futures.Future`` on the command's one pool of
    ``workers``, how many workers to keep busy, and a count of the workers alive now;
    checks first that the registered plugin controllers can be sent."""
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
        dask = _dask(workers.jobs, workers.scheduler)

        def alive() -> int:
            try:
                return len(dask.client.nthreads())
            except Exception:  # the scheduler cannot be asked: it is gone
                raise _lost_scheduler(workers) from None

        return (lambda run, p: dask.executor.submit(_on_dask_worker, plugins, run, p),
                max(workers.jobs, alive()), alive)  # fmt: skip
    key = (
        workers.jobs,
        tuple(sorted((n, c.__module__, c.__qualname__) for n, c in plugins.items())),
    )
    if key not in _POOLS:
        _POOLS[key] = _pool(*key)
    return _POOLS[key].submit, workers.jobs, lambda: workers.jobs


NO_WORKERS_TIMEOUT = 120.0  # s a Dask study waits with no worker before it stops


def _lost_scheduler(workers: Workers) -> CdfbenchError:
    where = workers.scheduler or "of the local Dask cluster"
    return CdfbenchError(f"lost the Dask scheduler {where}; {KEPT}")


def _fault(exc: BaseException, piece, workers: Workers) -> BaseException:
    """One message for what went wrong with ``piece`` (``exc``, from its future or from
    submitting it); Ctrl-C and other interrupts are passed on as they are."""
    if not isinstance(exc, Exception):
        return exc
    if isinstance(exc, BrokenProcessPool):
        return CdfbenchError(f"a worker process died while it ran a piece; {KEPT}")
    if isinstance(exc, CancelledError):  # Dask cancels every future when its scheduler goes
        return _lost_scheduler(workers)
    if type(exc).__name__ == "KilledWorker":  # distributed's; it may not be installed
        return CdfbenchError(
            f"Dask workers died running one piece ({describe(piece)}) as often as the "
            f"scheduler allows (distributed.scheduler.allowed-failures); {KEPT}"
        )
    return piece_failed(piece, exc)


def _drive_pool(pairs, run, workers: Workers, on_piece):
    """:func:`drive` on a pool: the answers are collected by done-callbacks into a queue,
    each read once and in O(1) however many pieces are in flight."""
    import queue
    import time

    submit_one, width, alive = _submitter(workers)
    results: list = [None] * len(pairs)
    waiting: dict[int, list] = {}  # pair -> the futures of its current request, in order
    remaining: dict[int, int] = {}  # pair -> how many of those have not answered
    owner: dict = {}  # future -> (pair, piece)
    answered: queue.SimpleQueue = queue.SimpleQueue()

    def submit(index, asked):
        """Send ``asked`` to the pool; a pair that asks for nothing is answered at once
        (nothing would ever come back to wake the loop)."""
        while not asked:
            asked = pairs[index].send([])  # StopIteration: the caller's to handle
        futures = []
        for piece in asked:
            try:
                future = submit_one(run, piece)
            except Exception as exc:  # a pool broken before its answers say so
                raise _fault(exc, piece, workers) from None
            owner[future] = (index, piece)
            future.add_done_callback(answered.put)
            futures.append(future)
        waiting[index], remaining[index] = futures, len(futures)

    upcoming = iter(range(len(pairs)))

    def open_next():
        for index in upcoming:
            try:
                submit(index, next(pairs[index]))
            except StopIteration as done:  # a pair with nothing to run
                results[index] = done.value
                continue
            return

    try:
        for _ in range(PAIRS_PER_WORKER * width):
            open_next()
        idle_since = None
        while waiting:
            try:
                future = answered.get(timeout=1.0)  # a second at most: Ctrl-C is heard
            except queue.Empty:
                if alive() > 0:
                    idle_since = None
                elif idle_since is None:
                    idle_since = time.monotonic()
                elif time.monotonic() - idle_since > NO_WORKERS_TIMEOUT:
                    raise CdfbenchError(
                        f"no Dask worker for {NO_WORKERS_TIMEOUT:g} s (their jobs ended?); {KEPT}"
                    ) from None
                continue
            idle_since = None
            index, piece = owner.pop(future)
            try:
                future.result()
            except BaseException as exc:
                raise _fault(exc, piece, workers) from None
            on_piece(index)
            remaining[index] -= 1
            if remaining[index]:
                continue
            futures = waiting.pop(index)
            del remaining[index]
            try:
                submit(index, pairs[index].send([f.result() for f in futures]))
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
