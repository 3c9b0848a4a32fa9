"""Shared fixtures: random states away from obstacles and targets, installed solvers."""

from __future__ import annotations

from cdfbench.threads import one_blas_thread

one_blas_thread()  # before numpy loads, as the command line does (decision F11)

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import qpsolvers  # noqa: E402

SOLVERS = list(qpsolvers.available_solvers)

# Settings under which every installed solver is accurate to ~1e-7 (OSQP's defaults are
# not: eps 1e-3 without polishing; see ../shared/docs/measurement.md).
ACCURATE = {
    "osqp": {"eps_abs": 1e-9, "eps_rel": 1e-9, "polish": True, "max_iter": 100000},
    "clarabel": {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10},
    "piqp": {"eps_abs": 1e-10, "eps_rel": 1e-10},
}


def pytest_addoption(parser):
    parser.addoption(
        "--reverse-order", action="store_true",
        help="run the collected tests last to first: a test that needs another to run "
        "before it (a warm cache, a registered controller) fails (docs/testing.md)",
    )  # fmt: skip


def pytest_sessionstart(session):
    """Compile the batched loop in a second process while the first tests run (none of
    them batched): on a fresh clone it took 91-116 s alone, with one core idle. Off with
    CDFBENCH_NO_WARM=1 (the mutation runner: most mutants' tests never run the loop)."""
    import os

    # once, in the process that starts pytest-xdist's workers (or runs the tests itself)
    if not os.environ.get("CDFBENCH_NO_WARM") and not os.environ.get("PYTEST_XDIST_WORKER"):
        from cdfbench.studies.warm_cache import start_warming

        start_warming(batched_loop=True)


def pytest_collection_modifyitems(config, items):
    if config.getoption("--reverse-order"):
        items.reverse()


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture(autouse=True)
def _registry_restored():
    """Controllers a test registers are gone after it, so no test sees another's (the
    error messages list the registered names)."""
    from cdfbench.controllers import CONTROLLERS

    saved = dict(CONTROLLERS)
    yield
    CONTROLLERS.clear()
    CONTROLLERS.update(saved)
