"""Mutation testing of the core with a curated list (``mutants.toml``): the numba-compiled
kernels, which mutmut does not mutate, and the Python core.

Each mutant of ``mutants.toml`` is applied to a fresh copy of the working tree and
the tests it names run there, with an empty numba cache (a compiled caller keeps a stale
copy of a changed callee, so a shared cache would hide mutants). A mutant is killed when
its tests fail; first the unmutated copy must pass the same tests.

    python tests/mutation/run_mutants.py [--jobs 2] [--only ID,...] [--out FILE]

The score is killed / (mutants - equivalent ones). Exit status 0 when every mutant not
marked equivalent is killed, 1 when some survive, 2 on a broken setup.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
MUTANTS = Path(__file__).with_name("mutants.toml")
TIMEOUT = 900  # seconds per mutant: compiling every kernel and running its tests


def tree_files() -> list[str]:
    out = subprocess.run(
        ["git", "ls-files", "--cached", "--others", "--exclude-standard"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    )
    return [f for f in out.stdout.splitlines() if (ROOT / f).is_file()]


def copy_tree(dest: Path, files: list[str]) -> None:
    for name in files:
        target = dest / name
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / name, target)


def apply(dest: Path, mutant: dict) -> None:
    path = dest / mutant["file"]
    text = path.read_text()
    count = text.count(mutant["find"])
    if count != 1:
        raise SystemExit(f"{mutant['id']}: `find` occurs {count} times in {mutant['file']}")
    path.write_text(text.replace(mutant["find"], mutant["replace"]))


ASSERTION_MARKS = ("AssertionError", " - assert ", " - Failed: ")  # what a failing check prints


def run_tests(mutant: dict | None, tests: list[str], files: list[str]) -> tuple[str, float, str]:
    """(killed | crashed | survived | passed | failed | timeout, seconds, evidence): the
    evidence is pytest's first FAILED line (which test, which error) or its closing line.
    A mutant is killed only when a check fails (an assertion, ``pytest.fail``, a missing
    ``raises``); an exception of another kind (a numba typing error, a crash) is "crashed",
    which does not count as killed: it tells nothing about the tests."""
    with tempfile.TemporaryDirectory(prefix="cdfbench-mutant-") as tmp:
        dest = Path(tmp) / "tree"
        copy_tree(dest, files)
        if mutant is not None:
            apply(dest, mutant)
        env = {**os.environ, "NUMBA_CACHE_DIR": str(Path(tmp) / "numba"), "PYTHONPATH": str(dest)}
        env["COLUMNS"] = "250"  # pytest cuts its summary lines to the terminal width
        env["CDFBENCH_NO_WARM"] = "1"  # no background compile beside the mutant's tests
        command = [
            sys.executable,
            "-m",
            "pytest",
            "-x",
            "-q",
            "-p",
            "no:cacheprovider",
            "-n",
            "0",
            *tests,
        ]  # one process: the runner spreads the mutants itself
        start = time.perf_counter()
        try:
            done = subprocess.run(
                command, cwd=dest, env=env, capture_output=True, text=True, timeout=TIMEOUT
            )
        except subprocess.TimeoutExpired:
            return "timeout", time.perf_counter() - start, ""
        seconds = time.perf_counter() - start
        lines = [line for line in done.stdout.splitlines() if line.strip()]
        failed = [line for line in lines if line.startswith(("FAILED", "ERROR"))]
        last = (failed or lines or [done.stderr.strip()[-200:]])[0 if failed else -1]
        if done.returncode == 0:
            return ("survived" if mutant else "passed"), seconds, last
        if done.returncode == 1 and mutant is None:
            return "failed", seconds, last
        if done.returncode == 1 and failed and any(mark in failed[0] for mark in ASSERTION_MARKS):
            return "killed", seconds, last
        if done.returncode == 1:
            return "crashed", seconds, last
        return f"error (pytest exit {done.returncode})", seconds, last


def check_imports_copy(files: list[str]) -> None:
    """Every module of the copy is imported from the copy, not from the editable install
    (a file missing from the copy would otherwise load from the working tree)."""
    code = (
        "import importlib, pkgutil, sys\n"
        "import cdfbench, baselines\n"
        "root = sys.argv[1]\n"
        "for package in (cdfbench, baselines):\n"
        "    for info in pkgutil.walk_packages(package.__path__, package.__name__ + '.'):\n"
        "        module = importlib.import_module(info.name)\n"
        "        assert module.__file__.startswith(root), (info.name, module.__file__)\n"
        "    assert package.__file__.startswith(root), package.__file__\n"
    )
    with tempfile.TemporaryDirectory() as tmp:
        dest = Path(tmp) / "tree"
        copy_tree(dest, files)
        env = {**os.environ, "PYTHONPATH": str(dest), "NUMBA_CACHE_DIR": str(Path(tmp) / "nb")}
        out = subprocess.run(
            [sys.executable, "-c", code, str(dest)], cwd=dest, env=env, capture_output=True,
            text=True,
        )  # fmt: skip
        if out.returncode != 0:
            raise SystemExit(f"the copy is not what is imported: {out.stderr.strip()[-400:]}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--only", help="comma-separated mutant ids")
    parser.add_argument("--out", help="also write the markdown table to this file")
    args = parser.parse_args(argv)
    mutants = tomllib.loads(MUTANTS.read_text())["mutant"]
    if args.only:
        wanted = set(args.only.split(","))
        mutants = [m for m in mutants if m["id"] in wanted]
        if missing := wanted - {m["id"] for m in mutants}:
            print(f"unknown mutant ids: {sorted(missing)}", file=sys.stderr)
            return 2
    files = tree_files()
    check_imports_copy(files)
    for mutant in mutants:  # every find string must be there before anything runs
        text = (ROOT / mutant["file"]).read_text()
        if text.count(mutant["find"]) != 1:
            print(f"{mutant['id']}: `find` is not unique in {mutant['file']}", file=sys.stderr)
            return 2
    tests = sorted({t for m in mutants for t in m["tests"]})
    status, seconds, last = run_tests(None, tests, files)
    print(f"unmutated tree: {status} in {seconds:.0f} s ({last})", file=sys.stderr)
    if status != "passed":
        return 2

    def one(mutant):
        result = run_tests(mutant, mutant["tests"], files)
        print(f"{mutant['id']}: {result[0]} in {result[1]:.0f} s", file=sys.stderr)
        return mutant, result

    with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        results = list(pool.map(one, mutants))
    killed = sum(result[0] == "killed" for _, result in results)
    equivalent = sum(result[0] == "survived" and "equivalent" in m for m, result in results)
    scored = len(results) - equivalent
    lines = [
        f"Mutants killed: {killed} of {scored} ({killed / max(scored, 1):.1%}); "
        f"{equivalent} more survived as equivalent (reasons below)",
        "",
        "| mutant | file | outcome | seconds | evidence |",
        "|---|---|---|---|---|",
    ]
    for mutant, (outcome, secs, evidence) in results:
        if outcome == "survived" and "equivalent" in mutant:
            outcome, evidence = "equivalent", mutant["equivalent"]
        evidence = evidence.replace("|", "\\|")[:200]
        lines.append(
            f"| {mutant['id']} | `{mutant['file']}` | {outcome} | {secs:.0f} | {evidence} |"
        )
    text = "\n".join(lines)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")
    return 0 if killed == scored else 1


if __name__ == "__main__":
    sys.exit(main())
