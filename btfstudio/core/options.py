"""Options dataclasses: the one definition of every option of a workflow stage.

Each stage (and each model kind) has a frozen dataclass whose fields are its options, with their defaults,
help and choices (``segment``: :class:`btfstudio.core.segment.options.SegmentOptions`, ``rangemap``:
:class:`btfstudio.core.rangemap.options.RangeMapOptions`, ``fit lm|plm|plmc``:
:mod:`btfstudio.core.models.reflectance.options`, ``fit car2d|car3d|gmrf``:
:class:`btfstudio.core.models.mrf.options.MRFOptions`; ``rectify``: :class:`btfstudio.core.rectify.frame.RectifyParams`).
The command line builds its flags from them (:mod:`btfstudio.commands._options`), the panels take their
initial values from them, and the core functions take an instance (``options=``) or single overrides by
name, with the dataclass's defaults for everything else. The modules holding them import nothing heavy,
so building the command line stays fast.

:func:`option` declares a field: its default and, in the field's metadata, ``help``, ``choices``, the
command-line ``flag`` (default ``--name-with-dashes``; ``--no-name`` for a boolean that is on by default),
``kind`` (how the command line reads the value: ``"angles"`` θ,φ, ``"ints"``/``"floats"`` comma lists,
``"int"``/``"float"`` for optional numbers, ``"auto_int"``, ``"auto_float"``, ``"auto_none_float"``,
``"window"``), ``metavar``, and ``cli=False`` for options the command line does not offer.
"""
from __future__ import annotations

import dataclasses
from dataclasses import field

__all__ = ["option", "resolve", "cli_fields", "as_dict"]


def option(default, help: str = "", *, choices=None, flag: str | None = None, kind: str | None = None,
           metavar: str | None = None, cli: bool = True):
    """A dataclass field holding one option: its default and how the command line offers it."""
    return field(default=default, metadata={"help": help, "choices": None if choices is None else tuple(choices),
                                            "flag": flag, "kind": kind, "metavar": metavar, "cli": cli})


def resolve(cls, options=None, /, **overrides):
    """``options`` (an instance of the dataclass ``cls``; default ``cls()``) with ``overrides`` by field name.

    Raises :class:`~btfstudio.core.errors.InputError` for a name that is not an option of ``cls``."""
    base = cls() if options is None else options
    if not isinstance(base, cls):
        from .errors import InputError
        raise InputError(f"{cls.__name__}", f"an instance of {cls.__name__}", type(base).__name__)
    if not overrides:
        return base
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(overrides) - names)
    if unknown:
        from .errors import InputError
        raise InputError(f"{cls.__name__} option", f"one of {sorted(names)}", ", ".join(map(repr, unknown)))
    return dataclasses.replace(base, **overrides)


def cli_fields(cls) -> list:
    """The fields of ``cls`` the command line offers."""
    return [f for f in dataclasses.fields(cls) if f.metadata.get("cli", True)]


def as_dict(options) -> dict:
    """The options as a plain dict (field order)."""
    return {f.name: getattr(options, f.name) for f in dataclasses.fields(options)}
