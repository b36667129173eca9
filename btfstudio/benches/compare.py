"""``btfstudio bench compare``: the Compare panel's frame rate while orbiting, end to end in the workstation.

Opens the Compare panel in a window (default 1366 × 768, four panes: original | PLM | PLM-C | MRF or what
the dataset has), waits for its sources, then orbits the camera by a few degrees per frame as a mouse drag
does and counts the frames the window shows per second (paint, present and Qt's composition of the
window). The same orbit is timed twice in one run: with adaptive resolution (the panel's behaviour) and,
as the baseline, at full resolution every frame. Figures: ``interactive_fps`` (adaptive), ``baseline_fps``
(full resolution), ``speedup`` (their ratio), ``still_ms`` (a full-resolution frame of all panes once the
camera stops), the render scales used while moving, and the panes' sources and sizes.

On a shared machine the wall-clock figures carry its load; ``interactive_cpu_ms`` (the process's CPU time
per frame, llvmpipe's threads included) hardly does, and ``interactive_fps_one_free_core`` is what it
implies for one free core.

Needs a display with OpenGL 3.3 (Xvfb with Mesa llvmpipe works: ``xvfb-run -a btfstudio bench compare``).
Without ``DATASET`` a small leather dataset is simulated (no models: its panes show what it has).
"""
from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

STAGE = "compare"
HELP = "Compare panel: frames per second while orbiting (adaptive resolution vs full resolution)"


def add_arguments(p):
    p.add_argument("dataset", nargs="?", default=None, help="a dataset (with fitted models, ideally)")
    p.add_argument("--window-size", default="1366x768", metavar="WxH",
                   help="the workstation window in pixels (default 1366x768)")
    p.add_argument("--pane-count", type=int, default=4, choices=(1, 2, 4), help="panes (default 4)")
    p.add_argument("--frames", type=int, default=30, help="frames timed per mode (default 30)")
    p.add_argument("--step", type=float, default=6.0, help="degrees of orbit per frame (default 6)")


def _frame(app, view, action, cpu=None) -> float:
    """Seconds from ``action()`` to the end of the frame it causes (drawn, then composed by Qt); the
    process's CPU seconds (every thread, llvmpipe's included) are appended to ``cpu``."""
    n = view.frames
    t0, c0 = time.perf_counter(), time.process_time()
    action()
    while view.frames == n and time.perf_counter() < t0 + 30.0:
        app.processEvents()
    app.processEvents()                           # the window's composition of that frame
    if cpu is not None:
        cpu.append(time.process_time() - c0)
    return time.perf_counter() - t0


def _orbit(app, view, frames: int, step_deg: float, cpu=None):
    """Seconds of each of ``frames`` orbit steps of ``step_deg`` (as a mouse drag), and the scales drawn."""
    from ..app.glview import DEG_PER_PX
    times, scales = [], []
    for _ in range(frames):
        times.append(_frame(app, view, lambda: view.orbit(step_deg / DEG_PER_PX, 0.0), cpu))
        scales.append(view.last[0]["scale"] if view.last else None)
    return times, scales


def run(args):
    import os

    from PySide6.QtCore import QSettings
    from PySide6.QtWidgets import QApplication

    from ..cli import has_display
    from ..core.errors import InputError
    if not has_display() and os.environ.get("QT_QPA_PLATFORM") not in ("xcb", "wayland"):
        raise InputError("$DISPLAY", "a display with OpenGL for the Compare panel (run under xvfb-run)", "none")
    os.environ.setdefault("QT_QPA_PLATFORM", "xcb")
    try:
        w, h = (int(x) for x in str(args.window_size).lower().split("x"))
    except ValueError:
        raise InputError("--window-size", "WIDTHxHEIGHT in pixels", repr(args.window_size)) from None
    app = QApplication.instance() or QApplication(["btfstudio-bench"])
    tmp = tempfile.TemporaryDirectory(prefix="btfstudio-bench-compare-")
    dataset = args.dataset
    if dataset is None:
        from ..core.geometry import sparse
        from ..core.materials import simulate_dataset
        dataset = str(Path(tmp.name) / "leather.btfd")
        simulate_dataset("leather", 48, sparse(), sparse(), dataset, seed=1)
    from ..app.context import AppContext
    from ..app.main import MainWindow
    from ..app.panels.compare import ComparePanel
    from ..app.panels.data import DataPanel
    ctx = AppContext(settings=QSettings(str(Path(tmp.name) / "s.ini"), QSettings.IniFormat))
    win = MainWindow(ctx, panels=[DataPanel, ComparePanel])
    try:
        win.resize(w, h)
        win.show()
        ctx.open_dataset(dataset)
        panel = win.show_panel("Compare")
        panel.set_layout(args.pane_count)
        panel._ensure_sources()
        if not ctx.jobs.wait_all(600):
            raise InputError(dataset, "sources prepared within 10 minutes", "still preparing")
        view = panel.view
        for _ in range(20):
            app.processEvents()
            time.sleep(0.01)
        if view.renderer is None:
            raise InputError("OpenGL context of the Compare view", "an OpenGL 3.3 context", view.gl_error or "none")
        # warm-up: programs compiled, textures uploaded, the adaptive predictor fed
        _orbit(app, view, 4, args.step)
        view.still_now()
        still = [1e3 * _frame(app, view, view.update) for _ in range(3)]
        cpu_a, cpu_f = [], []
        adaptive_t, scales = _orbit(app, view, args.frames, args.step, cpu_a)
        # baseline: the same orbit at full resolution every frame
        view.adaptive_on = False
        try:
            full_t, _ = _orbit(app, view, max(4, args.frames // 3), args.step, cpu_f)
        finally:
            view.adaptive_on = True
            view.still_now()
        fps = 1.0 / statistics.median(adaptive_t)
        base = 1.0 / statistics.median(full_t)
        from ._common import speedup
        panes = [{"title": view.title(s), "size": list(i["size"])} for s, i in zip(view.panes, view.last)]
        return {"stage": STAGE, "window": [w, h], "panes": panes, "gl": view.gl_info,
                "interactive_fps": round(fps, 2), "interactive_ms": round(1e3 / fps, 1),
                "interactive_ms_p90": round(1e3 * sorted(adaptive_t)[int(0.9 * (len(adaptive_t) - 1))], 1),
                "scales_moving": sorted({s for s in scales if s is not None}),
                "baseline": "the same orbit at full resolution every frame (no adaptive resolution)",
                "baseline_fps": round(base, 2), "still_ms": round(statistics.median(still), 1),
                "speedup": speedup(1.0 / base, 1.0 / fps), "target_fps": 10.0, "frames": args.frames,
                # CPU seconds per frame hardly depend on the machine's load: with llvmpipe's threads on one
                # free core each frame would take this long (Xvfb's own work not counted)
                "interactive_cpu_ms": round(1e3 * statistics.median(cpu_a), 1),
                "interactive_fps_one_free_core": round(1.0 / max(statistics.median(cpu_a), 1e-6), 2),
                "baseline_cpu_ms": round(1e3 * statistics.median(cpu_f), 1),
                "lp_num_threads": os.environ.get("LP_NUM_THREADS"),
                "dataset": str(dataset)}
    finally:
        win.close()
        app.processEvents()
        tmp.cleanup()
