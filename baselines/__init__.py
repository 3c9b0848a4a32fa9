"""Baseline controllers on cdfbench's controller interface (one per module)."""

from cdfbench._lazy import attach

_PUBLIC = {
    "baselines.clf_cbf_qp": ["CLFCBFQP"],
    "baselines.cbf_qp_native": ["CBFQPNative"],
    "baselines.density_gradient": ["DensityGradient"],
}
__getattr__, __dir__ = attach(
    __name__, {name: module for module, names in _PUBLIC.items() for name in names}
)
__all__ = sorted(name for names in _PUBLIC.values() for name in names)
