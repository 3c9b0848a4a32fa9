"""One writer per output directory: advisory locks held for the life of a command.

Two commands writing the same ``--out`` interleave their rows and replace each other's
files (measured: a run appending while another rewrote ``results.csv`` exited 0 with 25 of
its 33 rows; issue 30). A command writing into ``DIR`` holds an exclusive ``flock`` on
``DIR/.cdfbench.lock`` and a shared one on the lock of the working directory and of every
directory between it and ``DIR``, so ``run`` (which writes ``.``) and ``basins`` (which
writes ``reports/``) exclude each other, while two commands writing ``o1/`` and ``o2/`` do
not. Nesting is seen from the working directory only: a ``DIR`` outside it locks itself.
The kernel drops a lock when its holder dies, so a killed run leaves no stale lock behind
(its forked workers hold it until they end). Where ``fcntl`` does not exist (Windows) no
lock is taken.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path

from cdfbench.exceptions import CdfbenchError

LOCK_NAME = ".cdfbench.lock"

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX
    fcntl = None


def _ancestors(directory: Path) -> list[Path]:
    """The working directory and the directories between it and ``directory`` (not
    itself), outermost first; none for a directory outside the working directory."""
    here = Path.cwd().resolve()
    target = directory.resolve()
    if target == here or here not in target.parents:
        return []
    between = [p for p in target.parents if p == here or here in p.parents]
    return list(reversed(between))


@contextmanager
def _flock(directory: Path, exclusive: bool) -> Iterator[None]:
    """Hold ``directory``'s lock file (exclusive or shared); refuse at once if another
    command holds it exclusively, or (for an exclusive request) at all."""
    path = directory / LOCK_NAME
    try:
        handle = open(path, "a+")  # noqa: SIM115 (held open for the lock's life)
    except OSError:
        if exclusive:
            raise CdfbenchError(
                f"cannot create the lock file {path}: is {directory} writable?"
            ) from None
        yield  # an outer directory we may not write in: no writer of ours is there either
        return
    try:
        try:
            fcntl.flock(handle, (fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH) | fcntl.LOCK_NB)
        except BlockingIOError:
            raise CdfbenchError(
                f"another cdfbench command is writing into {directory} or a directory inside "
                "it; wait for it to end, or give another --out"
            ) from None
        try:
            same = os.fstat(handle.fileno()).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if not same:  # removed or replaced by a holder that ended meanwhile
            raise CdfbenchError(f"the lock of {directory} changed while taken; run it again")
        yield
    finally:
        handle.close()  # closing drops the lock


def _created(directory: Path) -> list[Path]:
    """The directories ``mkdir(parents=True)`` of ``directory`` would create, innermost
    first."""
    missing = []
    for path in (directory, *directory.parents):
        if path.exists():
            break
        missing.append(path)
    return missing


def _remove_empty(created: list[Path], held: set[Path]) -> None:
    """Remove the directories a command created and left empty (and the empty ones it made
    inside them), innermost first; a directory in ``held`` (its exclusive lock is still
    held) may keep its lock file, which goes with it. A lock file elsewhere may be another
    command's: such a directory stays."""
    for path in sorted(created, key=lambda p: len(p.parts), reverse=True):
        try:
            inside = sorted(path.rglob("*"), key=lambda p: len(p.parts), reverse=True)
            for sub in (p for p in inside if p.is_dir() and not p.is_symlink()):
                if not any(sub.iterdir()):  # made by this command, inside a directory it made
                    sub.rmdir()
            left = [p.name for p in path.iterdir()]
            if left == [LOCK_NAME] and path in held:
                (path / LOCK_NAME).unlink()
            elif left:
                continue
            path.rmdir()
        except OSError:  # another command wrote there meanwhile
            continue


@contextmanager
def output_lock(directories: str | Path | Iterable[str | Path]) -> Iterator[None]:
    """Hold the lock of each directory (created if need be) and the shared locks around
    them; a conflicting holder is refused at once with one message naming the directory.
    Directories the command created and left empty are removed, also when it is refused."""
    if isinstance(directories, str | Path):
        directories = [directories]
    targets = sorted({Path(d).resolve() for d in directories})
    created = [p for d in targets for p in _created(d)]
    for d in targets:
        d.mkdir(parents=True, exist_ok=True)
    if fcntl is None:  # pragma: no cover
        yield
        return
    try:
        with ExitStack() as held:
            for d in targets:
                for outer in _ancestors(d):
                    if outer not in targets:
                        held.enter_context(_flock(outer, exclusive=False))
                held.enter_context(_flock(d, exclusive=True))
            try:
                yield
            finally:  # still holding: a command that opened a removed lock is refused
                _remove_empty(created, set(targets))
    except CdfbenchError:
        _remove_empty(created, set())
        raise
