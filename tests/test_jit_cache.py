"""numba's cache is keyed by the sources' hash (decision T2): a compiled function never
runs against a constant or a kernel of another file that has changed since it was cached."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

from cdfbench import jit_cache

ROOT = Path(__file__).resolve().parents[1]

PROBE = """
import numba
from cdfbench._probe_constant import VALUE

@numba.njit(cache=True)
def read():
    return VALUE
"""


def _python(code: str, cwd: Path, numba_dir: Path | None) -> str:
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["PYTHONPATH"] = str(cwd)
    env["XDG_CACHE_HOME"] = str(cwd / "xdg")
    if numba_dir is not None:
        env["NUMBA_CACHE_DIR"] = str(numba_dir)
    out = subprocess.run([sys.executable, "-c", code], cwd=cwd, env=env,
                         capture_output=True, text=True, check=True)  # fmt: skip
    return out.stdout.strip()


def test_a_constant_changed_in_another_file_is_not_read_from_the_cache(tmp_path):
    """The hazard itself: numba checks only the cached function's own file. A tree copied
    with two probe modules: the compiled reader is cached, then the constant's file changes."""
    for package in ("cdfbench", "baselines"):
        shutil.copytree(ROOT / package, tmp_path / package,
                        ignore=shutil.ignore_patterns("__pycache__"))  # fmt: skip
    (tmp_path / "cdfbench" / "_probe_reader.py").write_text(PROBE)
    constant = tmp_path / "cdfbench" / "_probe_constant.py"
    code = "from cdfbench._probe_reader import read; print(read())"
    constant.write_text("VALUE = 1\n")
    assert _python(code, tmp_path, tmp_path / "numba") == "1"
    assert _python(code, tmp_path, tmp_path / "numba") == "1"  # from the cache
    constant.write_text("VALUE = 2\n")
    assert _python(code, tmp_path, tmp_path / "numba") == "2"
    keyed = sorted(p.name for p in (tmp_path / "numba").iterdir())
    assert len(keyed) == 2 and all(name.startswith(jit_cache.PREFIX) for name in keyed)


def test_the_directory_is_keyed_once_and_inherited_by_workers(tmp_path):
    code = (
        "import os, cdfbench, numba.core.config as c\n"
        "print(os.environ['NUMBA_CACHE_DIR']); print(c.CACHE_DIR)"
    )
    keyed = tmp_path / "base" / (jit_cache.PREFIX + jit_cache.code_fingerprint())
    assert _python(code, ROOT, tmp_path / "base").split("\n") == [str(keyed)] * 2
    # a worker started by a cdfbench process inherits the keyed directory: not nested again
    assert _python(code, ROOT, keyed).split("\n") == [str(keyed)] * 2
    # a directory keyed by other sources (a parent that imported another tree): its base
    other = tmp_path / "base" / (jit_cache.PREFIX + "0123456789abcdef")
    assert _python(code, ROOT, other).split("\n") == [str(keyed)] * 2
    # numba loaded before cdfbench reads the keyed directory too
    first = "import numba\n" + code
    assert _python(first, ROOT, tmp_path / "base").split("\n") == [str(keyed)] * 2
    # no NUMBA_CACHE_DIR: the user's cache directory
    default = tmp_path / "xdg" / "cdfbench" / "numba" / keyed.name
    (tmp_path / "xdg").mkdir()
    assert _python(code, tmp_path, None).split("\n") == [str(default)] * 2


def test_old_directories_beyond_the_newest_are_pruned_unless_recent(tmp_path):
    old = time.time() - 2 * jit_cache.IN_USE_SECONDS
    names = [f"{jit_cache.PREFIX}{i:02d}" for i in range(12)]
    for i, name in enumerate(names):
        (tmp_path / name).mkdir()
        stamp = old + i if i < 10 else time.time()  # the last two are in use
        os.utime(tmp_path / name, (stamp, stamp))
    (tmp_path / "other").mkdir()
    keep = tmp_path / "mine"
    jit_cache._prune(tmp_path, keep=keep)
    left = sorted(p.name for p in tmp_path.iterdir())
    # the newest KEEP - 1 others are kept beside this code's own; "other" is not ours
    assert left == sorted([*names[12 - (jit_cache.KEEP - 1) :], "other"])
