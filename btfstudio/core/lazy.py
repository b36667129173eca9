"""Lazy re-exports for a package whose rooms are heavy to import (Numba kernels, SciPy).

A package ``__init__`` names which submodule (room) holds each public name; the names are imported when
first used, so that importing the package, or a light submodule of it (its options), stays cheap::

    __getattr__, __dir__, __all__ = lazy_exports(__name__, globals(), {"workflow": ("segment_dataset", ...)})
"""
from __future__ import annotations

import importlib

__all__ = ["lazy_exports"]


def lazy_exports(package: str, namespace: dict, rooms: dict):
    """(``__getattr__``, ``__dir__``, ``__all__``) of ``package`` re-exporting ``rooms`` {submodule: names}."""
    where = {name: room for room, names in rooms.items() for name in names}

    def __getattr__(name):
        room = where.get(name)
        if room is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f"{package}.{room}"), name)
        namespace[name] = value            # the next lookup is a plain attribute
        return value

    def __dir__():
        return sorted(set(namespace) | set(where))

    return __getattr__, __dir__, sorted(where)
