"""Runs ``python -m cdfbench ARGS`` in processes forked from one warm interpreter.

Started by ``tests/error_cases.py``: it reads one JSON request per line on stdin
({"argv", "cwd", "stdout", "stderr"}), forks, and the child runs the command as
``python -m cdfbench`` would (``runpy``, its own exit status, a traceback on an uncaught
exception) in ``cwd`` with its output in the two files; the parent answers {"code"}.
Each case is still a fresh process, but it starts with numpy, scipy, pandas, numba,
qpsolvers and matplotlib imported: that import was most of the catalogue's time (about
3 s a case on a slow 2-core machine, 140 cases). The parent never runs anything, so no
thread, cache or registry state is forked with it.
"""

from __future__ import annotations

import json
import os
import runpy
import sys
import traceback


def _warm_up() -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot  # noqa: F401
    import numba  # noqa: F401
    import pandas  # noqa: F401
    import qpsolvers  # noqa: F401
    import scipy.stats  # noqa: F401

    import cdfbench.__main__  # noqa: F401
    import cdfbench.report.markdown  # noqa: F401
    import cdfbench.studies.benchmark  # noqa: F401

    del sys.modules["cdfbench.__main__"]  # runpy runs it afresh, as `python -m` does


def _child(request: dict) -> int:
    os.chdir(request["cwd"])
    sys.path.insert(0, request["cwd"])  # as PYTHONPATH=cwd: plugins are found there
    os.environ["PYTHONPATH"] = request["cwd"]  # COLUMNS comes from error_cases._env
    for fd, name in ((0, os.devnull), (1, request["stdout"]), (2, request["stderr"])):
        target = os.open(name, os.O_RDONLY if fd == 0 else os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
        os.dup2(target, fd)
        os.close(target)
    sys.argv = ["cdfbench", *request["argv"]]
    try:
        runpy.run_module("cdfbench", run_name="__main__", alter_sys=True)
        code = 0
    except SystemExit as stop:
        if stop.code is None or isinstance(stop.code, int):
            code = stop.code or 0
        else:  # sys.exit("message"): Python prints it and exits 1
            print(stop.code, file=sys.stderr)
            code = 1
    except BaseException:
        traceback.print_exc()
        code = 1
    sys.stdout.flush()
    sys.stderr.flush()
    return code


def main() -> None:
    _warm_up()
    for line in sys.stdin:
        request = json.loads(line)
        pid = os.fork()
        if pid == 0:
            code = 1
            try:
                code = _child(request)
            finally:
                os._exit(code)
        _, status = os.waitpid(pid, 0)
        print(json.dumps({"code": os.waitstatus_to_exitcode(status)}), flush=True)


if __name__ == "__main__":
    main()
