"""Baseline controllers on cdfbench's controller interface."""

from baselines.clf_cbf_qp import CBFQPNative, CLFCBFQP
from baselines.density_gradient import DensityGradient

__all__ = ["CBFQPNative", "CLFCBFQP", "DensityGradient"]
