"""The public API, loaded lazily at run time (lazy_loader reads this stub) and seen
whole by type checkers and IDEs."""

from .base import Controller as Controller
from .base import QPStatus as QPStatus
from .base import StepInfo as StepInfo
from .bicycle import BicycleLaw as BicycleLaw
from .heading import HeadingLaw as HeadingLaw
from .heading import wrap_angle as wrap_angle
from .qp_cdf import (
    QPCDF as QPCDF,
)
from .registry import CONTROLLERS as CONTROLLERS
from .registry import NotApplicable as NotApplicable
from .registry import check_controller as check_controller
from .registry import is_applicable as is_applicable
from .registry import make_controller as make_controller
from .registry import names_where as names_where
from .registry import planar_law as planar_law
from .registry import qp_controller_names as qp_controller_names
from .registry import register_controller as register_controller
from .registry import solver_applies as solver_applies
from .registry import spec_of as spec_of
from .registry import why_not_applicable as why_not_applicable
from .spec import ControllerSpec as ControllerSpec
