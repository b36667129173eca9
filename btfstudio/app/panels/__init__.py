"""Workflow panels of the workstation, discovered as plugins.

Every module in this package that defines ``PANEL`` (a subclass of
:class:`btfstudio.app.panels.base.Panel`) is a panel. :func:`discover_panels` imports them all and
returns the classes sorted by ``ORDER``; :func:`available_panels` keeps those whose ``available()``
is True, which is what the main window's sidebar lists. A module that fails to import, or whose
``available()`` raises, is left out and the reason logged, so one broken panel never stops the app.
"""
from __future__ import annotations

import importlib
import logging
import pkgutil

log = logging.getLogger("btfstudio.app.panels")

#: Modules of this package that are not panels.
_NOT_PANELS = {"base"}

#: Reasons for the panels left out by the last discovery: {module name: message}.
skipped: dict[str, str] = {}


def discover_panels() -> list[type]:
    """Import every panel module of this package and return the panel classes sorted by ORDER.

    Returns
    -------
    list of type
        ``PANEL`` classes, sorted by (ORDER, TITLE). Modules that fail to import are left out; the
        reason is in :data:`skipped` and logged as a warning.
    """
    from .base import Panel

    skipped.clear()
    found = []
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if info.name.startswith("_") or info.name in _NOT_PANELS:
            continue
        modname = f"{__name__}.{info.name}"
        try:
            mod = importlib.import_module(modname)
        except Exception as exc:  # a broken plugin must not break the workstation
            skipped[info.name] = f"import failed: {type(exc).__name__}: {exc}"
            log.warning("panel module %s left out: %s", modname, skipped[info.name])
            continue
        cls = getattr(mod, "PANEL", None)
        if cls is None:
            continue
        if not (isinstance(cls, type) and issubclass(cls, Panel)):
            skipped[info.name] = f"PANEL is {cls!r}, expected a subclass of Panel"
            log.warning("panel module %s left out: %s", modname, skipped[info.name])
            continue
        found.append(cls)
    return sorted(found, key=lambda c: (int(getattr(c, "ORDER", 1000)), str(getattr(c, "TITLE", ""))))


def is_available(cls) -> bool:
    """``cls.available()``, with an exception counted as unavailable (and logged)."""
    try:
        return bool(cls.available())
    except Exception as exc:
        skipped[cls.__module__.rsplit(".", 1)[-1]] = f"available() raised {type(exc).__name__}: {exc}"
        log.warning("panel %s left out: available() raised %s", cls.__name__, exc)
        return False


def available_panels() -> list[type]:
    """The panels the sidebar lists: :func:`discover_panels` filtered by ``available()``."""
    return [c for c in discover_panels() if is_available(c)]
