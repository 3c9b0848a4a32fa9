"""Built-in control-affine systems and their registry."""

from cdfbench.model.systems.base import ControlAffineSystem, UserSystem
from cdfbench.model.systems.dubins import DubinsCar
from cdfbench.model.systems.duffing import Duffing
from cdfbench.model.systems.integrator import SingleIntegrator

SYSTEMS = {
    "duffing": Duffing,
    "single_integrator": SingleIntegrator,
    "dubins": DubinsCar,
}


def make_system(name: str, **params) -> ControlAffineSystem:
    """Build a registered system by name; unknown names list the known ones."""
    from cdfbench.exceptions import UnknownName

    if name not in SYSTEMS:
        raise UnknownName("system", name, SYSTEMS)
    return SYSTEMS[name](**params)


__all__ = [
    "SYSTEMS",
    "ControlAffineSystem",
    "DubinsCar",
    "Duffing",
    "SingleIntegrator",
    "UserSystem",
    "make_system",
]
