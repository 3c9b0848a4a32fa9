"""Controllers on one interface, and the registry that builds them by name.

Names load on first use (``__init__.pyi``): a baseline can import the interface
(``controllers.base``) without loading the registry, which imports the baselines
(docs/decisions.md, L3).
"""

import lazy_loader as _lazy

__getattr__, __dir__, __all__ = _lazy.attach_stub(__name__, __file__)
