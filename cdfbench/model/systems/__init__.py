"""Built-in control-affine systems and their registry."""

from cdfbench.exceptions import UnknownName
from cdfbench.model.systems.base import ControlAffineSystem as ControlAffineSystem
from cdfbench.model.systems.base import UserSystem as UserSystem
from cdfbench.model.systems.bicycle import KinematicBicycle as KinematicBicycle
from cdfbench.model.systems.double_integrator import DoubleIntegrator as DoubleIntegrator
from cdfbench.model.systems.dubins import DubinsCar as DubinsCar
from cdfbench.model.systems.duffing import Duffing as Duffing
from cdfbench.model.systems.integrator import SingleIntegrator as SingleIntegrator

# in the order of the study's rows (a system whose ``in_study`` is set joins them)
SYSTEMS = {
    "single_integrator": SingleIntegrator,
    "dubins": DubinsCar,
    "bicycle": KinematicBicycle,
    "duffing": Duffing,
    "double_integrator": DoubleIntegrator,
}


def make_system(name: str, **params) -> ControlAffineSystem:
    """Build a registered system by name; unknown names list the known ones."""
    if name not in SYSTEMS:
        raise UnknownName("system", name, SYSTEMS)
    return SYSTEMS[name](**params)
