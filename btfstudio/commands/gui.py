"""``btfstudio gui [DATASET]``: open the workstation (optionally on a dataset).

``--screenshot PNG`` instead opens the window, browses the dataset (Data panel: a (view, light) pair
and a pixel's ABRDF), saves a picture of the window and exits; with no display it uses Qt's
offscreen platform, so it works headless (the demo uses it).
"""
from __future__ import annotations

import os
from pathlib import Path

from ..core.errors import InputError
from . import _options as O


def register(sub):
    p = sub.add_parser("gui", help="open the workstation window (or save a screenshot of it)")
    p.add_argument("dataset", nargs="?", default=None, help="a dataset folder to open at start")
    p.add_argument("--platform", default=None,
                   help="Qt platform plugin (xcb, wayland, offscreen, ...); default: Qt's choice, or "
                        "offscreen for --screenshot without a display")
    p.add_argument("--screenshot", metavar="PNG", default=None,
                   help="save a picture of the window to PNG and exit (no event loop)")
    p.add_argument("--panel", default="Data", help="panel shown in the screenshot (its sidebar title)")
    p.add_argument("--view", default=None, metavar="θ,φ",
                   help="screenshot: the view shown, the dataset's nearest to θ,φ in degrees (default: middle)")
    p.add_argument("--light", default=None, metavar="θ,φ",
                   help="screenshot: the light shown, the dataset's nearest to θ,φ in degrees (default: middle)")
    p.add_argument("--view-index", type=int, default=None, help="screenshot: the view shown, by index")
    p.add_argument("--light-index", type=int, default=None, help="screenshot: the light shown, by index")
    p.add_argument("--pixel", default=None, metavar="Y,X", help="screenshot: pixel whose ABRDF is shown")
    p.add_argument("--window-size", default="1400x900", metavar="WxH", help="screenshot: window size in pixels")
    p.add_argument("--panels", default=None, metavar="TITLE,TITLE",
                   help="screenshot: build only these panels (sidebar titles, comma-separated), so that the "
                        "window can be as small as they allow")
    p.add_argument("--data-only", action="store_true",
                   help="screenshot: build the Data panel alone instead of discovering every panel (faster)")
    O.add_json(p)
    p.set_defaults(func=run)


def _pair(text, what, sep):
    try:
        a, b = (int(t) for t in str(text).lower().split(sep))
        return a, b
    except ValueError:
        raise InputError(what, f"two integers separated by {sep!r}", repr(text)) from None


def _pair_indices(args):
    """The (view, light) indices of the screenshot: by index, or the dataset's nearest to --view/--light θ,φ."""
    view, light = args.view_index, args.light_index
    if (args.view or args.light) and args.dataset is not None:
        from ..core.store import open_dataset
        with open_dataset(args.dataset) as ds:
            if args.view and view is None:
                view = int(ds.views.nearest(*O.angles(args.view, "--view")))
            if args.light and light is None:
                light = int(ds.lights.nearest(*O.angles(args.light, "--light")))
    return view, light


def run(args):
    from ..cli import has_display
    if args.dataset is not None and not (Path(args.dataset) / "btf.json").exists():
        raise InputError(args.dataset, "a BTF Studio dataset folder (with btf.json)",
                         "no such folder" if not Path(args.dataset).exists() else "no btf.json in it")
    platform = args.platform
    if args.screenshot is not None:
        pixel = _pair(args.pixel, "--pixel", ",") if args.pixel else None
        width, height = _pair(args.window_size, "--window-size", "x")
        view, light = _pair_indices(args)
        if platform is None and not has_display():
            platform = "offscreen"
        if platform:
            os.environ["QT_QPA_PLATFORM"] = platform
        from PySide6.QtWidgets import QApplication
        app = QApplication.instance() or QApplication(["btfstudio"])
        from ..app.snapshot import snapshot
        res = snapshot(args.screenshot, args.dataset, panel=args.panel, view=view, light=light,
                       pixel=pixel, size=(width, height), all_panels=not args.data_only,
                       panels=None if not args.panels else [t.strip() for t in args.panels.split(",") if t.strip()])
        del app
        return res
    if platform is None and not has_display():
        raise InputError("$DISPLAY / $WAYLAND_DISPLAY", "a display for the workstation window",
                         "none set (use `btfstudio demo` for the headless pipeline, `--screenshot PNG` for a "
                         "picture, or run under xvfb-run)")
    argv = ["btfstudio"] + (["-platform", platform] if platform else [])
    from ..app.main import run_app
    code = run_app(argv, dataset=args.dataset)
    return None, code
