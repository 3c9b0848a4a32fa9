"""cdfbench: benchmark safe-navigation controllers (QP-CDF, CLF-CBF-QP, grad rho).

The public names below load their modules on first use, so ``import cdfbench`` imports
neither numba nor qpsolvers nor matplotlib (docs/decisions.md, L2).
"""

from cdfbench._lazy import attach
from cdfbench._version import __version__ as __version__
from cdfbench.exceptions import CdfbenchError as CdfbenchError
from cdfbench.exceptions import ControllerError as ControllerError
from cdfbench.exceptions import InfeasibleQP as InfeasibleQP
from cdfbench.exceptions import ScenarioError as ScenarioError
from cdfbench.exceptions import UnknownName as UnknownName

_PUBLIC = {
    "cdfbench.controllers": [
        "CONTROLLERS",
        "QPCDF",
        "Controller",
        "HeadingLaw",
        "QPStatus",
        "StepInfo",
        "make_controller",
        "register_controller",
    ],
    "cdfbench.model.density": ["Density", "bump", "compute_bump"],
    "cdfbench.model.lqr": ["LQR", "compute_lqr"],
    "cdfbench.model.obstacles": ["Circle", "Ellipse", "FunctionObstacle", "Sphere"],
    "cdfbench.model.scenario": ["Scenario"],
    "cdfbench.model.systems": [
        "SYSTEMS",
        "ControlAffineSystem",
        "DubinsCar",
        "Duffing",
        "SingleIntegrator",
        "UserSystem",
    ],
    "cdfbench.sim.rollout": ["Trajectory", "rollout"],
    "cdfbench.bench.suites": ["SUITES", "suite_scenarios"],
    "cdfbench.bench.suites.dubins": ["dubins_scenario"],
    "cdfbench.bench.suites.duffing": ["duffing_scenario"],
    "cdfbench.studies.paper": ["reproduce_paper"],
}
__getattr__, __dir__ = attach(
    __name__, {name: module for module, names in _PUBLIC.items() for name in names}
)

__all__ = sorted(
    [
        "CdfbenchError",
        "ControllerError",
        "InfeasibleQP",
        "ScenarioError",
        "UnknownName",
        "__version__",
        *(name for names in _PUBLIC.values() for name in names),
    ]
)
