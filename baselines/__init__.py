"""Baseline controllers on cdfbench's controller interface (one per module, listed in
``__init__.pyi`` and loaded on first use)."""

import lazy_loader as _lazy

__getattr__, __dir__, __all__ = _lazy.attach_stub(__name__, __file__)
