"""The public API, loaded lazily at run time (lazy_loader reads this stub) and seen
whole by type checkers and IDEs."""

from .cbf_qp_native import (
    CBFQPNative as CBFQPNative,
)
from .clf_cbf_qp import (
    CLFCBFQP as CLFCBFQP,
)
from .density_gradient import (
    DensityGradient as DensityGradient,
)
from .hocbf import (
    HOCBF as HOCBF,
)
from .mpc_cbf import (
    MPCCBF as MPCCBF,
)
from .navigation_function import (
    NavigationFunction as NavigationFunction,
)
from .nominal import (
    Nominal as Nominal,
)
from .potential_field import (
    PotentialField as PotentialField,
)
from .rotated_clf_cbf_qp import (
    RotatedCLFCBFQP as RotatedCLFCBFQP,
)
from .visibility_planner import (
    VisibilityPlanner as VisibilityPlanner,
)
