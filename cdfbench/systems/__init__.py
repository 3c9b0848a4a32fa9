"""Built-in control-affine systems and their registry."""

from cdfbench.systems.base import ControlAffineSystem, UserSystem
from cdfbench.systems.dubins import DubinsCar
from cdfbench.systems.duffing import Duffing
from cdfbench.systems.integrator import SingleIntegrator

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
