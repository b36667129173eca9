"""The ``btfstudio`` command line.

Each workflow step is a module in :mod:`btfstudio.commands` with a ``register(subparsers)`` function
that adds its subcommand and sets ``func`` (returning a dict for ``--json``, or None). Benchmarks are
modules in :mod:`btfstudio.benches` (see :mod:`btfstudio.commands.bench`). With no subcommand the
workstation opens when a display is available; otherwise the headless demo runs.
"""
from __future__ import annotations

import argparse
import importlib
import json
import os
import pkgutil
import sys

from . import __version__
from .core.errors import BTFStudioError


def _discover(package: str):
    pkg = importlib.import_module(package)
    for info in sorted(pkgutil.iter_modules(pkg.__path__), key=lambda m: m.name):
        if not info.name.startswith("_"):
            yield importlib.import_module(f"{package}.{info.name}")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="btfstudio", description="BTF Studio: measurement-to-model workstation "
                                "for Bidirectional Texture Functions. With no command: open the workstation "
                                "(or run the demo when there is no display).")
    p.add_argument("--version", action="version", version=f"btfstudio {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    for mod in _discover("btfstudio.commands"):
        if hasattr(mod, "register"):
            mod.register(sub)
    return p


def add_json_flag(p: argparse.ArgumentParser) -> None:
    """``--json`` (kept for callers of this name; the commands use :func:`btfstudio.commands._options.add_json`)."""
    from .commands._options import add_json
    add_json(p)


def has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    args._argv = list(argv) if argv is not None else sys.argv[1:]   # for --quality (commands/_quality.py)
    if args.command is None:
        if has_display():
            from .app.main import run_app
            return run_app([])
        print("btfstudio: no display; running the headless demo (btfstudio demo)", file=sys.stderr)
        args = parser.parse_args(["demo"])
    try:
        result = args.func(args)
    except BTFStudioError as exc:
        print(f"btfstudio {args.command}: error: {exc}", file=sys.stderr)
        if getattr(args, "json", False):
            print(json.dumps({"error": str(exc), "type": type(exc).__name__}))
        return 2
    except KeyboardInterrupt:
        print("btfstudio: interrupted", file=sys.stderr)
        return 130
    code = 0
    if isinstance(result, tuple):
        result, code = result
    if getattr(args, "json", False) and result is not None:
        print(json.dumps(result, default=_default))
    return int(code or 0)


def _default(o):
    import numpy as np
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


if __name__ == "__main__":
    raise SystemExit(main())
