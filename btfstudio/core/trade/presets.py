"""The ``--quality fast|balanced|best`` presets: measured points of the trade fronts, kept in a resource file.

``btfstudio bench trade --write-presets`` writes ``btfstudio/resources/trade/presets.json``: for every target
(``rectify``, ``rangemap``, ``segment``, ``fit lm``, ``fit plm``, ``fit plmc``) the three points the bench
chose on its measured time–error front (:func:`btfstudio.core.trade.front.quality_points`: ``best`` the lowest
error, ``balanced`` the knee, ``fast`` the fastest still-usable point), each with its options, the figures
measured for it (mean wall time and error over the sweep's presets, and per preset), the commit that
measured it, the command and the load average. :func:`preset_options` gives a target's options for a
quality; the command line (``--quality``) and the panels apply them under the options the user set
explicitly.
"""
from __future__ import annotations

import json
from pathlib import Path

from ..errors import InputError

__all__ = ["QUALITIES", "TARGETS", "presets_path", "load_presets", "preset_options", "preset_entry",
           "preset_instance", "options_class", "write_presets"]

QUALITIES = ("fast", "balanced", "best")
TARGETS = ("rectify", "rangemap", "segment", "fit lm", "fit plm", "fit plmc")
FORMAT = "btfstudio-trade-presets"


#: target -> (module, options dataclass): the one definition of the options a preset sets
_OPTIONS = {"rectify": ("btfstudio.core.rectify.options", "RectifyParams"),
            "rangemap": ("btfstudio.core.rangemap.options", "RangeMapOptions"),
            "segment": ("btfstudio.core.segment.options", "SegmentOptions"),
            "fit lm": ("btfstudio.core.models.reflectance.options", "LMOptions"),
            "fit plm": ("btfstudio.core.models.reflectance.options", "PLMOptions"),
            "fit plmc": ("btfstudio.core.models.reflectance.options", "PLMCOptions")}


def options_class(target: str):
    """The options dataclass of a ``--quality`` target (its fields are what a preset may set)."""
    import importlib
    if target not in _OPTIONS:
        raise InputError("quality target", f"one of {', '.join(TARGETS)}", repr(target))
    mod, name = _OPTIONS[target]
    return getattr(importlib.import_module(mod), name)


def preset_instance(target: str, quality: str, base=None, path=None):
    """``base`` (an instance of :func:`options_class`; default its defaults) with the preset's options: the
    options dataclass the stage's CLI, panel and core share. A preset naming an option the class does not have
    (a presets file older than the code) is an :class:`InputError` naming the file."""
    from ..options import resolve
    cls = options_class(target)
    opts = preset_options(target, quality, path)
    try:
        return resolve(cls, base, **{k: tuple(v) if isinstance(v, list) else v for k, v in opts.items()})
    except InputError as exc:
        raise InputError(presets_path() if path is None else path,
                         f"{target} options that are fields of {cls.__name__}", str(exc.found)) from None


def presets_path() -> Path:
    """The packaged resource file."""
    return Path(__file__).resolve().parent.parent.parent / "resources" / "trade" / "presets.json"


def load_presets(path=None) -> dict:
    """The presets file (``{}`` when there is none); a damaged file is an :class:`InputError` naming it."""
    p = Path(path) if path is not None else presets_path()
    if not p.exists():
        return {}
    try:
        data = json.loads(p.read_text())
    except (OSError, ValueError) as exc:
        raise InputError(p, "a trade presets JSON file", f"unreadable content ({exc})") from None
    if data.get("format") != FORMAT:
        raise InputError(p, f"format {FORMAT!r}", repr(data.get("format")))
    return data


def preset_entry(target: str, quality: str, path=None) -> dict:
    """The stored point (options, measured figures) of ``target`` at ``quality``."""
    if quality not in QUALITIES:
        raise InputError("--quality", f"one of {', '.join(QUALITIES)}", repr(quality))
    data = load_presets(path)
    t = data.get("targets", {}).get(target)
    if not t or quality not in t.get("qualities", {}):
        where = presets_path() if path is None else path
        raise InputError(where, f"a measured '{quality}' preset for {target!r} (run `btfstudio bench trade "
                                f"--write-presets`)", "none")
    return t["qualities"][quality]


def preset_options(target: str, quality: str, path=None) -> dict:
    """The options of ``target`` at ``quality`` (a copy)."""
    return dict(preset_entry(target, quality, path)["options"])


def write_presets(targets: dict, *, commit: str | None, command: str, load_average, extra=None, path=None) -> Path:
    """Write (atomically) the presets of ``targets`` (from :func:`btfstudio.core.trade.fronts.quality_presets`),
    keeping the targets of the existing file that this run did not measure."""
    from .. import atomic
    from ..store import now_iso
    p = Path(path) if path is not None else presets_path()
    old = load_presets(p) if p.exists() else {}
    merged = dict(old.get("targets", {}))
    for name, entry in targets.items():
        merged[name] = dict(entry, commit=commit, measured=now_iso(), command=command, load_average=load_average)
    data = {"format": FORMAT, "version": 1, "targets": merged,
            "about": "fast / balanced / best: measured points of the time-error fronts of `btfstudio bench trade` "
                     "(best = lowest error, balanced = the knee, fast = the fastest point whose error is at most "
                     "max(3 x best, best + slack)); figures are means over the sweep's presets"}
    if extra:
        data.update(extra)
    atomic.write_json(p, data)
    return p
