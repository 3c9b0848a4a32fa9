"""Controllers on one interface, and the registry that builds them by name."""

from cdfbench.controllers.base import Controller, QPStatus, StepInfo
from cdfbench.controllers.heading import HeadingLaw, wrap_angle
from cdfbench.controllers.qp_cdf import QPCDF
from cdfbench.controllers.registry import (
    CONTROLLERS,
    NotApplicable,
    is_applicable,
    make_controller,
    qp_controller_names,
    register_controller,
)

__all__ = [
    "CONTROLLERS",
    "QPCDF",
    "NotApplicable",
    "Controller",
    "HeadingLaw",
    "QPStatus",
    "StepInfo",
    "is_applicable",
    "make_controller",
    "qp_controller_names",
    "register_controller",
    "wrap_angle",
]
