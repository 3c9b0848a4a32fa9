"""One writer per output directory: an advisory lock held for the life of a command.

Two commands writing the same ``--out`` interleave their rows and replace each other's
files (measured: a run appending while another rewrote ``results.csv`` exited 0 with 25 of
its 33 rows; issue 30). The lock is ``flock`` on ``DIR/.cdfbench.lock``: the kernel drops
it when the holder dies, so a killed run leaves no stale lock behind. Where ``fcntl`` does
not exist (Windows) no lock is taken.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from cdfbench.exceptions import CdfbenchError

LOCK_NAME = ".cdfbench.lock"

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX
    fcntl = None


@contextmanager
def output_lock(directory: str | Path) -> Iterator[Path]:
    """Hold ``directory``'s lock (created with the directory if need be); a second holder
    is refused at once with one message naming the directory and the holder's pid."""
    directory = Path(directory)
    created = not directory.exists()
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / LOCK_NAME
    if fcntl is None:  # pragma: no cover
        yield path
        return
    handle = open(path, "a+")  # noqa: SIM115 (held open for the lock's life)
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        handle.seek(0)
        holder = handle.read().strip() or "unknown"
        handle.close()
        raise CdfbenchError(
            f"another cdfbench command (pid {holder}) is writing into {directory}; wait for "
            "it to end, or give another --out"
        ) from None
    try:
        handle.truncate(0)
        handle.write(f"{os.getpid()}\n")
        handle.flush()
        yield path
    finally:
        if created and [p.name for p in directory.iterdir()] == [LOCK_NAME]:
            path.unlink()  # a command that wrote nothing leaves no directory behind
            directory.rmdir()
        fcntl.flock(handle, fcntl.LOCK_UN)
        handle.close()
