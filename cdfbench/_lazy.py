"""Attributes of a package that load their module on first use (PEP 562).

``import cdfbench`` stays cheap: numba, qpsolvers, scipy, pandas and matplotlib load only
when the name that needs them is first touched.
"""

from __future__ import annotations

import importlib


def attach(package: str, names: dict[str, str]):
    """Return ``(__getattr__, __dir__)`` for ``package``, where ``names`` maps each public
    name to the module (absolute) that defines it."""

    def __getattr__(name: str):
        if name not in names:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(names[name]), name)
        setattr(importlib.import_module(package), name, value)  # later lookups skip this
        return value

    def __dir__():
        return sorted(set(names) | set(globals_of(package)))

    return __getattr__, __dir__


def globals_of(package: str):
    return vars(importlib.import_module(package)).keys()
