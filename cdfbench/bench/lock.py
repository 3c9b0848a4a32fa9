"""One writer per output directory: advisory locks held for the life of a command.

Two commands writing the same ``--out`` interleave their rows and replace each other's
files (measured: a run appending while another rewrote ``results.csv`` exited 0 with 25 of
its 33 rows; issue 30). A command writing into ``DIR`` holds an exclusive ``flock`` on
``DIR/.cdfbench.lock`` and a shared one on the lock of every directory between the working
directory and ``DIR``, so ``run`` (which writes ``.``) and ``basins`` (which writes
``reports/``) exclude each other, while two commands writing ``o1/`` and ``o2/`` do not.
The kernel drops a lock when its holder dies, so a killed run leaves no stale lock behind
(its forked workers hold it until they end). Where ``fcntl`` does not exist (Windows) no
lock is taken.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path

from cdfbench.exceptions import CdfbenchError

LOCK_NAME = ".cdfbench.lock"

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX
    fcntl = None


def _ancestors(directory: Path) -> list[Path]:
    """The directories between the working directory and ``directory`` (both excluded),
    nearest the working directory first; none for a directory outside it."""
    here = Path.cwd().resolve()
    target = directory.resolve()
    if target == here or here not in target.parents:
        return []
    between = [p for p in target.parents if p == here or here in p.parents]
    return list(reversed(between))


@contextmanager
def _flock(directory: Path, exclusive: bool) -> Iterator[None]:
    """Hold ``directory``'s lock file (exclusive or shared); refuse at once if another
    command holds it the other way, or exclusively."""
    path = directory / LOCK_NAME
    handle = open(path, "a+")  # noqa: SIM115 (held open for the lock's life)
    try:
        try:
            fcntl.flock(handle, (fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH) | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.seek(0)
            holder = handle.read().strip() or "unknown"
            raise CdfbenchError(
                f"another cdfbench command (pid {holder}) is writing into {directory}; wait "
                "for it to end, or give another --out"
            ) from None
        try:
            same = os.fstat(handle.fileno()).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if not same:  # removed or replaced by a holder that ended meanwhile
            raise CdfbenchError(f"the lock of {directory} changed while taken; run it again")
        if exclusive:
            handle.truncate(0)
            handle.write(f"{os.getpid()}\n")
            handle.flush()
        yield
    finally:
        handle.close()  # closing drops the lock


@contextmanager
def output_lock(directory: str | Path) -> Iterator[Path]:
    """Hold ``directory``'s lock (the directory is created if need be) and the shared locks
    of the directories between it and the working directory; a conflicting holder is
    refused at once with one message naming the directory and the holder's pid."""
    directory = Path(directory)
    created = not directory.exists()
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / LOCK_NAME
    if fcntl is None:  # pragma: no cover
        yield path
        return
    with ExitStack() as held:
        for outer in _ancestors(directory):
            held.enter_context(_flock(outer, exclusive=False))
        held.enter_context(_flock(directory, exclusive=True))
        try:
            yield path
        finally:  # a command that wrote nothing leaves no directory behind; a command
            # that opened this lock meanwhile sees it gone and is refused (_flock)
            if created and [p.name for p in directory.iterdir()] == [LOCK_NAME]:
                path.unlink()
                directory.rmdir()
