"""Every bad input cdfbench has been tried on, driven through the command line.

Each case runs ``python -m cdfbench ...`` as a process of its own in a fresh directory
(scenario files are written there and checked with ``check-scenario``), forked from a warm
interpreter (``tests/cli_forker.py``) where the platform forks, and records the exit status
and what it printed on stderr. ``python tests/error_cases.py > docs/errors.md`` writes the
catalogue; ``tests/test_errors_doc.py`` checks every case (exit 2, one message, no
traceback) and that the document is current.
"""

from __future__ import annotations

import copy
import json
import os
import re
import subprocess
import sys
import tempfile
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path

import tomli_w

sys.path.insert(0, str(Path(__file__).parent))

from test_scenario_files import CASES as FILE_CASES  # noqa: E402
from test_scenario_files import mutate  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE = (ROOT / "examples" / "dubins_three_obstacles.toml").read_text()


@dataclass(frozen=True)
class Case:
    """A command line, the files it needs, and a phrase its message must contain."""

    description: str
    argv: tuple[str, ...]
    expected: str
    files: dict = field(default_factory=dict)  # name -> text (str) or bytes
    setup: tuple[tuple[str, ...], ...] = ()  # commands run first (must succeed)


def _toml(data) -> str:
    return tomli_w.dumps(data)


def _committed_rows(count: int) -> str:
    """The header and the first ``count`` rows of the committed results file."""
    lines = (ROOT / "results" / "results.csv").read_text().splitlines(keepends=True)
    return "".join(lines[: count + 1])


def _example(old: str, new: str) -> str:
    assert old in EXAMPLE, old
    return EXAMPLE.replace(old, new)


def _describe(path, value):
    key = ".".join(str(p) for p in path)
    return f"`{key}` removed" if value is KeyError else f"`{key} = {value!r}`"


def _file_case(description, text, expected) -> Case:
    return Case(f"scenario file: {description}", ("check-scenario", "s.toml"), expected,
                {"s.toml": text})  # fmt: skip


SCENARIO_CASES = [
    _file_case(_describe(path, value), _toml(copy.deepcopy(mutate(path, value))), expected)
    for path, value, expected in FILE_CASES
] + [
    _file_case("not TOML", "name = [unclosed\n", "is not valid TOML"),
    _file_case(
        "`[controllers.qp_cdf] P = [[1.0, 0.0]]` (1 x 2)",
        _example("alpha = 0.2", "alpha = 0.2\nP = [[1.0, 0.0]]"),
        "controllers.qp_cdf: a parameter is malformed: P must be (2, 2), got (1, 2)",
    ),  # fmt: skip
    _file_case(
        '`[controllers.qp_cdf] solver_settings = "x"`',
        _example("alpha = 0.2", 'alpha = 0.2\nsolver_settings = "x"'),
        "controllers.qp_cdf: a parameter is malformed",
    ),  # fmt: skip
    _file_case(
        '`[controllers.clf_cbf_qp] u_max = "big"`',
        _example("gamma = 0.5", 'gamma = 0.5\nu_max = "big"'),
        "controllers.clf_cbf_qp: a parameter is malformed",
    ),  # fmt: skip
    _file_case(
        "`name` of 5,000 characters (it crashed the report)",
        _example('name = "dubins_three_obstacles"', f'name = "{"x" * 5000}"'),
        "a scenario's name must be 1-100 letters",
    ),  # fmt: skip
    _file_case(
        "several problems at once",
        'schema_version = 1\nname = ""\n',
        "name must be a non-empty string",
    ),  # fmt: skip
    _file_case("not UTF-8", b'schema_version = 1\nname = "\xff"\n', "is not UTF-8 text"),
    _file_case(
        "`[controllers.qp_cdf] alpah = 0.2`",
        _example("alpha = 0.2", "alpah = 0.2"),
        "unknown parameter 'alpah' (did you mean 'alpha'?)",
    ),  # fmt: skip
    _file_case(
        "`[controllers.qp_cdf] alpha = -1`",
        _example("alpha = 0.2", "alpha = -1"),
        "alpha must be a number > 0, got -1",
    ),  # fmt: skip
    _file_case(
        '`[controllers.clf_cbf_qp] gamma = "fast"`',
        _example("gamma = 0.5", 'gamma = "fast"'),
        "gamma must be a number > 0, got 'fast'",
    ),  # fmt: skip
    _file_case(
        '`[heading] speed = "fast"`',
        _example('speed = "aligned"', 'speed = "fast"'),
        "speed must be one of ['aligned', 'paper']",
    ),  # fmt: skip
    _file_case(
        "`[heading] k = -1`", _example("k = 10.0", "k = -1.0"), "heading: k must be a number > 0"
    ),  # fmt: skip
    _file_case(
        "`[heading] guard_gain = 500` (>= 1 / dt)",
        _example('speed = "aligned"', 'speed = "aligned"\nguard_gain = 500.0'),
        "guard_gain must be < 1 / (control step) = 100",
    ),  # fmt: skip
    _file_case(
        "`[[obstacles]] motion` of an unknown kind",
        _example("sensing_radius = 2.0", 'sensing_radius = 2.0\nmotion = { kind = "teleport" }'),
        "obstacles[0].motion kind must be one of constant_velocity, waypoints, sinusoid",
    ),  # fmt: skip
    _file_case(
        "`[[obstacles]] motion` with a NaN velocity",
        _example(
            "sensing_radius = 2.0",
            'sensing_radius = 2.0\nmotion = { kind = "constant_velocity", velocity = [nan, 0.0] }',
        ),
        "obstacles[0].motion velocity must be 2 finite numbers",
    ),  # fmt: skip
    _file_case(
        "`body_radius = -0.1`",
        _example("body_radius = 0.1", "body_radius = -0.1"),
        "body_radius must be >= 0",
    ),  # fmt: skip
    _file_case(
        "`body_radius = 2.0` (a start inside a grown obstacle)",
        _example("body_radius = 0.1", "body_radius = 2.0"),
        "is inside obstacles[0] grown by the body radius",
    ),  # fmt: skip
    _file_case(
        '`handover_radius = "near"`',
        _example("handover_radius = 0.05", 'handover_radius = "near"'),
        "handover_radius must be a number",
    ),  # fmt: skip
    _file_case(
        "`dt = 1e-9` (2.5e10 steps)", _example("dt = 0.01", "dt = 1e-9"), "over the per-run limit"
    ),  # fmt: skip
    _file_case(
        "`dt = 1e-5` (2.5e6 steps: about 1.4 GB kept by one run)",
        _example("dt = 0.01", "dt = 1e-5"),
        "2.5e+06 steps is over the per-run limit of 2e+06",
    ),
    _file_case(
        "`heading.speeed`",
        _example('speed = "aligned"', 'speeed = "aligned"'),
        "heading.speeed is not a known key",
    ),  # fmt: skip
    _file_case(
        "`[generator]` with an unknown suite",
        'schema_version = 1\nname = "g"\n[generator]\nsuite = "poison_forest"\n',
        "did you mean 'poisson_forest'",
    ),  # fmt: skip
    _file_case(
        "`[generator]` and `target` both",
        'schema_version = 1\nname = "g"\ntarget = [1.0, 0.0]\n[generator]\nsuite = "corridor"\n',
        "target is set by [generator]",
    ),  # fmt: skip
    _file_case(
        "`[generator]` with an option its suite lacks",
        'schema_version = 1\nname = "g"\n[generator]\nsuite = "corridor"\nwid = 2.0\n',
        "generator.wid is not a known key",
    ),  # fmt: skip
    _file_case(
        "`system.max_steer = 2.0` (the bicycle's limit past pi/2)",
        'schema_version = 1\nname = "b"\ntarget = [10.0, 0.0]\ninitial_states = [[0.0, 0.0, 0.0, '
        '0.0]]\n[system]\nname = "bicycle"\nmax_steer = 2.0\n',
        "bicycle max_steer must be in (0, pi/2)",
    ),  # fmt: skip
]

GOOD = {"good.toml": EXAMPLE}
OLD_RESULTS = {"o/results/results.csv": "run_id,status\nabc,reached\n"}
# a quick grid, without the study: what these cases need is a results directory (the
# study would add minutes on a slow machine)
QUICK = ("run", "--quick", "--out", "o", "--no-progress", "--no-accuracy", "--no-study")

CLI_CASES = [
    Case(
        "`run --suite dufing`", ("run", "--suite", "dufing", "--out", "o"), "Did you mean 'duffing'"
    ),
    Case(
        "`run --controllers qp_cfd`",
        ("run", "--controllers", "qp_cfd", "--out", "o"),
        "Did you mean 'qp_cdf'",
    ),  # fmt: skip
    Case(
        "`run --controllers ,` (empty)",
        ("run", "--controllers", ",", "--out", "o"),
        "expected one or more comma-separated names",
    ),  # fmt: skip
    Case(
        "`run --solvers piqq`", ("run", "--solvers", "piqq", "--out", "o"), "solver 'piqq' not in"
    ),
    Case(
        "`run --solvers scs` (not installed)",
        ("run", "--solvers", "scs", "--out", "o"),
        "pip install 'qpsolvers[scs]'",
    ),  # fmt: skip
    Case(
        "`run --settings precise`",
        ("run", "--settings", "precise", "--out", "o"),
        "settings preset 'precise' not in",
    ),  # fmt: skip
    Case(
        "`run --scenario missing.toml`",
        ("run", "--scenario", "missing.toml", "--out", "o"),
        "cannot be read",
    ),  # fmt: skip
    Case(
        "`run --scenario DIR` (a directory)",
        ("run", "--scenario", ".", "--out", "o"),
        "is a directory, not a scenario file",
    ),  # fmt: skip
    Case(
        "`run --scenario` with a bad controller parameter",
        ("run", "--scenario", "bad.toml", "--out", "o"),
        "unknown parameter 'alpah'",
        {"bad.toml": _example("alpha = 0.2", "alpah = 0.2")},
    ),  # fmt: skip
    Case("`run --jobs 0`", ("run", "--jobs", "0"), "argument --jobs: must be a whole number >= 1"),
    Case(
        "`run --solvers cdf_exact --controllers clf_cbf_qp` (no run in the grid)",
        (
            "run",
            "--suite",
            "dubins",
            "--solvers",
            "cdf_exact",
            "--controllers",
            "clf_cbf_qp",
            "--out",
            "o",
        ),
        "clf_cbf_qp takes none of the solvers asked (cdf_exact)",
    ),  # fmt: skip
    Case(
        "`sweep --param alpha=-1` (a value the controller refuses)",
        ("sweep", "--suite", "duffing", "--param", "alpha=-1", "--out", "o", "--jobs", "1"),
        "--param alpha=-1: qp_cdf: alpha must be a number > 0, got -1",
    ),
    Case(
        "`sweep --param beta=1,nan`",
        ("sweep", "--suite", "duffing", "--param", "beta=1,nan", "--out", "o", "--jobs", "1"),
        "--param beta=nan: qp_cdf: beta must be a number > 0",
    ),
    Case("`run --fields 0`", ("run", "--fields", "0"), "argument --fields: must be a whole number"),
    Case("`run --starts -1`", ("run", "--starts", "-1"), "argument --starts: must be a whole"),
    Case("`run --seeds 5:2` (reversed)", ("run", "--seeds", "5:2"), "start < stop"),
    Case("`run --seeds abc`", ("run", "--seeds", "abc"), "seeds must look like 3, 0:10"),
    Case(
        "`run --study-starts 0`", ("run", "--study-starts", "0"), "expected a count >= 1 or 'all'"
    ),
    Case("`run --executor spark`", ("run", "--executor", "spark"), "invalid choice: 'spark'"),
    Case(
        "`run --scheduler` unreachable",
        ("run", "--quick", "--scheduler", "tcp://127.0.0.1:9", "--out", "o", "--no-accuracy"),
        "cannot reach the Dask scheduler at tcp://127.0.0.1:9 within 5 s",
    ),  # fmt: skip
    Case("`run --out FILE`", ("run", "--out", "good.toml"), "is a file; give a directory", GOOD),
    Case("`run --out` unwritable", ("run", "--out", "/proc/cdfbench"), "cannot write in /proc"),
    Case(
        "`run` into results of another version",
        QUICK,
        "is not a results file of this cdfbench version",
        OLD_RESULTS,
    ),  # fmt: skip
    Case(
        "`run` into results of a changed scenario",
        QUICK,
        "from a changed scenario",
        setup=(
            QUICK,
            (
                "-c",
                "import pandas as p; f = p.read_csv('o/results/results.csv'); "
                "f['scenario_hash'] = 'x'; f.to_csv('o/results/results.csv', "
                "index=False)",
            ),
        ),
    ),  # fmt: skip
    Case("`run --bogus`", ("run", "--bogus"), "unrecognized arguments: --bogus"),
    Case("`report` of a missing results file", ("report", "none.csv"), "no such results file"),
    Case("`report DIR` without results", ("report", "."), "a directory without results.csv"),
    Case(
        "`report` of a foreign CSV",
        ("report", "r.csv"),
        "is not a results file of this cdfbench version",
        {"r.csv": "a,b\n1,2\n"},
    ),  # fmt: skip
    Case("`report` of an empty file", ("report", "r.csv"), "holds no runs", {"r.csv": ""}),
    Case(
        "`report` of a row with an unknown status (issue 30: counted as a failure, silently)",
        ("report", "r.csv"),
        "is damaged: its row 1 has status 'banana'",
        {"r.csv": _committed_rows(1).replace(",reached,", ",banana,", 1)},
    ),  # fmt: skip
    Case(
        "`report` of a non-UTF-8 file",
        ("report", "r.csv"),
        "not UTF-8 text",
        {"r.csv": b"\xff\xfe\x00"},
    ),  # fmt: skip
    Case("`report --out FILE`", ("report", "r.csv", "--out", "good.toml"), "is a file", GOOD),
    Case("`list bogus`", ("list", "bogus"), "invalid choice: 'bogus'"),
    Case(
        "`check-scenario` of a file with several problems",
        ("check-scenario", "b.toml"),
        "system is missing",
        {"b.toml": 'schema_version = 1\nname = "b"\n'},
    ),  # fmt: skip
    Case("`check-scenario` of a missing file", ("check-scenario", "none.toml"), "cannot be read"),
    Case(
        "`check-scenario` goes on after a bad file",
        ("check-scenario", "c.toml", "good.toml"),
        "is not UTF-8 text",
        {"c.toml": b"\xff", **GOOD},
    ),  # fmt: skip
    Case(
        "`check-scenario` with no file", ("check-scenario",), "the following arguments are required"
    ),
    Case(
        "`paper --solver piqq`", ("paper", "--solver", "piqq", "--out", "f"), "solver 'piqq' not in"
    ),
    Case("`paper --out FILE`", ("paper", "--out", "good.toml"), "is a file", GOOD),
    Case("`basins --resolution 0`", ("basins", "--resolution", "0"), "must be a whole number >= 2"),
    Case(
        "`basins --resolution 100000` (issue 30: a traceback out of memory)",
        ("basins", "--resolution", "100000"),
        "must be at most 1,000",
    ),  # fmt: skip
    Case(
        "`run --seeds 0:1000000000` (issue 30: killed for memory)",
        ("run", "--seeds", "0:1000000000"),
        "at most 10,000 seeds",
    ),  # fmt: skip
    Case(
        "`run --fields 99999999` (issue 30: minutes of silence)",
        ("run", "--fields", "99999999"),
        "must be at most 10,000",
    ),  # fmt: skip
    Case(
        "`basins --suite bogus`",
        ("basins", "--suite", "bogus", "--out", "o"),
        "suite 'bogus' not in",
    ),
    Case(
        "`basins --controllers bogus`",
        (
            "basins",
            "--suite",
            "dubins",
            "--controllers",
            "bogus",
            "--resolution",
            "2",
            "--out",
            "o",
        ),
        "controller 'bogus' not in",
    ),  # fmt: skip
    Case("`basins --headings sideways`", ("basins", "--headings", "sideways"), "invalid choice"),
    Case(
        "`basins --scenario missing.toml`",
        ("basins", "--scenario", "none.toml", "--out", "o"),
        "cannot be read",
    ),  # fmt: skip
    Case("`frames --fields 0`", ("frames", "--fields", "0"), "must be a whole number >= 1"),
    Case("`frames --starts abc`", ("frames", "--starts", "abc"), "must be a whole number >= 1"),
    Case("`frames --out FILE`", ("frames", "--out", "good.toml"), "is a file", GOOD),
    Case(
        "`sweep --param beta` (no values)",
        ("sweep", "--param", "beta"),
        "--param must look like name=v1,v2,...",
    ),  # fmt: skip
    Case(
        "`sweep --param alpah=0.1`",
        ("sweep", "--param", "alpah=0.1", "--out", "o"),
        "qp_cdf has no parameter 'alpah' (did you mean 'alpha'?)",
    ),  # fmt: skip
    Case(
        "`sweep --controller bogus`",
        ("sweep", "--controller", "bogus", "--param", "k=1"),
        "controller 'bogus' not in",
    ),  # fmt: skip
    Case(
        "`sweep` over three parameters",
        ("sweep", "--param", "beta=0.1", "--param", "eps=0.001", "--param", "eta=0.1"),
        "sweep over one or two parameters",
    ),  # fmt: skip
    Case(
        "`sweep --suite bogus`",
        ("sweep", "--suite", "bogus", "--param", "beta=0.1", "--out", "o"),
        "suite 'bogus' not in",
    ),  # fmt: skip
    Case("`sweep` without --param", ("sweep",), "the following arguments are required: --param"),
    Case(
        "`robustness --param noise=0.1`",
        ("robustness", "--param", "noise=0.1"),
        "robustness has no parameter 'noise'",
    ),  # fmt: skip
    Case(
        "`robustness --param measurement_noise.sigma=abc`",
        ("robustness", "--param", "measurement_noise.sigma=abc"),
        "measurement_noise.sigma takes numbers, got 'abc'",
    ),  # fmt: skip
    Case(
        "`robustness` over three parameters",
        (
            "robustness",
            "--param",
            "dt=0.01",
            "--param",
            "control_period=0.1",
            "--param",
            "control_delay=0.1",
        ),
        "robustness sweeps one or two parameters at a time",
    ),  # fmt: skip
    Case(
        "`robustness` with two noise parameters",
        (
            "robustness",
            "--param",
            "measurement_noise.sigma=0.1",
            "--param",
            "measurement_noise.bound=0.1",
        ),
        "set the same perturbation: sweep one",
    ),  # fmt: skip
    Case(
        "`robustness --param integrator=heun`",
        ("robustness", "--param", "integrator=heun"),
        "integrator must be 'euler' or 'rk4', got 'heun'",
    ),  # fmt: skip
    Case(
        "`robustness --param control_period=0.015` (not a multiple of dt)",
        (
            "robustness",
            "--fields",
            "1",
            "--starts",
            "2",
            "--out",
            "o",
            "--param",
            "control_period=0.015",
        ),
        "control_period = 0.015 s is not a whole number of steps dt = 0.01 s",
    ),  # fmt: skip
    Case(
        "`robustness --param model_error.damping=2` on the single integrator",
        (
            "robustness",
            "--fields",
            "1",
            "--starts",
            "2",
            "--out",
            "o",
            "--param",
            "model_error.damping=2",
        ),
        "single_integrator has no damping",
    ),  # fmt: skip
    Case(
        "`robustness --param dt=0.01,0.010` (a repeated level)",
        ("robustness", "--param", "dt=0.01,0.010"),
        "dt repeats a value",
    ),  # fmt: skip
    Case(
        "`robustness --suite dubins --param control_period=0.1` (beyond the car's guard)",
        (
            "robustness",
            "--suite",
            "dubins",
            "--fields",
            "1",
            "--starts",
            "2",
            "--out",
            "o",
            "--param",
            "control_period=0.1",
        ),
        "control_period = 0.1: qp_cdf: heading: guard_gain must be < 1 / (control step) = 10",
    ),  # fmt: skip
    Case(
        "`robustness --param control_delay=0,1e9` (past the horizon)",
        (
            "robustness",
            "--fields",
            "1",
            "--starts",
            "2",
            "--out",
            "o",
            "--param",
            "control_delay=0,1e9",
        ),
        "control_delay = 1e+09 s is over the horizon",
    ),  # fmt: skip
    Case(
        "`scene-classes --classes u_trp`",
        ("scene-classes", "--classes", "u_trp", "--out", "o"),
        "no scene class 'u_trp' (did you mean 'u_trap'?)",
    ),  # fmt: skip
    Case(
        "`scene-classes --controllers bogus`",
        ("scene-classes", "--controllers", "bogus", "--out", "o"),
        "controller 'bogus' not in",
    ),  # fmt: skip
    Case(
        "`scene-classes --fields 0`",
        ("scene-classes", "--fields", "0"),
        "must be a whole number >= 1",
    ),  # fmt: skip
    Case(
        "`scene-classes --classes crossing` (a moving class)",
        ("scene-classes", "--classes", "crossing", "--out", "o"),
        "python -m cdfbench dynamic runs it",
    ),  # fmt: skip
    Case(
        "`dynamic --classes crossin`",
        ("dynamic", "--classes", "crossin", "--out", "o"),
        "no moving scene class 'crossin' (did you mean 'crossing'?)",
    ),  # fmt: skip
    Case(
        "`dynamic --speeds 0,nan`",
        ("dynamic", "--speeds", "0,nan"),
        "each speed must be a number in 0..4",
    ),  # fmt: skip
    Case(
        "`dynamic --speeds 1,1`",
        ("dynamic", "--speeds", "1,1"),
        "expected distinct comma-separated speeds",
    ),  # fmt: skip
    Case(
        "`dynamic --swap-agents 1,4`",
        ("dynamic", "--swap-agents", "1,4"),
        "expected comma-separated agent counts in 2..16",
    ),  # fmt: skip
    Case(
        "`dynamic --controllers bogus`",
        ("dynamic", "--controllers", "bogus", "--out", "o"),
        "controller 'bogus' not in",
    ),  # fmt: skip
    Case("`scaling --dims 2,11`", ("scaling", "--dims", "2,11"), "expected dimensions in 2..10"),
    Case(
        "`scaling --controllers bogus`",
        ("scaling", "--controllers", "bogus", "--dims", "2", "--out", "o"),
        "controller 'bogus' not in",
    ),  # fmt: skip
    Case(
        "`robustness --suite bogus`",
        ("robustness", "--suite", "bogus", "--out", "o"),
        "robustness has no suite 'bogus'",
    ),  # fmt: skip
    Case(
        "`robustness --controllers bogus`",
        ("robustness", "--controllers", "bogus", "--out", "o"),
        "controller 'bogus' not in",
    ),  # fmt: skip
    Case(
        "`robustness --tuned missing.toml`",
        ("robustness", "--tuned", "missing.toml"),
        "'missing.toml': no such file",
    ),  # fmt: skip
    Case(
        "`robustness --tuned FILE --defaults`",
        ("robustness", "--tuned", "good.toml", "--defaults"),
        "not allowed with argument",
        GOOD,
    ),  # fmt: skip
    Case(
        "`robustness --tuned` a file that is not TOML",
        ("robustness", "--fields", "1", "--starts", "2", "--out", "o", "--tuned", "bad.toml"),
        "bad.toml: not a tuned-parameters file",
        {"bad.toml": "[single_integrator\n"},
    ),  # fmt: skip
    Case(
        "`run --out o` where `o/results` is a file",
        ("run", "--suite", "duffing", "--out", "o"),
        "holds a file named 'results' where its results directory goes",
        {"o/results": "not a directory\n"},
    ),  # fmt: skip
    Case("`compare` of missing directories", ("compare", "a", "b"), "a: no results/results.csv"),
    Case(
        "`compare` of a run whose results file is empty",
        ("compare", "a", "b"),
        "a/results/results.csv is empty",
        {"a/results/results.csv": "", "b/results/results.csv": _committed_rows(2)},
    ),  # fmt: skip
    Case(
        "`compare` of a run whose results file has a row cut mid-file",
        ("compare", "a", "b"),
        "is damaged: its row 1 has not the",
        {
            "a/results/results.csv": _committed_rows(2).split("\n")[0]
            + "\n"
            + _committed_rows(2).split("\n")[1][:60]
            + "\n"
            + _committed_rows(2).split("\n")[2]
            + "\n",
            "b/results/results.csv": _committed_rows(2),
        },
    ),  # fmt: skip
    Case(
        "`compare` with one argument", ("compare", "a"), "the following arguments are required: b"
    ),
    Case(
        "`reproduce --against DIR` without results",
        ("reproduce", "--against", "."),
        "no results/results.csv to reproduce",
    ),  # fmt: skip
    Case(
        "`reproduce --out` not empty",
        ("reproduce", "--against", "o", "--out", "."),
        "not empty; a reproduction starts from nothing",
        setup=(QUICK,),
    ),  # fmt: skip
    Case("`perf --out DIR`", ("perf", "--out", "."), "is a directory; give a file name"),
    Case(
        "`--plugin nosuch`",
        ("--plugin", "nosuch", "list"),
        "cannot import plugin 'nosuch': ModuleNotFoundError",
    ),  # fmt: skip
    Case(
        "`--plugin` that raises",
        ("--plugin", "broken", "list"),
        "cannot import plugin 'broken': ZeroDivisionError",
        {"broken.py": "1 / 0\n"},
    ),  # fmt: skip
    Case(
        "`--plugin` that calls `sys.exit(0)`",
        ("--plugin", "quitter", "list"),
        "cannot import plugin 'quitter': SystemExit: 0",
        {"quitter.py": "import sys\nsys.exit(0)\n"},
    ),  # fmt: skip
    Case(
        "`study` of another scope over a study in `--out` (issue 30)",
        ("study", "--quick", "--systems", "single_integrator", "--out", "o"),
        "Give --out DIR to write it elsewhere, or --replace to replace it",
        {"o/results/study/study.json": json.dumps({"systems": ["duffing"], "tuned": True})},
    ),  # fmt: skip
    Case("`run --format gif`", ("run", "--format", "gif"), "figure formats are a comma-separated"),
    Case("`run --dpi 5`", ("run", "--dpi", "5"), "--dpi: expected a whole number from 30 to 1200"),
    Case(
        "`study --systems unicycle`",
        ("study", "--systems", "unicycle", "--out", "o"),
        "the study has no system 'unicycle'",
    ),  # fmt: skip
    Case(
        "`study --controllers qp_cfd`",
        ("study", "--controllers", "qp_cfd", "--out", "o"),
        "Did you mean 'qp_cdf'",
    ),  # fmt: skip
    Case(
        "`study` with the evaluation seed among the training seeds",
        ("study", "--train-seed", "7", "--eval-seed", "7", "--out", "o"),
        "the evaluation seed (7) must differ from the training seeds (7, 8, 9)",
    ),  # fmt: skip
    Case(
        "`study --controllers cbf_qp_native --systems single_integrator` (not applicable)",
        ("study", "--controllers", "cbf_qp_native", "--systems", "single_integrator", "--out", "o"),
        "apply to none of the systems",
    ),  # fmt: skip
    Case("`study --budget 0`", ("study", "--budget", "0"), "argument --budget: must be a whole"),
    Case(
        "`diagnose --scenario missing.toml`",
        ("diagnose", "--scenario", "missing.toml", "--out", "o"),
        "cannot be read",
    ),  # fmt: skip
    Case(
        "`diagnose --suite bogus`", ("diagnose", "--suite", "bogus", "--out", "o"), "suite 'bogus'"
    ),
    Case(
        "`diagnose --resolution 1`",
        ("diagnose", "--resolution", "1"),
        "argument --resolution: must be a whole number >= 2",
    ),  # fmt: skip
    Case(
        "`diagnose --controllers nonsense`",
        ("diagnose", "--controllers", "nonsense", "--out", "o"),
        "no certificate for controller 'nonsense'",
    ),  # fmt: skip
    Case("no command", (), "the following arguments are required: command"),
    Case("`runn` (unknown command)", ("runn",), "invalid choice: 'runn'"),
]

CASES = SCENARIO_CASES + CLI_CASES


class Forker:
    """One ``tests/cli_forker.py`` process: each command a child forked from it."""

    def __init__(self):
        self.process = subprocess.Popen(
            [sys.executable, str(Path(__file__).parent / "cli_forker.py")],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=_env(ROOT),
        )  # fmt: skip

    def run(self, args, cwd) -> subprocess.CompletedProcess:
        with tempfile.TemporaryDirectory() as scratch:
            out, err = Path(scratch) / "stdout", Path(scratch) / "stderr"
            request = {"argv": list(args), "cwd": str(cwd), "stdout": str(out), "stderr": str(err)}
            self.process.stdin.write(json.dumps(request) + "\n")
            self.process.stdin.flush()
            answer = self.process.stdout.readline()
            if not answer:
                raise RuntimeError(f"tests/cli_forker.py died running {args}")
            code = json.loads(answer)["code"]
            return subprocess.CompletedProcess(args, code, out.read_text(), err.read_text())

    def close(self):
        self.process.stdin.close()
        self.process.wait(timeout=60)


_forkers = threading.local()


def _env(cwd) -> dict:
    # the same line widths on every terminal (argparse wraps its usage at COLUMNS)
    return {**os.environ, "PYTHONPATH": str(cwd), "COLUMNS": "100"}


def _cdfbench(args, cwd):
    """``python -m cdfbench *args`` in ``cwd`` (or ``python -c`` for a ("-c", code) step):
    forked from a warm interpreter where the platform can fork, else a new interpreter."""
    forker = getattr(_forkers, "forker", None)
    if args[:1] != ("-c",) and forker is not None:
        return forker.run(args, cwd)
    prefix = [sys.executable] if args[:1] == ("-c",) else [sys.executable, "-m", "cdfbench"]
    return subprocess.run([*prefix, *args], cwd=cwd, capture_output=True, text=True,
                          env=_env(cwd), timeout=300)  # fmt: skip


# a tqdm bar's line: "  0%|    | 0/40 [00:05<?, ?run/s]", whatever its width, rate or time
PROGRESS_BAR = re.compile(r"^[^\S\n]*\d+%\|.*\| *\d+/\d+ \[[^\]\n]*\]$", flags=re.M)


def without_progress(stderr: str) -> str:
    """stderr with its progress bars left out: their elapsed times and rates depend on the
    machine and its load, so a document that holds them changes from run to run."""
    lines = stderr.replace("\r", "\n")
    return re.sub(r"\n{2,}", "\n", PROGRESS_BAR.sub("", lines)).strip()


def _files(directory: str) -> dict[str, bytes]:
    """Every file under ``directory`` and its bytes (the lock file of an ``--out`` aside: it
    is empty and says only that a command held it)."""
    found = {}
    for path in Path(directory).rglob("*"):
        if path.is_file() and path.name != ".cdfbench.lock":
            found[str(path.relative_to(directory))] = path.read_bytes()
    return found


def run_case(case: Case) -> tuple[int, str, tuple[str, ...]]:
    """(exit status, stderr with the scratch directory written TMP, the files the command
    wrote, changed or removed: none for a refused input)."""
    with tempfile.TemporaryDirectory() as tmp:
        for name, text in case.files.items():
            path = Path(tmp) / name
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(text if isinstance(text, bytes) else text.encode())
        for command in case.setup:
            done = _cdfbench(command, tmp)
            assert done.returncode == 0, (case.description, command, done.stderr)
        before = _files(tmp)
        done = _cdfbench(case.argv, tmp)
        after = _files(tmp)
        changed = sorted(name for name in before.keys() | after.keys()
                         if before.get(name) != after.get(name))  # fmt: skip
        return done.returncode, without_progress(done.stderr).replace(tmp, "TMP"), tuple(changed)


@cache
def outcomes() -> tuple[tuple[int, str, tuple[str, ...]], ...]:
    """Every case's outcome, two processes at a time (computed once per session)."""
    forkers = []

    def start():
        if hasattr(os, "fork"):
            _forkers.forker = Forker()
            forkers.append(_forkers.forker)

    try:
        with ThreadPoolExecutor(max_workers=2, initializer=start) as pool:
            return tuple(pool.map(run_case, CASES))
    finally:
        for forker in forkers:
            forker.close()


def document() -> str:
    lines = [
        "# Errors",
        "",
        "Every bad input tried, and the message it gets: each row is a `python -m cdfbench` "
        "command run as a process of its own (forked from a warm interpreter) in a scratch "
        "directory (scenario files written there "
        "and checked with `check-scenario`); exit status 2, one message per problem, no "
        "traceback. Generated by `python tests/error_cases.py > docs/errors.md`; "
        "`tests/test_errors_doc.py` checks each row.",
        "",
        "Faults during a run (a solver that raises, returns nothing or NaN; a "
        "non-finite state; a user system that raises) do not stop the grid: the run "
        "gets status `error` with `error_type` and `error_msg`, or `solver_error` steps "
        "with the fallback, and the report counts them (`tests/test_faults.py`); `run` "
        "then exits 1 and says how many (`--allow-errors`: 0).",
        "",
        "| input | exit | message |",
        "|---|---|---|",
    ]
    for case, (code, message, _) in zip(CASES, outcomes()):
        text = message.replace("|", "/").replace("\n", "<br>")
        lines.append(f"| {case.description} | {code} | {text} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.stdout.write(document())
