"""The command line's shared vocabulary: flags built from the stages' options dataclasses, and the flags and
value readers every command means the same by.

* :func:`add_options` adds one flag per field of an options dataclass (:mod:`btfstudio.core.options`), its
  default the field's default, its help the field's; :func:`options_from_args` reads them back into an
  instance, converting and checking the text (an :class:`~btfstudio.core.errors.InputError` names the flag).
* One meaning per flag everywhere: ``--view θ,φ`` and ``--light θ,φ`` are directions in degrees
  (:func:`angles`), ``--views`` / ``--lights`` lists (:func:`indices`: ``0,3,5-9``), ``--size N`` the image
  side in pixels, ``--quiet`` no progress bar (:func:`add_quiet`), ``--json`` one JSON object as the last
  stdout line and never a progress bar (:func:`add_json`, :func:`progress_for`).
"""
from __future__ import annotations

import argparse
import dataclasses

from ..core.errors import InputError
from ..core.options import cli_fields

__all__ = ["add_options", "options_from_args", "flag_of", "angles", "indices", "add_json", "add_quiet",
           "progress_for", "parse_value", "HIDDEN"]

#: help of a flag the usage does not show
HIDDEN = argparse.SUPPRESS


# ----------------------------------------------------------------------------- value readers
def angles(text, what: str = "--view"):
    """``θ,φ`` in degrees -> (θ, φ) floats."""
    if isinstance(text, (tuple, list)):
        return tuple(float(x) for x in text)
    try:
        a = tuple(float(x) for x in str(text).split(","))
    except ValueError:
        a = ()
    if len(a) != 2:
        raise InputError(what, "θ,φ in degrees (e.g. 30,90)", repr(text))
    return a


def indices(text, what: str = "--views"):
    """Comma-separated indices or ranges (``0,3,5-9``) -> list of int; None stays None."""
    if text is None or isinstance(text, (tuple, list)):
        return None if text is None else [int(x) for x in text]
    out = []
    for part in str(text).split(","):
        part = part.strip()
        if not part:
            continue
        try:
            if "-" in part:
                a, b = part.split("-", 1)
                out.extend(range(int(a), int(b) + 1))
            else:
                out.append(int(part))
        except ValueError:
            raise InputError(what, "comma-separated indices or ranges like 0,3,5-9", repr(text)) from None
    return out


def _numbers(text, what, typ, name):
    try:
        return tuple(typ(x) for x in str(text).split(",") if x.strip())
    except ValueError:
        raise InputError(what, f"comma-separated {name}", repr(text)) from None


def parse_value(kind: str | None, text, what: str, default=None):
    """Read ``text`` (a command-line string) as an option of ``kind`` (see :mod:`btfstudio.core.options`)."""
    if not isinstance(text, str):
        return text                       # a default, already the value
    if kind == "angles":
        return angles(text, what)
    if kind == "ints":
        return tuple(indices(text, what))
    if kind == "floats":
        return _numbers(text, what, float, "numbers")
    if kind == "strs":
        return tuple(s.strip() for s in text.split(",") if s.strip())
    if kind == "window":
        try:
            w = tuple(int(x) for x in text.split(","))
        except ValueError:
            raise InputError(what, "Y0,Y1,X0,X1 (integers)", repr(text)) from None
        if len(w) != 4:
            raise InputError(what, "Y0,Y1,X0,X1 (four integers)", repr(text))
        return w
    if kind == "auto_int":
        if text == "auto":
            return "auto"
        try:
            k = int(text)
        except ValueError:
            k = 0
        if k < 1:
            raise InputError(what, "'auto' or a positive integer", repr(text))
        return k
    if kind in ("auto_float", "auto_none_float"):
        words = {"auto": "auto", "none": None} if kind == "auto_none_float" else {"auto": "auto"}
        if text in words:
            return words[text]
        try:
            return float(text)
        except ValueError:
            raise InputError(what, " or ".join([f"'{w}'" for w in words] + ["a number"]), repr(text)) from None
    return text


# ----------------------------------------------------------------------------- options dataclasses
def flag_of(f) -> str:
    """The command-line flag of an options field."""
    if f.metadata.get("flag"):
        return f.metadata["flag"]
    name = f.name.replace("_", "-")
    return f"--no-{name}" if f.default is True else f"--{name}"


def _shown(v) -> str:
    if isinstance(v, tuple):
        return ",".join(str(x) for x in v)
    return "none" if v is None else str(v)


def add_options(parser, cls, *, defaults=None, exclude=(), only=None, group: str | None = None) -> None:
    """One flag per command-line field of the options dataclass ``cls`` (its default: ``defaults``, an
    instance of ``cls``, else the field's)."""
    base = defaults if defaults is not None else cls()
    target = parser.add_argument_group(group) if group else parser
    for f in cli_fields(cls):
        if f.name in exclude or (only is not None and f.name not in only):
            continue
        m = f.metadata
        default = getattr(base, f.name)
        help_ = m.get("help", "")
        if isinstance(f.default, bool):
            if f.default:
                target.add_argument(flag_of(f), dest=f.name, action="store_false", default=default,
                                    help=f"turn off: {help_}")
            else:
                target.add_argument(flag_of(f), dest=f.name, action="store_true", default=default, help=help_)
            continue
        kw = {"dest": f.name, "default": default,
              "help": help_ if "default" in help_ else f"{help_} (default {_shown(default)})"}
        if m.get("metavar"):
            kw["metavar"] = m["metavar"]
        kind = m.get("kind")
        if m.get("choices") is not None:
            kw["choices"] = m["choices"]
        elif kind is None and isinstance(f.default, (int, float)):
            kw["type"] = type(f.default)
        elif kind in ("int", "float"):
            kw["type"] = int if kind == "int" else float
        target.add_argument(flag_of(f), **kw)


def options_from_args(cls, args, *, defaults=None, **overrides):
    """The instance of ``cls`` the parsed ``args`` ask for (fields the command does not offer keep
    ``defaults``' values, else the class's); ``overrides`` win over both."""
    base = defaults if defaults is not None else cls()
    values = {}
    for f in dataclasses.fields(cls):
        if not hasattr(args, f.name):
            continue
        values[f.name] = parse_value(f.metadata.get("kind"), getattr(args, f.name), flag_of(f))
    values.update(overrides)
    return dataclasses.replace(base, **values)


# ----------------------------------------------------------------------------- common flags
def add_json(p: argparse.ArgumentParser) -> None:
    """``--json``: print one JSON object as the last stdout line (and draw no progress bar)."""
    p.add_argument("--json", action="store_true", help="print one JSON object as the last stdout line")


def add_quiet(p: argparse.ArgumentParser) -> None:
    """``--quiet``: no progress bar."""
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def progress_for(args, label: str):
    """The terminal progress bar of a long command (on stderr), or a silent one with ``--quiet`` or ``--json``."""
    from ..core.progress import terminal_progress
    return terminal_progress(label, quiet=bool(getattr(args, "quiet", False) or getattr(args, "json", False)))
