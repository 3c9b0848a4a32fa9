"""Controllers on one interface, and the registry that builds them by name.

Names load on first use: ``baselines`` can import the interface (``controllers.base``)
without loading the registry, which in turn imports the baselines (docs/decisions.md, L3).
"""

from cdfbench._lazy import attach

_PUBLIC = {
    "cdfbench.controllers.base": ["Controller", "QPStatus", "StepInfo"],
    "cdfbench.controllers.heading": ["HeadingLaw", "wrap_angle"],
    "cdfbench.controllers.qp_cdf": ["QPCDF"],
    "cdfbench.controllers.registry": [
        "CONTROLLERS",
        "NotApplicable",
        "is_applicable",
        "make_controller",
        "qp_controller_names",
        "register_controller",
        "solver_applies",
    ],
}
__getattr__, __dir__ = attach(
    __name__, {name: module for module, names in _PUBLIC.items() for name in names}
)
__all__ = sorted(name for names in _PUBLIC.values() for name in names)
