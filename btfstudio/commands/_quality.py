"""``--quality fast|balanced|best``: a measured preset of the trade bench under the flags the user gave.

:func:`add_quality` adds ``--quality`` (and ``--quality-file``, another presets file than the packaged one) to
a command; :func:`apply_quality` sets the preset's options on the parsed arguments, except the options the
user gave explicitly on the command line (found by parsing the same command line again with every default
replaced by a marker), and returns what it applied. The presets come from
:mod:`btfstudio.core.trade.presets` (``btfstudio/resources/trade/presets.json``, written by ``btfstudio bench
trade --write-presets``).
"""
from __future__ import annotations

import argparse
import sys

__all__ = ["add_quality", "apply_quality", "explicit_dests"]

_UNSET = object()


def add_quality(p, target: str) -> None:
    from ..core.trade.presets import QUALITIES
    p.add_argument("--quality", choices=QUALITIES, default=None,
                   help=f"a measured point of the trade front of {target!r}: fast, balanced (the knee) or best "
                        "(btfstudio/resources/trade/presets.json); flags given explicitly still win")
    p.add_argument("--quality-file", default=None, help="presets file to read instead of the packaged one")


def _mark_defaults(parser) -> None:
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            for sp in a.choices.values():
                _mark_defaults(sp)
        elif a.dest not in ("help", argparse.SUPPRESS):
            a.default = _UNSET
    parser._defaults = {}


def explicit_dests(argv) -> set:
    """The destinations the command line ``argv`` sets explicitly."""
    from ..cli import build_parser
    p = build_parser()
    _mark_defaults(p)
    ns = p.parse_args(list(argv))
    return {k for k, v in vars(ns).items() if v is not _UNSET}


def apply_quality(args, target: str) -> dict | None:
    """Apply ``args.quality``'s preset of ``target`` to ``args`` (see the module docstring).

    The preset's options are fields of the target's options dataclass
    (:func:`btfstudio.core.trade.presets.options_class`); one the command offers as a flag is set on ``args``
    unless the user gave that flag; one without a flag (``cli=False`` fields, e.g. ``refine_iterations`` of
    :class:`~btfstudio.core.rectify.options.RectifyParams`) is returned in ``not_flags`` for the command to pass
    as an override to :func:`~btfstudio.commands._options.options_from_args`. Returns None without
    ``--quality``, else ``{"quality", "target", "options" (the preset), "applied" (set on args), "overridden"
    (given explicitly, kept), "not_flags", "commit", "measured", "front_figures"}``.
    """
    q = getattr(args, "quality", None)
    if not q:
        return None
    from ..core.trade.presets import load_presets, preset_entry, preset_instance
    path = getattr(args, "quality_file", None)
    entry = preset_entry(target, q, path)
    preset_instance(target, q, path=path)            # the names and values are fields of the options class
    info = load_presets(path).get("targets", {}).get(target, {})
    argv = getattr(args, "_argv", None)
    explicit = explicit_dests(argv if argv is not None else sys.argv[1:])
    applied, overridden, not_flags = {}, {}, {}
    for name, value in entry["options"].items():
        if not hasattr(args, name):
            not_flags[name] = value
        elif name in explicit:
            overridden[name] = getattr(args, name)
        else:
            setattr(args, name, value)
            applied[name] = value
    return {"quality": q, "target": target, "options": dict(entry["options"]), "applied": applied,
            "overridden": overridden, "not_flags": not_flags, "commit": info.get("commit"),
            "measured": info.get("measured"), "front_figures": {k: v for k, v in entry.items()
                                                                if k not in ("options", "per_preset")}}
