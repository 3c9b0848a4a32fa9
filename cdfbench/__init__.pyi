"""The public API, loaded lazily at run time (lazy_loader reads this stub) and seen
whole by type checkers and IDEs."""

from ._version import (
    __version__ as __version__,
)
from .bench.suites import SUITES as SUITES
from .bench.suites import suite_scenarios as suite_scenarios
from .bench.suites.dubins import (
    dubins_scenario as dubins_scenario,
)
from .bench.suites.duffing import (
    duffing_scenario as duffing_scenario,
)
from .controllers import CONTROLLERS as CONTROLLERS
from .controllers import QPCDF as QPCDF
from .controllers import Controller as Controller
from .controllers import ControllerSpec as ControllerSpec
from .controllers import HeadingLaw as HeadingLaw
from .controllers import QPStatus as QPStatus
from .controllers import StepInfo as StepInfo
from .controllers import check_controller as check_controller
from .controllers import make_controller as make_controller
from .controllers import register_controller as register_controller
from .exceptions import CdfbenchError as CdfbenchError
from .exceptions import ControllerError as ControllerError
from .exceptions import InfeasibleQP as InfeasibleQP
from .exceptions import NotApplicable as NotApplicable
from .exceptions import ParameterError as ParameterError
from .exceptions import ScenarioError as ScenarioError
from .exceptions import UnknownName as UnknownName
from .model.density import Density as Density
from .model.density import bump as bump
from .model.density import compute_bump as compute_bump
from .model.lqr import LQR as LQR
from .model.lqr import compute_lqr as compute_lqr
from .model.obstacles import Circle as Circle
from .model.obstacles import Ellipse as Ellipse
from .model.obstacles import FunctionObstacle as FunctionObstacle
from .model.obstacles import Sphere as Sphere
from .model.perturbation import Perturbation as Perturbation
from .model.scenario import (
    Scenario as Scenario,
)
from .model.systems import SYSTEMS as SYSTEMS
from .model.systems import ControlAffineSystem as ControlAffineSystem
from .model.systems import DoubleIntegrator as DoubleIntegrator
from .model.systems import DubinsCar as DubinsCar
from .model.systems import Duffing as Duffing
from .model.systems import SingleIntegrator as SingleIntegrator
from .model.systems import UserSystem as UserSystem
from .sim.rollout import Trajectory as Trajectory
from .sim.rollout import rollout as rollout
from .studies.paper import (
    reproduce_paper as reproduce_paper,
)
