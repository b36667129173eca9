"""``btfstudio gui [DATASET]``: open the workstation (optionally on a dataset)."""
from __future__ import annotations

from pathlib import Path

from ..core.errors import InputError


def register(sub):
    p = sub.add_parser("gui", help="open the workstation window (needs a display)")
    p.add_argument("dataset", nargs="?", default=None, help="a dataset folder to open at start")
    p.add_argument("--platform", default=None,
                   help="Qt platform plugin (for example xcb or wayland); default: Qt's choice")
    p.set_defaults(func=run)


def run(args):
    from ..cli import has_display
    if args.dataset is not None and not (Path(args.dataset) / "btf.json").exists():
        raise InputError(args.dataset, "a BTF Studio dataset folder (with btf.json)",
                         "no such folder" if not Path(args.dataset).exists() else "no btf.json in it")
    if args.platform is None and not has_display():
        raise InputError("$DISPLAY / $WAYLAND_DISPLAY", "a display for the workstation window",
                         "none set (use `btfstudio demo` for the headless pipeline, or run under xvfb-run)")
    argv = ["btfstudio"] + (["-platform", args.platform] if args.platform else [])
    from ..app.main import run_app
    code = run_app(argv, dataset=args.dataset)
    return None, code
