"""Run a study's pieces on local worker processes while each tuning decides what to run next.

A study's unit of work is a piece: one controller with one parameter set on a list of
scenes (:func:`cdfbench.studies.study.run_piece`). Each (system, controller) pair is a
generator that yields the pieces it needs next (its budget's configurations, then one edge
probe at a time, then its tuned evaluation) and is sent their frames, in the order asked; it
returns what the study keeps of the pair. :func:`drive` runs the generators serially, or
several pairs at a time over a pool of ``jobs`` processes, so both cores work through every
pair's Python as well as its compiled loops. Every piece is a pure function of its content
(its store key), so where and in which order pieces run changes nothing but the timings.
"""

from __future__ import annotations

import atexit
import functools
import pickle
from collections.abc import Callable, Generator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from multiprocessing import get_context
from typing import NamedTuple

from cdfbench.exceptions import CdfbenchError

PAIRS_PER_WORKER = 3  # open pairs per worker: enough queued pieces to keep each one busy


class Piece(NamedTuple):
    """What a pair asks for: ``controller`` with ``params`` on ``scenes``."""

    scenes: list
    controller: str
    params: dict


def _init_worker(plugins: dict) -> None:
    """One numba thread per worker (the workers are the parallelism, decision P9), and the
    controllers the parent registered beyond the built-ins (a spawned worker starts with
    none of the parent's state)."""
    import numba

    from cdfbench.controllers.registry import CONTROLLERS

    numba.set_num_threads(1)
    for name, cls in plugins.items():
        CONTROLLERS[name] = cls


def drive(pairs: Sequence[Generator], run: Callable[[Piece], object], *, jobs: int = 1,
          on_piece: Callable[[int], None] = lambda pair: None) -> list:  # fmt: skip
    """Run every pair generator to its end; returns their return values in order. ``run``
    computes one piece (a module-level function or a partial of one: it is pickled to the
    workers); ``on_piece(pair)`` is called as each piece finishes (a progress bar)."""
    if jobs <= 1:
        return [_drive_serial(i, pair, run, on_piece) for i, pair in enumerate(pairs)]
    return _drive_pool(pairs, run, jobs, on_piece)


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
            frames.append(run(piece))
            on_piece(index)
        try:
            asked = pair.send(frames)
        except StopIteration as done:
            return done.value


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


def close_pools() -> None:
    """Stop every pool's workers at once (queued pieces are dropped: the finished ones are
    stored, and the same command resumes)."""
    from cdfbench.bench.executors import stop_pool

    for key in list(_POOLS):
        stop_pool(_pool(*key))
    _POOLS.clear()
    _pool.cache_clear()


_POOLS: set[tuple] = set()  # the keys _pool was called with
atexit.register(close_pools)


def _drive_pool(pairs, run, jobs, on_piece):
    from cdfbench.controllers.registry import registered_plugins

    plugins = registered_plugins()
    key = (jobs, tuple(sorted((n, c.__module__, c.__qualname__) for n, c in plugins.items())))
    try:
        pickle.dumps(plugins)
    except Exception as exc:
        raise CdfbenchError(
            f"a registered controller cannot be sent to the worker processes ({exc}); define "
            "it at a module's top level, or run with --jobs 1"
        ) from None
    _POOLS.add(key)
    pool = _pool(*key)
    results: list = [None] * len(pairs)
    waiting: dict[int, list] = {}  # pair -> the futures of its current request, in order
    owner: dict = {}  # future -> pair

    def submit(index, asked):
        futures = [pool.submit(run, piece) for piece in asked]
        waiting[index] = futures
        owner.update((f, index) for f in futures)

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
                    future.result()  # a piece that raised stops the study here
                    on_piece(index)
            for index, futures in list(waiting.items()):
                if any(f in owner for f in futures):
                    continue
                del waiting[index]
                try:
                    submit(index, pairs[index].send([f.result() for f in futures]))
                except StopIteration as done:
                    results[index] = done.value
                    open_next()
    except BaseException:  # a piece raised, Ctrl-C: no worker goes on computing
        close_pools()
        raise
    return results


def run_pieces(pieces: Sequence[Piece], run: Callable[[Piece], object], *, jobs: int = 1,
               on_piece: Callable[[], None] = lambda: None) -> list:  # fmt: skip
    """``run`` of every piece, in order: :func:`drive` with one generator that asks for
    them all at once; ``on_piece()`` as each finishes."""

    def everything():
        return (yield list(pieces))

    return drive([everything()], run, jobs=jobs, on_piece=lambda _: on_piece())[0]


__all__ = ["Piece", "close_pools", "drive", "run_pieces"]
