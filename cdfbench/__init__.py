"""cdfbench: benchmark safe-navigation controllers (QP-CDF, CLF-CBF-QP, grad rho).

The public names are listed in ``__init__.pyi`` and load their modules on first use
(lazy_loader, SPEC 1), so ``import cdfbench`` imports neither numba nor qpsolvers nor
matplotlib (docs/decisions.md, L3). numba's cache directory is set here, before any module
of the package defines a compiled function (``jit_cache``, decision T2).
"""

import lazy_loader as _lazy

from cdfbench.jit_cache import use_keyed_cache as _use_keyed_cache

_use_keyed_cache()

__getattr__, __dir__, __all__ = _lazy.attach_stub(__name__, __file__)
