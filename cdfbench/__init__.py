"""cdfbench: benchmark safe-navigation controllers (QP-CDF, CLF-CBF-QP, grad rho)."""

from cdfbench.controllers import (
    CONTROLLERS,
    QPCDF,
    Controller,
    HeadingLaw,
    QPStatus,
    StepInfo,
    make_controller,
    register_controller,
)
from cdfbench.density import Density, bump, compute_bump
from cdfbench.exceptions import (
    CdfbenchError,
    ControllerError,
    InfeasibleQP,
    ScenarioError,
    UnknownName,
)
from cdfbench.lqr import LQR, compute_lqr
from cdfbench.obstacles import Circle, Ellipse, FunctionObstacle, Sphere
from cdfbench.paper import reproduce_paper
from cdfbench.scenarios import Scenario
from cdfbench.simulate import Trajectory, rollout
from cdfbench.suites import SUITES, suite_scenarios
from cdfbench.suites.dubins import dubins_scenario
from cdfbench.suites.duffing import duffing_scenario
from cdfbench.systems import (
    SYSTEMS,
    ControlAffineSystem,
    DubinsCar,
    Duffing,
    SingleIntegrator,
    UserSystem,
)

__version__ = "0.1.0"

__all__ = [
    "CONTROLLERS",
    "LQR",
    "QPCDF",
    "SUITES",
    "SYSTEMS",
    "CdfbenchError",
    "Circle",
    "ControlAffineSystem",
    "Controller",
    "ControllerError",
    "Density",
    "DubinsCar",
    "Duffing",
    "Ellipse",
    "FunctionObstacle",
    "HeadingLaw",
    "InfeasibleQP",
    "QPStatus",
    "Scenario",
    "ScenarioError",
    "SingleIntegrator",
    "Sphere",
    "StepInfo",
    "Trajectory",
    "UnknownName",
    "UserSystem",
    "__version__",
    "bump",
    "compute_bump",
    "compute_lqr",
    "dubins_scenario",
    "duffing_scenario",
    "make_controller",
    "register_controller",
    "reproduce_paper",
    "rollout",
    "suite_scenarios",
]
