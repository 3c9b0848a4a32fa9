"""Baseline controllers on cdfbench's controller interface."""

import cdfbench  # noqa: F401  (first: cdfbench's registry imports the modules below)
from baselines.clf_cbf_qp import CLFCBFQP, CBFQPNative
from baselines.density_gradient import DensityGradient

__all__ = ["CBFQPNative", "CLFCBFQP", "DensityGradient"]
