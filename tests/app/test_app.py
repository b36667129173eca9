"""GUI tests of the workstation shell: main window, panels, job runner, Data panel, screenshot."""
from __future__ import annotations

import logging
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from PySide6.QtCore import QPoint, Qt, QThread
from PySide6.QtWidgets import QApplication, QMessageBox

from btfstudio.app import panels as panels_pkg
from btfstudio.app.jobs import CANCELLED, DONE, FAILED, JobRunner, format_eta
from btfstudio.app.main import MainWindow
from btfstudio.app.panels.base import Panel
from btfstudio.app.panels.data import DataPanel
from btfstudio.core.errors import Cancelled, DatasetError
from btfstudio.core.store import open_dataset

from _appdata import bumpy_dataset, pixel_value, shot_path

pytestmark = pytest.mark.gui

REPO = Path(__file__).resolve().parents[2]


def _counting_job(n, delay=0.0, progress=None, fail_at=None, started=None, release=None):
    if started is not None:
        started.set()
    for i in range(n):
        if release is not None:
            release.wait(5)
        if delay:
            time.sleep(delay)
        if fail_at is not None and i == fail_at:
            raise ValueError(f"failed at {i}")
        progress.update(i + 1, n, f"step {i + 1}/{n}")
    return {"n": n, "thread": threading.current_thread().name}


def _gated_job(n, gate, progress=None):
    for i in range(n):
        gate.acquire(timeout=10)
        progress.update(i + 1, n, f"step {i + 1} of {n}")
    return n


def _window(qtbot, ctx, panels=(DataPanel,)):
    """A main window; by default with the Data panel only, so that other panels' jobs cannot interfere.

    ``panels=None`` discovers every available panel, as the application does."""
    win = MainWindow(ctx, panels=None if panels is None else list(panels))
    qtbot.addWidget(win)
    win.show()
    qtbot.waitExposed(win)
    return win


# ----------------------------------------------------------------------------- panels / window

def test_discovery_lists_data_panel_sorted():
    found = panels_pkg.discover_panels()
    titles = [c.TITLE for c in found]
    assert "Data" in titles
    orders = [c.ORDER for c in found]
    assert orders == sorted(orders)
    assert all(issubclass(c, Panel) for c in found)
    assert not any(name == "data" for name in panels_pkg.skipped), panels_pkg.skipped


def test_sidebar_lists_only_available_panels(qtbot, ctx, monkeypatch):
    class Works(Panel):
        TITLE, ORDER = "Works", 5

    class NeedsRig(Panel):
        TITLE, ORDER = "Needs rig", 7

        @classmethod
        def available(cls):
            return False

    class Broken(Panel):
        TITLE, ORDER = "Broken", 8

        @classmethod
        def available(cls):
            raise RuntimeError("probe exploded")

    real = panels_pkg.discover_panels()
    monkeypatch.setattr(panels_pkg, "discover_panels", lambda: sorted(real + [NeedsRig, Works, Broken],
                                                                      key=lambda c: c.ORDER))
    win = _window(qtbot, ctx, panels=None)
    titles = win.panel_titles()
    assert titles[0] == "Works"                 # ORDER 5 sorts before Data (10)
    assert "Data" in titles
    assert "Needs rig" not in titles and "Broken" not in titles
    assert [p.TITLE for p in win.panels] == titles
    win.sidebar.setCurrentRow(titles.index("Data"))
    assert win.stack.currentWidget() is win.panel("Data")
    assert "left out" in win.log_dock.text()    # the broken probe is reported, not fatal


def test_main_window_menus(qtbot, ctx):
    win = _window(qtbot, ctx)
    menus = {a.text().replace("&", ""): a.menu() for a in win.menuBar().actions()}
    assert {"File", "Help"} <= set(menus)
    file_items = [a.text().replace("&", "") for a in menus["File"].actions() if a.text()]
    for needed in ("Open dataset…", "Import…", "Export…", "Recent files", "Settings…", "Quit"):
        assert needed in file_items
    assert win.act_import.isEnabled() == bool(win.import_formats)
    assert win.job_status.isHidden()            # no job yet


# ----------------------------------------------------------------------------- jobs

def test_job_reports_progress_and_delivers_on_gui_thread(qtbot, ctx):
    got, fractions = [], []
    job = ctx.jobs.submit(_counting_job, 20, delay=0.005, title="count", on_done=lambda r: got.append(
        (r, QThread.currentThread() is QApplication.instance().thread())))
    job.progressed.connect(lambda f, m, eta: fractions.append((f, m, eta)))
    assert job.wait(10)
    assert job.state == DONE and job.fraction == 1.0
    (result, on_gui), = got
    assert on_gui and result["n"] == 20
    assert result["thread"] != threading.current_thread().name      # it ran in a worker
    fs = [f for f, _, _ in fractions]
    assert fs == sorted(fs) and fs[-1] == 1.0 and len(fs) >= 2
    assert any(eta is not None for _, _, eta in fractions)


def test_job_cancel_from_status_bar(qtbot, ctx):
    win = _window(qtbot, ctx)
    errors = []
    release = threading.Event()
    job = ctx.jobs.submit(_counting_job, 10_000, delay=0.001, title="long job", on_error=errors.append,
                          on_done=lambda r: errors.append("done?!"), release=release)
    release.set()
    qtbot.waitUntil(lambda: job.fraction > 0.005, timeout=30000)
    bar = win.job_status
    assert bar.isVisible()
    assert "long job" in bar.title_label.text()
    assert bar.eta_label.text().startswith("ETA ")
    assert 0 < bar.bar.value() < 1000
    qtbot.mouseClick(bar.cancel_button, Qt.LeftButton)
    assert job.wait(10)
    assert job.state == CANCELLED
    assert len(errors) == 1 and isinstance(errors[0], Cancelled)
    assert job.fraction < 1.0
    qtbot.waitUntil(lambda: bar.isHidden(), timeout=30000)
    assert "cancelled" in win.log_dock.text()


def test_failed_job_reports_error_and_logs(qtbot, ctx):
    errors = []
    job = ctx.jobs.submit(_counting_job, 10, fail_at=3, title="bad job", on_error=errors.append)
    assert job.wait(10)
    assert job.state == FAILED and isinstance(job.error, ValueError)
    assert "failed at 3" in str(errors[0]) and "ValueError" in job.traceback
    job2 = ctx.jobs.submit(_counting_job, 5, fail_at=0, title="unhandled")   # no on_error: logged as error
    assert job2.wait(10)
    qtbot.waitUntil(lambda: any(lv == "error" and "unhandled" in m for _, lv, m, _ in ctx.records), timeout=30000)
    assert ctx.jobs.active == []


def test_jobs_queue_beyond_pool_and_cancel_queued(qtbot, qapp):
    runner = JobRunner(max_threads=1)
    started, release = threading.Event(), threading.Event()
    first = runner.submit(_counting_job, 3, started=started, release=release, title="first")
    second = runner.submit(_counting_job, 3, title="second")
    assert started.wait(5)
    assert second.state == "queued"
    second.cancel()
    release.set()
    assert runner.wait_all(10)
    assert first.state == DONE and second.state == CANCELLED
    assert runner.shutdown()


def test_function_without_progress_parameter_runs(qtbot, ctx):
    job = ctx.jobs.submit(np.add, 2, 3, title="np.add")
    job2 = ctx.jobs.submit(lambda a, b: a * b, 4, 5)
    assert job.wait(5) and job2.wait(5)
    assert (job.state, job2.state) == (DONE, DONE) and (job.result, job2.result) == (5, 20)


def test_format_eta():
    assert format_eta(None) == "--:--"
    assert format_eta(5.2) == "0:05"
    assert format_eta(125) == "2:05"
    assert format_eta(3725) == "1:02:05"


# ----------------------------------------------------------------------------- log, recent, settings

def test_log_dock_receives_python_logging_from_any_thread(qtbot, ctx):
    win = _window(qtbot, ctx)
    logging.getLogger("btfstudio.testing").warning("warned from the GUI thread")
    t = threading.Thread(target=lambda: logging.getLogger("btfstudio.testing").error("error from a worker"))
    t.start()
    t.join()
    ctx.log("a context message", "info")
    qtbot.waitUntil(lambda: "error from a worker" in win.log_dock.text(), timeout=30000)
    text = win.log_dock.text()
    assert "WARNING: warned from the GUI thread" in text and "a context message" in text
    logging.getLogger("some.other.library").info("chatter")            # below WARNING: not shown
    QApplication.processEvents()
    assert "chatter" not in win.log_dock.text()
    with pytest.raises(ValueError):
        ctx.log("x", "loud")


def test_recent_files_and_settings(qtbot, ctx, tiny_dataset, tmp_path):
    win = _window(qtbot, ctx)
    assert ctx.recent_files() == []
    ctx.open_dataset(tiny_dataset)
    assert ctx.recent_files() == [str(tiny_dataset.resolve())]
    items = [a.text() for a in win.recent_menu.actions() if a.text()]
    assert str(tiny_dataset.resolve()) in items
    for i in range(ctx.MAX_RECENT + 3):
        ctx.add_recent_file(tmp_path / f"d{i}")
    files = ctx.recent_files()
    assert len(files) == ctx.MAX_RECENT and files[0].endswith(f"d{ctx.MAX_RECENT + 2}")
    assert str(tiny_dataset.resolve()) not in files             # the oldest fell off
    ctx.settings.sync()
    again = type(ctx.settings)(ctx.settings.fileName(), ctx.settings.format())
    assert [str(v) for v in again.value("recent_files")] == files   # persisted
    from btfstudio.app.dialogs import apply_settings
    apply_settings(ctx, max_threads=1, max_recent=4, log_level="warning")
    assert ctx.jobs.pool.maxThreadCount() == 1 and ctx.MAX_RECENT == 4
    assert len(ctx.recent_files()) == 4
    apply_settings(ctx, log_level="info")
    ctx.clear_recent_files()
    assert ctx.recent_files() == []


def test_open_bad_dataset_keeps_current(qtbot, ctx, tiny_dataset, tmp_path):
    ctx.open_dataset(tiny_dataset)
    before = ctx.dataset
    (tmp_path / "junk").mkdir()
    with pytest.raises(DatasetError) as ei:
        ctx.open_dataset(tmp_path / "junk")
    assert "junk" in str(ei.value) and "btf.json" in str(ei.value)
    assert ctx.dataset is before
    errors = []
    job = ctx.open_dataset_job(tmp_path / "nowhere", on_error=errors.append)
    assert job.wait(5) and job.state == FAILED and isinstance(errors[0], DatasetError)
    assert ctx.dataset is before


# ----------------------------------------------------------------------------- Data panel

def test_data_panel_browses_image_and_abrdf(qtbot, ctx, tiny_dataset):
    win = _window(qtbot, ctx)
    panel = win.show_panel("Data")
    job = panel.open_path(tiny_dataset)
    assert job.wait(10) and job.state == DONE
    assert ctx.dataset is not None and panel.ds is ctx.dataset
    ds = open_dataset(tiny_dataset)
    nv, nl = ds.n_views, ds.n_lights
    assert panel.view_list.count() == nv and panel.light_list.count() == nl
    t, p = ds.views.angles_deg[9]
    assert panel.view_list.item(9).text() == f"9: θ {t:.0f}° φ {p:.0f}°"
    info = panel.info_rows()
    assert info["views"] == str(nv) and info["height"] == "6" and info["material"] == "tiny-test"

    # browse an image by (view, light) through the pickers
    panel.view_list.setCurrentRow(3)
    panel.light_list.setCurrentRow(11)
    assert (panel.view, panel.light) == (3, 11)
    np.testing.assert_array_equal(panel.image, ds.read_image(3, 11))
    assert "view 3" in panel.image_title.text() and "light 11" in panel.image_title.text()
    assert panel.polar.selected == {"view": 3, "light": 11}
    assert panel.image_canvas.image_shape == (6, 8)

    # exposure changes the picture, not the data
    qimg_before = panel.image_canvas._image.copy()
    panel.set_exposure(panel.stops + 2.0)
    assert panel.image_canvas._image != qimg_before
    np.testing.assert_array_equal(panel.image, ds.read_image(3, 11))

    # click a pixel: its ABRDF is read in a job and shown as the view x light image (fig. 2.4)
    ctx.jobs.wait_all(10)
    y, x = 4, 5
    pos = panel.image_canvas.pixel_to_widget(y, x)
    qtbot.mouseClick(panel.image_canvas, Qt.LeftButton, pos=QPoint(int(pos.x()), int(pos.y())))
    assert panel.pixel == (y, x)
    assert panel.abrdf_job.wait(10) and panel.abrdf_job.state == DONE
    a = panel.abrdf
    assert a.shape == (nl, nv, 3) and panel.abrdf_pixel == (y, x)
    vv, ll = np.meshgrid(np.arange(nv), np.arange(nl))
    for c in range(3):
        np.testing.assert_allclose(a[..., c], pixel_value(vv, ll, y, x, c), rtol=1e-6)
    assert panel.abrdf_canvas.image_shape == (nl, nv)
    assert panel.abrdf_canvas.row_separators == [1, 7] == panel.abrdf_canvas.col_separators  # sparse rings

    # a click on the ABRDF picks that (view, light) pair: column = view, row = light
    pos = panel.abrdf_canvas.pixel_to_widget(2, 6)
    qtbot.mouseClick(panel.abrdf_canvas, Qt.LeftButton, pos=QPoint(int(pos.x()), int(pos.y())))
    assert (panel.view, panel.light) == (6, 2)
    assert panel.view_list.currentRow() == 6 and panel.light_list.currentRow() == 2
    np.testing.assert_array_equal(panel.image, ds.read_image(6, 2))

    ctx.close_dataset()
    assert panel.view_list.count() == 0 and panel.image is None
    ds.close()


def test_data_panel_shows_missing_images(qtbot, ctx, tmp_path):
    from btfstudio.core.geometry import sparse
    from btfstudio.core.store import create_dataset
    path = tmp_path / "partial.btfds"
    with create_dataset(path, sparse(), sparse(), 4, 4) as ds:
        ds.write_image(0, 0, np.full((4, 4, 3), 0.5, np.float32))
    win = _window(qtbot, ctx)
    panel = win.panel("Data")
    ctx.open_dataset(path)
    panel.show_pair(1, 1)                       # never written
    assert np.isnan(panel.image).all() and "100% missing" in panel.image_title.text()
    assert panel.abrdf_job.wait(10) and panel.abrdf_job.state == DONE
    assert np.isfinite(panel.abrdf[0, 0]).all() and np.isnan(panel.abrdf[1, 1]).all()


def test_import_job_opens_the_dataset(qtbot, ctx, tiny_dataset, tmp_path):
    from btfstudio.app import importers
    fmt = {f.name: f for f in importers.available_formats()}.get("utia")
    if fmt is None:
        pytest.skip("the UTIA reader (btfstudio.core.formats.utia) is not installed")
    from btfstudio.core.formats.utia import export_utia
    with open_dataset(tiny_dataset) as src:
        export_utia(src, tmp_path / "utia", encoding="exr")
    win = _window(qtbot, ctx)
    job = win.start_import(fmt, tmp_path / "utia", tmp_path / "imported.btfds")
    assert job.wait(20), job
    assert job.state == DONE, job.error
    assert ctx.dataset is not None and Path(ctx.dataset.path) == tmp_path / "imported.btfds"
    with open_dataset(tiny_dataset) as src:
        np.testing.assert_allclose(ctx.dataset.read_image(2, 3), src.read_image(2, 3), rtol=1e-3, atol=1e-4)
    bad = win.start_import(fmt, tmp_path / "nothing-here", tmp_path / "never.btfds")
    assert bad.wait(10) and bad.state == FAILED
    assert not (tmp_path / "never.btfds").exists()
    box = win.findChild(QMessageBox, "btfstudio_message")          # shown without blocking the loop
    assert box is not None and "nothing-here" in box.text()
    box.close()


def test_gui_command_checks_its_argument(tmp_path):
    from btfstudio.cli import build_parser
    from btfstudio.core.errors import InputError
    args = build_parser().parse_args(["gui", str(tmp_path / "missing")])
    with pytest.raises(InputError) as ei:
        args.func(args)
    assert "missing" in str(ei.value)


# ----------------------------------------------------------------------------- screenshot

def test_screenshot_main_window(qtbot, ctx, tmp_path):
    path = bumpy_dataset(tmp_path / "bumpy.btfds")
    win = _window(qtbot, ctx, panels=None)      # the real sidebar
    win.resize(1400, 900)
    panel = win.show_panel("Data")
    ctx.open_dataset(path)
    panel.show_pair(5, 9)
    panel.auto_expose()
    job = panel.set_pixel(20, 30)
    assert job.wait(10)
    ctx.jobs.wait_all(10)
    gate = threading.Semaphore(0)
    running = ctx.jobs.submit(_gated_job, 100, gate, title="Example job")
    for _ in range(35):          # let the job make 35 of its 100 steps, then hold it for the picture
        gate.release()
    qtbot.waitUntil(lambda: running.fraction >= 0.35, timeout=30000)
    qtbot.waitUntil(lambda: win.job_status.isVisible(), timeout=30000)
    QApplication.processEvents()
    out = shot_path("main_window.png")
    out.parent.mkdir(parents=True, exist_ok=True)
    img = win.grab()
    assert img.width() >= 1000 and img.height() >= 600
    assert img.save(str(out))
    assert out.stat().st_size > 10_000
    running.cancel()
    gate.release()
    assert running.wait(10) and running.state == CANCELLED


def test_import_dialog_detects_format_and_collects_options(qtbot, ctx, tiny_dataset, tmp_path):
    from btfstudio.app import importers
    from btfstudio.app.dialogs import ImportDialog
    formats = importers.available_formats()
    if "utia" not in [f.name for f in formats]:
        pytest.skip("the UTIA reader is not installed")
    from btfstudio.core.formats.utia import export_utia
    with open_dataset(tiny_dataset) as src:
        export_utia(src, tmp_path / "folder", views=[0, 1], lights=[0, 1])
    dlg = ImportDialog(ctx, formats)
    qtbot.addWidget(dlg)
    ok = dlg.buttons.button(dlg.buttons.StandardButton.Ok)
    assert not ok.isEnabled()
    dlg.format.setCurrentIndex(len(formats) - 1)
    dlg.set_source(tmp_path / "folder")
    assert dlg.chosen.name == "utia"                               # detected from the content
    assert dlg.contents.text().startswith("utia: 2 views × 2 lights of ")
    dlg2 = ImportDialog(ctx, formats)
    qtbot.addWidget(dlg2)
    (tmp_path / "junk.btf").write_bytes(b"!nope")
    dlg2.set_source(tmp_path / "junk.btf")
    assert dlg2.contents.text().startswith("cannot be read: ") and "junk.btf" in dlg2.contents.text()
    assert dlg.out_path == str(tmp_path / "folder.btfd") and ok.isEnabled()
    assert dlg.options == {"dtype": "float32", "resize": "area"}
    dlg.size.setText("4x5")
    dlg.dtype.setCurrentText("float16")
    assert dlg.options == {"dtype": "float16", "resize": "area", "size": "4x5"}
    win = _window(qtbot, ctx)
    job = win.start_import(dlg.chosen, dlg.src_path, dlg.out_path, options=dlg.options)
    assert job.wait(20) and job.state == DONE, job.error
    ds = ctx.dataset
    assert (ds.height, ds.width, ds.meta["dtype"], ds.n_views, ds.n_lights) == (4, 5, "float16", 2, 2)


def test_log_level_setting_filters_btfstudio_messages(qtbot, ctx):
    from btfstudio.app.dialogs import apply_settings
    win = _window(qtbot, ctx)
    ctx.log("hidden detail", "debug")
    apply_settings(ctx, log_level="debug")
    ctx.log("shown detail", "debug")
    apply_settings(ctx, log_level="info")
    qtbot.waitUntil(lambda: "shown detail" in win.log_dock.text(), timeout=30000)
    assert "hidden detail" not in win.log_dock.text()


def test_run_app_opens_dataset_and_returns(qtbot, qapp, tiny_dataset, monkeypatch):
    # The event loop itself is replaced: once QApplication.exec() has returned in a process, later
    # QEventLoop-based waits (qtbot.waitUntil) stop delivering queued signals for the other tests.
    import btfstudio.app.main as app_main
    seen = {}

    def fake_exec(app):
        assert app is qapp
        wins = [w for w in QApplication.topLevelWidgets() if isinstance(w, MainWindow) and w.isVisible()]
        seen["titles"] = [w.windowTitle() for w in wins]
        seen["datasets"] = [w.ctx.dataset.path if w.ctx.dataset else None for w in wins]
        seen["panels"] = [w.panel_titles() for w in wins]
        return 0

    monkeypatch.setattr(app_main, "_exec", fake_exec)
    assert app_main.run_app(["btfstudio"], dataset=str(tiny_dataset)) == 0
    assert any("tiny.btfds" in t for t in seen["titles"])
    assert Path(tiny_dataset) in [Path(p) for p in seen["datasets"] if p]
    assert all("Data" in titles for titles in seen["panels"])
    assert not any(isinstance(w, MainWindow) and w.isVisible() for w in QApplication.topLevelWidgets())


def test_export_job_writes_the_current_dataset(qtbot, ctx, tiny_dataset, tmp_path):
    from btfstudio.app import importers
    fmts = {f.name: f for f in importers.available_exports()}
    if "utia" not in fmts:
        pytest.skip("the UTIA writer is not installed")
    win = _window(qtbot, ctx)
    assert not win.act_export.isEnabled()
    ctx.open_dataset(tiny_dataset)
    assert win.act_export.isEnabled()
    job = win.start_export(fmts["utia"], tmp_path / "out_utia", options={"encoding": "exr", "bogus": 1})
    assert job.wait(20) and job.state == DONE, job.error
    from btfstudio.core.formats.utia import import_utia
    import_utia(tmp_path / "out_utia", tmp_path / "back.btfd")
    with open_dataset(tmp_path / "back.btfd") as back, open_dataset(tiny_dataset) as src:
        assert (back.n_views, back.n_lights) == (src.n_views, src.n_lights)
        np.testing.assert_allclose(back.read_image(4, 7), src.read_image(4, 7), rtol=1e-3, atol=1e-4)


def test_ended_jobs_release_inputs_and_old_results(qtbot, qapp):
    runner = JobRunner(max_threads=1)
    big = np.ones(1000)
    jobs = [runner.submit(lambda a, i: a * i, big, i) for i in range(runner.keep_results + 3)]
    assert runner.wait_all(10)
    assert all(j.state == DONE and j.args is None and j.fn is None for j in jobs)
    assert all(j.result is None for j in jobs[:3])
    np.testing.assert_array_equal(jobs[-1].result, big * (len(jobs) - 1))
    assert runner.shutdown()


def test_dropped_paths_open_or_import(qtbot, ctx, tiny_dataset, tmp_path):
    win = _window(qtbot, ctx)
    junk = tmp_path / "notes.txt"
    junk.write_text("hello")
    started = win.open_paths([tiny_dataset, junk])
    assert started == ["opened", None] and Path(ctx.dataset.path) == tiny_dataset
    if "utia" in [f.name for f in win.import_formats]:
        from btfstudio.core.formats.utia import export_utia
        with open_dataset(tiny_dataset) as src:
            export_utia(src, tmp_path / "drop", views=[0], lights=[0, 1])
        (tmp_path / "drop.btfd").mkdir()                          # taken: the import picks another name
        job, = win.open_paths([tmp_path / "drop"])
        assert job.wait(20) and job.state == DONE, job.error
        assert Path(ctx.dataset.path) == tmp_path / "drop-2.btfd"


def test_data_panel_saves_pictures(qtbot, ctx, tiny_dataset, tmp_path):
    from btfstudio.core.colour import to_srgb8
    win = _window(qtbot, ctx)
    panel = win.panel("Data")
    ctx.open_dataset(tiny_dataset)
    panel.show_pair(2, 4)
    panel.set_exposure(3.0)
    assert panel.abrdf_job.wait(10)
    p = panel.save_picture("image", tmp_path / "img.png")
    import cv2
    got = cv2.cvtColor(cv2.imread(str(p)), cv2.COLOR_BGR2RGB)
    with open_dataset(tiny_dataset) as ds:
        np.testing.assert_array_equal(got, to_srgb8(ds.read_image(2, 4), 2.0 ** 3))
    q = panel.save_picture("abrdf", tmp_path / "abrdf.png", cell=4)
    assert cv2.imread(str(q)).shape == (15 * 4, 15 * 4, 3)


def test_submit_from_a_worker_thread_is_refused(qtbot, ctx):
    def inner(progress=None):
        return ctx.jobs.submit(np.add, 1, 2)
    errors = []
    job = ctx.jobs.submit(inner, on_error=errors.append)
    assert job.wait(5) and job.state == FAILED
    assert isinstance(errors[0], RuntimeError) and "GUI thread" in str(errors[0])


def test_gui_screenshot_command(qapp, tiny_dataset, tmp_path, capsys):
    import json
    from btfstudio.cli import main
    png = tmp_path / "w.png"
    code = main(["gui", str(tiny_dataset), "--screenshot", str(png), "--data-only", "--view-index", "3",
                 "--light-index", "8", "--pixel", "2,5", "--window-size", "1400x900", "--json"])
    assert code == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert (res["view"], res["light"], res["pixel"], res["abrdf_shape"]) == (3, 8, [2, 5], [15, 15, 3])
    assert res["panels"] == ["Data"] and res["width"] == 1400 and png.stat().st_size > 5000
    # --view / --light are directions θ,φ in degrees, as everywhere: the dataset's nearest is shown
    with open_dataset(tiny_dataset) as ds:
        (tv, pv), (tl, pl) = ds.views.angles_deg[3], ds.lights.angles_deg[8]
    code = main(["gui", str(tiny_dataset), "--screenshot", str(png), "--data-only", "--view", f"{tv + 1},{pv}",
                 "--light", f"{tl},{pl - 1}", "--window-size", "1300x800", "--json"])
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert code == 0 and (res["view"], res["light"], res["width"]) == (3, 8, 1300)
    assert main(["gui", str(tiny_dataset), "--screenshot", str(png), "--pixel", "2;5"]) == 2


def test_recent_menus_open_the_dataset(qtbot, ctx, tiny_dataset):
    ctx.add_recent_file(tiny_dataset)
    win = _window(qtbot, ctx)
    panel = win.panel("Data")
    [a for a in panel.recent_menu.actions() if a.text()][0].trigger()      # Data panel ▸ Recent
    assert ctx.jobs.wait_all(10) and Path(ctx.dataset.path) == tiny_dataset
    ctx.close_dataset()
    [a for a in win.recent_menu.actions() if a.text() == str(tiny_dataset.resolve())][0].trigger()  # File ▸ Recent
    assert Path(ctx.dataset.path) == tiny_dataset
    [a for a in win.recent_menu.actions() if a.text() == "Clear list"][0].trigger()
    assert ctx.recent_files() == [] and not panel.recent_button.isEnabled()


def test_run_app_reopens_last_dataset_when_asked(qtbot, qapp, tiny_dataset, monkeypatch):
    from PySide6.QtCore import QSettings
    import btfstudio.app.main as app_main
    s = QSettings("BTFStudio", "BTFStudio")              # the user's settings (isolated by conftest)
    s.setValue("startup/reopen_last", True)
    s.setValue("startup/last_dataset", str(tiny_dataset))
    s.sync()
    seen = []
    monkeypatch.setattr(app_main, "_exec", lambda app: seen.extend(
        w.ctx.dataset.path for w in QApplication.topLevelWidgets()
        if isinstance(w, MainWindow) and w.isVisible() and w.ctx.dataset is not None) or 0)
    assert app_main.run_app(["btfstudio"]) == 0
    assert [Path(p) for p in seen] == [tiny_dataset]


def test_size_text():
    from btfstudio.app.widgets import size_text
    assert [size_text(n) for n in (0, 1000, 19200, 15925248, 81 * 81 * 256 * 256 * 3, 200 * 1024, 5 * 2 ** 40)] == \
        ["0 B", "1000 B", "18.8 KiB", "15.2 MiB", "1.2 GiB", "200 KiB", "5 TiB"]


def test_import_job_reads_a_photometric_set(qtbot, ctx, tmp_path):
    """The Import dialog's photometric format: a DiLiGenT folder imported in a background job, mask and
    ground truth stored, the same core importer as ``btfstudio import photometric``."""
    import sys
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from _psfixtures import scene, write_diligent
    from btfstudio.app import importers
    fmt = {f.name: f for f in importers.available_formats()}["photometric"]
    src = write_diligent(tmp_path / "capPNG", scene(24, 26, n=8))
    assert importers.detect_format(src) == "photometric"
    assert importers.describe_source(src).startswith("photometric: 1 views × 8 lights of 24×26 px")
    win = _window(qtbot, ctx)
    job = win.start_import(fmt, src, tmp_path / "ps.btfd")
    assert job.wait(20), job
    assert job.state == DONE, job.error
    assert ctx.dataset is not None and ctx.dataset.has_derived("mask") and ctx.dataset.has_derived("ground_truth")
