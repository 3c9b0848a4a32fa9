"""The package's rooms and the one way imports run between them (docs/decisions.md, L1-L3)."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# Lowest first: a module may import its own room and the rooms before it, never one after.
LAYERS = [
    ("cdfbench.exceptions", "cdfbench._version", "cdfbench.threads", "cdfbench.jit_cache"),
    ("cdfbench.model",),
    ("cdfbench.solvers",),
    ("cdfbench.controllers",),
    ("baselines",),
    ("cdfbench.sim",),
    ("cdfbench.bench",),
    ("cdfbench.report",),
    ("cdfbench.studies",),
    ("cdfbench.cli", "cdfbench.__main__", "cdfbench"),
]
# None: the registry names the baselines as "module:Class" strings it imports on first use
# (controllers.registry.BUILTINS); test_any_module_imports_first checks the orders.
ALLOWED_UPWARD: set[tuple[str, str]] = set()


def layer_of(module: str) -> int:
    best = None
    for index, prefixes in enumerate(LAYERS):
        for prefix in prefixes:
            if module == prefix or module.startswith(prefix + "."):
                if best is None or len(prefix) > best[1]:
                    best = (index, len(prefix))
    assert best is not None, f"{module} is in no layer"
    return best[0]


def modules():
    """(module name, file): a package's lazy names are the imports of its ``__init__.pyi``."""
    for package in ("cdfbench", "baselines"):
        for path in sorted([*(ROOT / package).rglob("*.py"), *(ROOT / package).rglob("*.pyi")]):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            yield name, path


def imports_of(path: Path, name: str):
    """Every project import in the file, at module level or inside a function."""
    package = name if path.stem == "__init__" else name.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                module = f"{base}.{node.module}" if node.module else base
            else:
                module = node.module
            # `from pkg import sub` imports the module pkg.sub where there is one (the
            # callers strip a name that is not a module back to pkg)
            targets = [f"{module}.{alias.name}" for alias in node.names]
        else:
            continue
        for target in targets:
            if target.split(".")[0] in ("cdfbench", "baselines"):
                yield target


@pytest.mark.parametrize("name,path", list(modules()), ids=lambda v: str(v))
def test_imports_run_downwards(name, path):
    own = layer_of(name)
    for target in imports_of(path, name):
        if (name, target.split(".")[0]) in ALLOWED_UPWARD or (name, target) in ALLOWED_UPWARD:
            continue
        if target == "cdfbench" and name != "cdfbench" and own < len(LAYERS) - 1:
            pytest.fail(f"{name} imports the top-level package (import the module itself)")
        above = layer_of(target)
        assert above <= own, f"{name} (layer {own}) imports {target} (layer {above})"


def test_import_cdfbench_loads_nothing_heavy():
    code = (
        "import sys, cdfbench\n"
        "heavy = [m for m in ('matplotlib', 'pandas', 'dask', 'distributed', 'numba',"
        " 'qpsolvers', 'scipy') if m in sys.modules]\n"
        "print(','.join(heavy))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "", f"import cdfbench loaded {out.stdout.strip()}"


def _blas_threads_after_cli_import(env_extra: dict) -> str:
    import os

    code = (
        "import os, sys\n"
        "import cdfbench.__main__\n"
        "assert 'numpy' not in sys.modules, 'the command line loaded numpy on import'\n"
        "print(os.environ['OPENBLAS_NUM_THREADS'], os.environ['MKL_NUM_THREADS'])"
    )
    env = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS")}
    env.update(env_extra)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, check=True)  # fmt: skip
    return out.stdout.strip()


def test_command_line_sets_one_blas_thread_before_numpy_loads():
    """Decision F11: BLAS threads beside the pool's workers and numba's threads slowed the
    default run's small solves many times over; the command line sets one."""
    assert _blas_threads_after_cli_import({}) == "1 1"


def test_command_line_keeps_a_blas_thread_count_the_user_set():
    assert _blas_threads_after_cli_import({"OPENBLAS_NUM_THREADS": "4"}) == "4 1"


def test_public_api_resolves():
    import cdfbench

    for name in cdfbench.__all__:
        assert getattr(cdfbench, name) is not None, name
    assert sorted(dir(cdfbench)) == sorted(set(dir(cdfbench)))
    with pytest.raises(AttributeError, match="not_a_name"):
        cdfbench.not_a_name  # noqa: B018


def test_no_import_cycle():
    """Every project import, lazy ones included, forms a graph without cycles."""
    from graphlib import CycleError, TopologicalSorter

    files = list(modules())
    names = {name for name, _ in files}
    graph: dict[str, set] = {}
    for name, path in files:
        deps = set()
        for target in imports_of(path, name):
            if (name, target.split(".")[0]) in ALLOWED_UPWARD:
                continue
            while target not in names and "." in target:  # `from pkg import name`
                target = target.rpartition(".")[0]
            if target != name:
                deps.add(target)
        graph.setdefault(name, set()).update(deps)
    try:
        tuple(TopologicalSorter(graph).static_order())
    except CycleError as error:
        pytest.fail(f"import cycle: {' -> '.join(error.args[1])}")


@pytest.mark.parametrize(
    "first",
    ["baselines.clf_cbf_qp", "baselines", "cdfbench.controllers.registry", "cdfbench.sim.batch"],
)
def test_any_module_imports_first(first):
    """A module loaded before anything else still loads (the registry names the baselines)."""
    code = f"import {first}; from cdfbench import CONTROLLERS; print(sorted(CONTROLLERS))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "clf_cbf_qp" in out.stdout and "qp_cdf" in out.stdout


def _functions():
    """(module file, function node) of every function of the package and the baselines."""
    for _, path in modules():
        if path.suffix != ".py":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                yield path, node


def _compiled(node) -> bool:
    names = []
    for decorator in node.decorator_list:
        target = decorator.func if isinstance(decorator, ast.Call) else decorator
        names.append(
            target.attr if isinstance(target, ast.Attribute) else getattr(target, "id", "")
        )
    return any(name in ("njit", "jit", "overload", "register_jitable") for name in names)


def test_no_function_is_over_120_lines_and_no_kernel_takes_over_8_arguments():
    """Issue 27's limits: a function a reader can hold (120 lines), a compiled kernel whose
    inputs are records, not 14-22 positional arrays (8 arguments)."""
    long, wide = [], []
    for path, node in _functions():
        where = f"{path.relative_to(ROOT)}:{node.lineno} {node.name}"
        lines = node.end_lineno - node.lineno + 1
        if lines > 120:
            long.append(f"{where} ({lines} lines)")
        arguments = node.args
        count = len(arguments.posonlyargs) + len(arguments.args) + len(arguments.kwonlyargs)
        if _compiled(node) and count > 8:
            wide.append(f"{where} ({count} arguments)")
    assert not long, long
    assert not wide, wide
    assert sum(_compiled(node) for _, node in _functions()) > 50  # the check sees the kernels
