"""A scripted look at the workstation: open a dataset, browse it, save a picture of the window.

Used by ``btfstudio gui --screenshot PNG [DATASET]`` and the demo's workstation stage (which runs it
with Qt's offscreen platform, so it needs no display). Settings go to a temporary file: a snapshot
never changes the user's recent files or window geometry.
"""
from __future__ import annotations

import tempfile
import time
from pathlib import Path


def snapshot(out, dataset=None, *, panel: str = "Data", view: int | None = None, light: int | None = None,
             pixel: tuple[int, int] | None = None, size: tuple[int, int] = (1400, 900),
             all_panels: bool = True, panels=None, timeout: float = 60.0) -> dict:
    """Open the main window, optionally on ``dataset``, show ``panel`` and save the window as PNG.

    Needs a ``QApplication`` (created by the caller).

    Parameters
    ----------
    out : path
        PNG file to write.
    dataset : path, optional
        Dataset folder to open.
    panel : str
        TITLE of the panel to show.
    view, light : int, optional
        With the Data panel: the (view, light) pair to show (default: the middle view, and the light
        a quarter of the list further on, so that their markers do not overlap).
    pixel : (int, int), optional
        With the Data panel: the pixel whose ABRDF is shown (default: the image centre).
    size : (int, int)
        Window width and height in pixels.
    all_panels : bool
        Discover every available panel (True) or build the Data panel alone.
    panels : list of str, optional
        Build only the available panels with these sidebar titles (the window's minimum size is then
        theirs, e.g. to picture one panel at 1366 × 768).
    timeout : float
        Seconds to wait for the jobs started by the browsing.

    Returns
    -------
    dict
        ``png`` path, ``panels`` (sidebar titles), ``width``, ``height``, ``seconds`` and, with a
        dataset, the ``view``, ``light`` and ``pixel`` shown and ``abrdf_shape``.
    """
    from PySide6.QtCore import QSettings
    from PySide6.QtWidgets import QApplication

    from .context import AppContext
    from .main import MainWindow

    t0 = time.perf_counter()
    tmp = tempfile.TemporaryDirectory(prefix="btfstudio-snapshot-")
    settings = QSettings(str(Path(tmp.name) / "settings.ini"), QSettings.IniFormat)
    ctx = AppContext(settings=settings)
    if panels is not None:
        from .panels import available_panels
        wanted = [str(t) for t in panels]
        classes = [c for c in available_panels() if c.TITLE in wanted]
        missing = sorted(set(wanted) - {c.TITLE for c in classes})
        if missing:
            from ..core.errors import InputError
            raise InputError("--panels", "titles of available panels "
                             f"({', '.join(c.TITLE for c in available_panels())})", ", ".join(missing))
        win = MainWindow(ctx, panels=classes)
    elif all_panels:
        win = MainWindow(ctx)
    else:
        from .panels.data import DataPanel
        win = MainWindow(ctx, panels=[DataPanel])
    result = {"png": str(out)}
    try:
        win.resize(*size)
        win.show()
        QApplication.processEvents()
        if dataset is not None:
            ctx.open_dataset(dataset)
            ctx.jobs.wait_all(timeout)
        p = win.show_panel(panel)
        if dataset is not None and hasattr(p, "show_pair"):
            ds = ctx.dataset
            nv, nl = len(ds.views), len(ds.lights)
            v = nv // 2 if view is None else int(view)
            l = (nl // 2 + nl // 4) % nl if light is None else int(light)
            p.show_pair(v, l)
            p.auto_expose()
            y, x = (ds.height // 2, ds.width // 2) if pixel is None else (int(pixel[0]), int(pixel[1]))
            job = p.set_pixel(y, x)
            if job is not None:
                job.wait(timeout)
            result.update(view=v, light=l, pixel=[y, x],
                          abrdf_shape=list(p.abrdf.shape) if getattr(p, "abrdf", None) is not None else None)
        if not ctx.jobs.wait_all(timeout):
            ctx.jobs.cancel_all()
        for _ in range(5):
            QApplication.processEvents()
            time.sleep(0.01)
        img = win.grab()
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        if not img.save(str(out), "PNG"):
            raise OSError(f"could not write {out}")
        result.update(panels=win.panel_titles(), width=img.width(), height=img.height())
    finally:
        win.close()
        win.deleteLater()
        QApplication.processEvents()
        tmp.cleanup()
    result["seconds"] = round(time.perf_counter() - t0, 3)
    return result
