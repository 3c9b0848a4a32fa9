"""Which software produced a results file: its versions, kept in ``versions.toml`` beside it.

A committed number is only reproducible with the versions that computed it (the issue on
stable tests found the README's Duffing example moving with the CPU's BLAS kernels), so
every command that writes a results file records, per file, Python, the numerical stack and
every installed QP solver; ``compare``, ``reproduce`` and the report read the record back and
say where it differs from the software running now.
"""

from __future__ import annotations

import os
import platform
import sys
import tomllib
from importlib import metadata
from pathlib import Path

import tomli_w

from cdfbench._version import __version__

FILE_NAME = "versions.toml"
# the stack every number passes through, then the QP solvers qpsolvers can call (their
# distributions' names); a package that is not installed is left out of the record
PACKAGES = ("numpy", "scipy", "numba", "llvmlite", "pandas", "qpsolvers")
SOLVERS = ("piqp", "osqp", "clarabel", "daqp", "quadprog", "proxsuite", "highspy", "scs",
           "ecos", "cvxopt", "qpalm", "kvxopt", "qpax", "gurobipy", "mosek")  # fmt: skip


def _installed(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def running_versions() -> dict[str, str]:
    """The versions of this process: cdfbench, Python, the stack, the solvers, the machine."""
    found = {"cdfbench": __version__, "python": platform.python_version()}
    for name in (*PACKAGES, *SOLVERS):
        version = _installed(name)
        if version is not None:
            found[name] = version
    found["machine"] = f"{platform.system()} {platform.machine()}, {cpu_name()}"
    return found


def cpu_name() -> str:
    """The CPU's model name: LAPACK's and BLAS's kernels, and so last bits, depend on it."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def record(*paths: Path | str, versions: dict[str, str] | None = None) -> None:
    """Note in each file's ``versions.toml`` the versions that just wrote it."""
    versions = running_versions() if versions is None else versions
    by_directory: dict[Path, list[str]] = {}
    for path in map(Path, paths):
        by_directory.setdefault(path.parent, []).append(path.name)
    for directory, names in by_directory.items():
        table = read(directory)
        for name in names:
            table[name] = dict(versions)
        tmp = directory / f".{FILE_NAME}.{os.getpid()}.tmp"
        tmp.write_text(
            "# the software that wrote each results file here (cdfbench/bench/provenance.py)\n"
            + tomli_w.dumps(dict(sorted(table.items())))
        )
        os.replace(tmp, directory / FILE_NAME)


def read(directory: Path | str) -> dict[str, dict[str, str]]:
    """File name -> the versions recorded for it ({} when nothing was recorded)."""
    path = Path(directory) / FILE_NAME
    if not path.is_file():
        return {}
    try:
        table = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError):
        return {}  # a damaged record is reported as a missing one, never trusted
    return {k: {n: str(v) for n, v in t.items()} for k, t in table.items() if isinstance(t, dict)}


def recorded(path: Path | str) -> dict[str, str]:
    """The versions recorded for one file ({} when none were)."""
    path = Path(path)
    return read(path.parent).get(path.name, {})


def differences(a: dict[str, str], b: dict[str, str]) -> list[str]:
    """'numpy 2.4.5 -> 2.4.6' for every component whose version differs (or is missing)."""
    return [
        f"{name} {a.get(name, 'absent')} -> {b.get(name, 'absent')}"
        for name in sorted(set(a) | set(b), key=_order)
        if a.get(name) != b.get(name)
    ]


def _order(name: str) -> tuple[int, str]:
    known = ["cdfbench", "python", *PACKAGES, *SOLVERS, "machine"]
    return (known.index(name), name) if name in known else (len(known), name)


def summary(versions: dict[str, str]) -> str:
    """One line: 'Python 3.11.7, numpy 2.4.6, ...' in a fixed order."""
    names = sorted(versions, key=_order)
    return ", ".join(
        f"Python {versions[n]}" if n == "python" else f"{n} {versions[n]}"
        for n in names
        if n != "machine"
    ) + (f" ({versions['machine']})" if "machine" in versions else "")


def warn_if_different(path: Path | str, label: str | None = None) -> list[str]:
    """Say on stderr how the software that wrote ``path`` differs from the running one."""
    path = Path(path)
    was = recorded(path)
    label = label or str(path)
    if not was:
        print(f"cdfbench: warning: {label} records no versions (written before they were "
              "recorded, or moved without its versions.toml)", file=sys.stderr)  # fmt: skip
        return ["unrecorded"]
    changed = differences(was, running_versions())
    if changed:
        print(f"cdfbench: warning: {label} was written with other software than runs now "
              f"({'; '.join(changed)}); its numbers may differ for that reason "
              "(constraints.txt pins the committed results' versions)",
              file=sys.stderr)  # fmt: skip
    return changed
