"""numba's on-disk cache in a directory named by the hash of the sources (decision T2).

numba invalidates a cached function only when its own file changes. A compiled function
that calls a kernel or reads a constant of another file keeps running the old code after
that file changes: a checkout updated over a warm cache gave wrong Duffing runs that way.
Keying the whole cache by the sources' hash makes such a mix impossible; any edit compiles
afresh. This module imports nothing heavy: ``cdfbench/__init__.py`` calls it before any
module of the package defines a compiled function, and worker processes inherit the
directory through the environment.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

PREFIX = "cdfbench-"
KEEP = 8  # the newest cache directories kept under the base (about 17 MB each)
IN_USE_SECONDS = 24 * 3600  # a directory touched this recently may be in use: never pruned

_fingerprint: str | None = None


def code_fingerprint() -> str:
    """A hash of the package's and the baselines' sources: a stored piece or a compiled
    function is reused only by the code that made it (a version number does not change
    between commits). Taken once per process, so a file edited during a study does not
    split it between two codes."""
    global _fingerprint
    if _fingerprint is None:
        root = Path(__file__).resolve().parents[1]
        digest = hashlib.sha256()
        for package in ("cdfbench", "baselines"):
            for path in sorted((root / package).rglob("*.py")):
                try:  # an editor's lock file (.#x.py) is a dangling link; a file may go
                    content = path.read_bytes() if path.is_file() else None
                except OSError:
                    content = None
                if content is not None:
                    digest.update(path.relative_to(root).as_posix().encode())
                    digest.update(content)
        _fingerprint = digest.hexdigest()[:16]
    return _fingerprint


def default_base() -> Path:
    try:
        cache_home = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    except RuntimeError:  # no home directory
        return _temporary_base()
    return Path(cache_home) / "cdfbench" / "numba"


def use_keyed_cache() -> Path:
    """Point ``NUMBA_CACHE_DIR`` at ``<base>/cdfbench-<fingerprint>``. The base is the
    user's ``NUMBA_CACHE_DIR`` if set, else the user's cache directory; a value that is
    already this code's directory (a worker started by a cdfbench process) is kept, one
    keyed by other sources gives its base."""
    directory_name = PREFIX + code_fingerprint()
    current = os.environ.get("NUMBA_CACHE_DIR")
    if current and Path(current).name == directory_name:
        _touch(Path(current))
        return Path(current)
    if current and Path(current).name.startswith(PREFIX):  # another code's: its base
        current = str(Path(current).parent)
    for base in (Path(current) if current else default_base(), _temporary_base()):
        directory = base / directory_name
        try:
            directory.mkdir(parents=True, exist_ok=True)
            os.utime(directory)
        except OSError:
            continue  # unwritable: numba would fall back to the unkeyed __pycache__
        _prune(base, keep=directory)
        break
    os.environ["NUMBA_CACHE_DIR"] = str(directory)
    if "numba" in sys.modules:  # loaded before cdfbench: its config read the old value
        sys.modules["numba"].core.config.reload_config()
    return directory


def _temporary_base() -> Path:
    """The user's own directory under the temporary one (a name shared by every user would
    let one user's cache files be loaded by another's process)."""
    user = os.getuid() if hasattr(os, "getuid") else os.environ.get("USERNAME", "user")
    return Path(tempfile.gettempdir()) / f"cdfbench-numba-{user}"


def _touch(directory: Path) -> None:
    """Mark ``directory`` as in use (a worker's import too), so no prune takes it."""
    try:
        os.utime(directory)
    except OSError:
        pass


def _prune(base: Path, keep: Path) -> None:
    """Remove the oldest of this base's cache directories beyond the newest ``KEEP``,
    but none touched within a day (another checkout may be running with it)."""
    stamps = []
    for path in base.glob(PREFIX + "*"):
        try:
            if path.is_dir() and path != keep:
                stamps.append((path.stat().st_mtime, path))
        except OSError:
            pass  # another process pruned it first
    stamps.sort(reverse=True)
    for mtime, old in stamps[KEEP - 1 :]:
        if time.time() - mtime > IN_USE_SECONDS:
            shutil.rmtree(old, ignore_errors=True)
