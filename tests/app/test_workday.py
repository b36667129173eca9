"""A day's work through the workstation (issue 21): the walk from a virtual material to fitted models using only
the hand-offs between panels (no path is typed), and the items the walk does not reach on its happy path:

* provenance chosen and shown (item 3): the MRF panel refuses a flat range map unless confirmed, flags an
  unreviewed segmentation when a reviewed one exists, records what it used (``btfstudio info`` shows it);
  shape from shading under a head-on light is refused unless confirmed;
* one error path (item 6): a truncated derived file gives a message in the panel naming it, and the panel
  stays usable; a bad Capture field names the field, what was expected and what was found;
* closing and partial data (item 7): closing with a running job asks, names it and says it resumes; a
  cancelled simulation says so in its panel; a partial dataset shows a banner of what is missing;
* segmentation review (item 9): Save needs a reviewer's name; the hover label follows an edit; the cluster
  list shows every cluster.

Tiny data throughout (32² materials, sparse or 5 × 5 plans).
"""
from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
from PySide6.QtCore import QTimer
from PySide6.QtWidgets import QApplication, QMessageBox

from btfstudio.core.errors import NumericalWarning

pytestmark = pytest.mark.gui


# ---------------------------------------------------------------------------------------------- helpers
def _window(qtbot, ctx, tmp_path):
    from btfstudio.app.main import MainWindow
    ctx.settings.setValue("paths/work", str(tmp_path / "work"))
    win = MainWindow(ctx)
    qtbot.addWidget(win)
    win.resize(1366, 768)
    win.show()
    qtbot.waitExposed(win)
    return win


def _sparse_dataset(path, size=32, preset="leather", segmentation=True):
    """A sparse × sparse simulated dataset, optionally with a 3-subspace segmentation by light elevation."""
    from btfstudio.core import geometry, materials, segment
    from btfstudio.core.store import open_dataset
    materials.simulate_dataset(preset, size, geometry.sparse(), geometry.sparse(), path, seed=1).close()
    if segmentation:
        with open_dataset(path, "a") as ds:
            group = np.digitize(ds.lights.angles_deg[:, 0], [20.0, 50.0])
            index = np.repeat(group[None, :], ds.n_views, axis=0).astype(np.int32)
            reps = np.array([[0, int(np.flatnonzero(group == g)[0])] for g in range(3)], np.int32)
            segment.save_segmentation(ds, segment.Segmentation(index=index, representatives=reps))
    return path


def _answer_next_box(button_text: str, seen: list):
    """Click the button ``button_text`` of the next modal message box (and note its text in ``seen``)."""
    def click():
        box = QApplication.activeModalWidget()
        if not isinstance(box, QMessageBox):
            QTimer.singleShot(50, click)
            return
        seen.append(box.text())
        for b in box.buttons():
            if b.text().replace("&", "") == button_text:
                b.click()
                return
        seen.append(f"no button {button_text!r} in {[b.text() for b in box.buttons()]}")
        box.reject()
    QTimer.singleShot(50, click)


# ---------------------------------------------------------------------------------------------- the walk
def test_walk_materials_to_models_by_hand_offs(qtbot, ctx, tmp_path):
    """Materials → Capture → Rectify → Range maps → Segmentation review → Models → Compare, with no path typed: each
    panel takes what the previous one offers. The MRF model records the reviewed segmentation and the range
    map chosen in Range maps, although newer versions of both exist (a flat SFS range map, an unreviewed
    re-run)."""
    from btfstudio.commands.info import describe
    win = _window(qtbot, ctx, tmp_path)

    # Materials: choose the material; its preview offers it to Capture
    mat = win.show_panel("Materials")
    mat.preset_combo.setCurrentIndex(mat.preset_combo.findText("leather"))
    mat.size_spin.setValue(32)
    mat.seed_spin.setValue(3)
    assert mat.wait_idle(60)
    assert ctx.offered("material") == {"preset": "leather", "size": 32, "seed": 3, "relief": 1.0}

    # Capture: the simulated rig takes the material; the session folder is filled in
    cap = win.show_panel("Capture")
    assert cap.material_combo.currentText() == "leather"
    assert (cap.material_size_spin.value(), cap.material_seed_spin.value()) == (32, 3)
    cap.frame_edit.setText("320x240")
    cap.scale_spin.setValue(0.001)
    cap.plan_combo.setCurrentText("rings:0/1,45/4")
    session = Path(cap.out_edit.text())
    assert session.parent == tmp_path / "work" / "sessions" and not session.exists()
    assert cap.connect_rig() is not None
    job = cap.start()
    assert job is not None and job.wait(180) and cap.state == "done", cap.progress_label.text()
    assert ctx.offered("session") == str(session.resolve())

    # Rectify: offers that session with an output beside it; rectifies; opens the dataset
    rect = win.show_panel("Rectify")
    assert Path(rect.session_edit.text()).resolve() == session.resolve()
    out = Path(rect.out_edit.text())
    assert out == rect.default_out(session) and "25 frames" in rect.stats_label.text()
    assert rect.colour_combo.currentData() == "wb"                  # white-balanced by default
    rect.size_spin.setValue(32)
    job = rect.run_rectify()
    assert job.wait(240), rect.stats_label.text()
    qtbot.waitUntil(lambda: ctx.dataset is not None and Path(ctx.dataset.path).resolve() == out.resolve(),
                    timeout=30000)
    ds = ctx.dataset
    assert ds.material == "leather" and ds.colour_space == "linear-camera-wb"   # honest
    cap.disconnect_rig()

    # Range maps: photometric stereo (v1) is chosen; a head-on SFS (flat, v2) is newer
    rm = win.show_panel("Range maps")
    assert rm.compute().wait(120)
    qtbot.waitUntil(lambda: rm.result is not None, timeout=30000)
    assert rm.shown_version == 1 and not ds.load_derived("range_map", 1).attrs["flat"]
    head_on = int(np.argmin(ds.lights.theta_deg))
    assert rm.compute_sfs(light=head_on, confirm=True).wait(120)
    qtbot.waitUntil(lambda: rm.shown_version == 2, timeout=30000)
    assert ds.load_derived("range_map", 2).attrs["flat"] and rm.message_bar.level == "warning"
    rm.stored_combo.setCurrentIndex(rm.stored_combo.findData(1))
    rm.stored_combo.activated.emit(rm.stored_combo.currentIndex())    # the user picks v1 again
    assert rm.shown_version == 1 and ctx.offered("range_map")["version"] == 1

    # Segmentation: run, review (an edit), save under a name (v2); then an unreviewed re-run (v3)
    seg = win.show_panel("Segmentation")
    assert seg.run_segmentation(clusters=3).wait(120)
    qtbot.waitUntil(lambda: seg.version == 1, timeout=30000)
    seg.set_representative(tuple(int(x) for x in np.argwhere(seg.review.index == 0)[-1]))
    assert not seg.save_button.isEnabled()                           # no reviewer yet
    seg.reviewer_edit.setText("A. Reviewer")
    assert seg.save_button.isEnabled() and seg.save_review() == 2
    assert seg.run_segmentation(clusters=4).wait(120)
    qtbot.waitUntil(lambda: seg.version == 3, timeout=30000)

    # Models: MRF: the inputs are the reviewed segmentation and the chosen range map, not the newest ones
    mrf = win.show_panel("Models: MRF")
    assert mrf.segmentation_version() == 2 and mrf.range_map_version() == 1
    assert not mrf.input_problems()
    mrf.levels_spin.setValue(2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumericalWarning)
        job = mrf.accept()
        assert job is not None and job.wait(180)
    qtbot.waitUntil(lambda: mrf.accepted and mrf.model is not None, timeout=30000)
    inputs = mrf.model.attrs["inputs"]
    assert inputs["segmentation"]["version"] == 2 and inputs["segmentation"]["reviewed"]
    assert inputs["segmentation"]["reviewer"] == "A. Reviewer"
    assert inputs["range_map"]["version"] == 1 and not inputs["range_map"]["flat"]
    assert "segmentation v2 (reviewed by A. Reviewer), range map v1" in mrf.summary_label.text()
    info = describe(mrf.model.path)                                  # btfstudio info MODEL shows them too
    assert info["inputs"]["segmentation"]["version"] == 2 and info["inputs"]["range_map"]["version"] == 1
    assert ctx.offered("model")["path"] == str(mrf.model.path)

    # Models: reflectance: fits the same dataset, shows its size and compression, is offered
    refl = win.show_panel("Models: reflectance")
    job = refl.run_fit("lm", max_iter=5)
    assert job.wait(180)
    qtbot.waitUntil(lambda: "lm" in refl.models, timeout=30000)
    assert refl.sizes["lm"]["bytes"] > 0 and ":1" in refl.status_label.text()
    assert Path(ctx.offered("model")["path"]).parent.name == "model-lm"
    assert Path(refl.models["lm"].path).resolve().parents[2] == out.resolve()

    # Compare: lists the models just fitted (no reopening), its default panes show them
    if "Compare" in win.panel_titles():
        comp = win.panel("Compare")
        entries = comp.entries
        assert Path(entries["mrf"].material.path).resolve() == Path(mrf.model.path).resolve()
        assert Path(entries["lm"].material.path).resolve() == Path(refl.models["lm"].path).resolve()
        assert {"mrf", "lm"} <= {s.a for s in comp.specs}
    win._closing_confirmed = True


# ---------------------------------------------------------------------------------------------- item 3
def test_mrf_refuses_a_flat_range_map_unless_confirmed(qtbot, ctx, tmp_path):
    from btfstudio.app.panels.models_mrf import ModelsMRFPanel
    from btfstudio.core import rangemap as R
    from btfstudio.core import segment as S
    from btfstudio.core.store import open_dataset
    path = _sparse_dataset(tmp_path / "d.btfd")
    R.range_map_from_dataset(path, robust=True)                       # v1: relief
    R.sfs_from_dataset(path, view=0, light=0)                         # v2: head-on SFS, flat
    with open_dataset(path, "a") as ds:                               # a reviewed segmentation, then a newer run
        seg, _ = S.load_segmentation(ds, 1)
        S.SegmentationReview(seg, base_version=1).save(ds, "Ada")    # v2 reviewed
        S.save_segmentation(ds, seg)                                   # v3 not reviewed
    ctx.open_dataset(path)
    p = ModelsMRFPanel(ctx)
    qtbot.addWidget(p)
    p.show()
    qtbot.waitExposed(p)
    # defaults: the reviewed segmentation, the latest range map that is not flat
    assert p.segmentation_version() == 2 and p.range_map_version() == 1 and not p.input_problems()
    assert "FLAT" in p.rm_combo.itemText(p.rm_combo.findData(2))
    assert "NOT reviewed" in p.seg_combo.itemText(p.seg_combo.findData(3))
    # choose the flat one and the unreviewed one: both flagged before use, the fit refused with a message
    for combo, v in ((p.rm_combo, 2), (p.seg_combo, 3)):
        combo.setCurrentIndex(combo.findData(v))
        combo.activated.emit(combo.currentIndex())
    probs = p.input_problems()
    assert any("range map v2 is flat" in x for x in probs) and any("segmentation v3 is not reviewed" in x for x in probs)
    assert p.flags_label.isVisible() and "flat" in p.flags_label.text()
    assert p.fit(confirm=False) is None and p.model is None
    assert p.message_bar.level == "warning" and "Not fitted" in p.message_bar.text and "flat" in p.message_bar.text
    # asked when visible: No refuses
    seen = []
    _answer_next_box("No", seen)
    assert p.fit() is None and seen and "flat" in seen[0]
    # confirmed: fitted with them, and the model records them as they were
    p.levels_spin.setValue(1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumericalWarning)
        job = p.fit(confirm=True)
        assert job is not None and job.wait(120)
    qtbot.waitUntil(lambda: p.model is not None, timeout=30000)
    inp = p.model.attrs["inputs"]
    assert inp["range_map"]["version"] == 2 and inp["range_map"]["flat"]
    assert inp["segmentation"]["version"] == 3 and not inp["segmentation"]["reviewed"]
    assert "range map v2 (sfs, FLAT)" in p.summary_label.text() and "not reviewed" in p.summary_label.text()


def test_head_on_sfs_is_refused_unless_confirmed(qtbot, ctx, tmp_path):
    from btfstudio.app.panels.rangemap import RangeMapPanel
    path = _sparse_dataset(tmp_path / "d.btfd", segmentation=False)
    ctx.open_dataset(path)
    p = RangeMapPanel(ctx)
    qtbot.addWidget(p)
    p.show()
    qtbot.waitExposed(p)
    assert p.ds.lights.theta_deg[p.sfs_light()] >= 10                # the default SFS light is not head-on
    p.set_lights([0, 3])                                              # light 0 is head-on
    p.sfs_light_combo.setCurrentIndex(p.sfs_light_combo.findData(0))
    assert "head-on" in p.sfs_light_combo.currentText() and "flat" in p.sfs_warning.text()
    assert p.compute_sfs(confirm=False) is None and not p.ds.has_derived("range_map")
    assert p.message_bar.level == "warning" and "not run" in p.message_bar.text
    job = p.compute_sfs(confirm=True)
    assert job.wait(60)
    qtbot.waitUntil(lambda: p.result is not None, timeout=30000)
    assert p.ds.load_derived("range_map").attrs["flat"] and "flat" in p.message_bar.text
    assert any("head-on" in w for w in p.result.warnings)


def test_info_shows_the_inputs_of_a_model(ctx, tmp_path):
    import json
    import subprocess
    import sys
    from btfstudio.core.models.mrf.model import fit_btf_model
    from btfstudio.core import rangemap as R
    path = _sparse_dataset(tmp_path / "d.btfd")
    R.range_map_from_dataset(path, robust=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumericalWarning)
        m = fit_btf_model(path, "car2d", n_levels=1, segmentation_version=1, range_map_version=1)
    out = subprocess.run([sys.executable, "-m", "btfstudio", "info", str(m.path), "--json"], capture_output=True,
                         text=True, check=True, cwd=str(Path(__file__).resolve().parents[2]))
    info = json.loads(out.stdout.strip().splitlines()[-1])
    assert info["inputs"]["segmentation"]["version"] == 1 and info["inputs"]["range_map"]["version"] == 1
    assert info["inputs"]["range_map"]["method"] == "dct"


# ---------------------------------------------------------------------------------------------- item 6
def test_truncated_range_map_gives_a_message_and_the_panel_stays_usable(qtbot, ctx, tmp_path):
    from btfstudio.app.panels.rangemap import RangeMapPanel
    from btfstudio.core import rangemap as R
    path = _sparse_dataset(tmp_path / "d.btfd", segmentation=False)
    R.range_map_from_dataset(path, robust=True)
    f = path / "derived" / "range_map" / "001" / "height.npy"
    f.write_bytes(f.read_bytes()[:40])                                # truncated mid-header
    ctx.open_dataset(path)
    p = RangeMapPanel(ctx)
    qtbot.addWidget(p)
    p.show()
    qtbot.waitExposed(p)
    assert p.message_bar.level == "error" and str(f) in p.message_bar.text
    assert "expected a complete .npy array" in p.message_bar.text and "found" in p.message_bar.text
    assert p.stored_combo.count() == 1 and p.canvases["height"].image_shape == (0, 0)
    # the pickers are not blocked: the view combo drives the polar plot, the light list the buttons
    p.view_combo.setCurrentIndex(3)
    assert p.polar.selected["view"] == 3
    p.set_lights([0, 1, 2, 5])
    assert p.compute_button.isEnabled()
    job = p.compute()
    assert job.wait(60)
    qtbot.waitUntil(lambda: p.result is not None, timeout=30000)
    assert p.shown_version == 2 and p.canvases["height"].image_shape == (32, 32)
    assert p.message_bar.level in ("", "info", "success")


def test_truncated_segmentation_gives_a_message(qtbot, ctx, tmp_path):
    from btfstudio.app.panels.segmentation import SegmentationPanel
    path = _sparse_dataset(tmp_path / "d.btfd")
    f = path / "derived" / "segmentation" / "001" / "index.npy"
    f.write_bytes(f.read_bytes()[:70])
    ctx.open_dataset(path)
    p = SegmentationPanel(ctx)
    qtbot.addWidget(p)
    assert p.review is None and p.message_bar.level == "error" and str(f) in p.message_bar.text
    assert p.run_button.isEnabled()                                   # a new run is still possible


def test_bad_capture_field_names_what_was_expected(qtbot, ctx):
    from btfstudio.app.panels.capture import CapturePanel
    p = CapturePanel(ctx)
    qtbot.addWidget(p)
    p.frame_edit.setText("abcx240")
    assert p.connect_rig() is None and p.controller is None
    t = p.message_bar.text
    assert p.message_bar.level == "error" and "frame size" in t and "WIDTHxHEIGHT" in t and "'abcx240'" in t
    assert "invalid literal" not in t
    p.frame_edit.setText("320x240")
    p.urls_edit.setText("{robot: 1")
    assert p.connect_rig() is None and "device URLs" in p.message_bar.text and "JSON" in p.message_bar.text
    p.shutdown()


# ---------------------------------------------------------------------------------------------- item 7
def test_closing_with_a_running_job_asks_and_says_it_resumes(qtbot, ctx, tmp_path):
    import threading
    win = _window(qtbot, ctx, tmp_path)
    data = win.panel("Data")
    gate = threading.Event()

    def long_job(progress=None):
        for i in range(10_000):
            progress.update(i, 10_000, "working")
            if gate.wait(0.01):
                return i

    job = data.run_job(long_job, title="Long simulation")
    qtbot.waitUntil(lambda: job.state == "running", timeout=10000)
    seen = []
    _answer_next_box("Cancel", seen)
    win.close()
    assert win.isVisible() and job.state == "running"                # Cancel: nothing closed, nothing stopped
    assert "Long simulation" in seen[0] and "resume" in seen[0]
    _answer_next_box("Stop and close", seen)
    win.close()
    assert not win.isVisible()
    assert job.wait(30) and job.state == "cancelled"
    gate.set()


def test_cancelled_simulation_says_so_in_the_panel(qtbot, ctx, tmp_path):
    from btfstudio.app.panels.materials import MaterialsPanel
    ctx.settings.setValue("paths/work", str(tmp_path))
    p = MaterialsPanel(ctx)
    qtbot.addWidget(p)
    p.show()
    qtbot.waitExposed(p)
    p.size_spin.setValue(32)
    assert p.wait_idle(60)
    assert Path(p.out_edit.text()).parent == tmp_path                 # filled in, in the work folder
    job = p.simulate(directions="medium")
    qtbot.waitUntil(lambda: job.fraction > 0.0, timeout=60000)
    p.job_bar().cancel_button.click()
    assert job.wait(60) and job.state == "cancelled"
    assert p.message_bar.level == "info" and "cancelled" in p.message_bar.text and "resumes" in p.message_bar.text
    assert p.status_label.text() == "cancelled"


def test_partial_dataset_opens_with_a_banner(qtbot, ctx, tmp_path):
    from btfstudio.app.panels.data import DataPanel
    from btfstudio.core.geometry import sparse
    from btfstudio.core.store import create_dataset
    path = tmp_path / "partial.btfd"
    with create_dataset(path, sparse(), sparse(), 4, 4, material="half") as ds:
        for v in range(6):
            for l in range(15):
                ds.write_image(v, l, np.full((4, 4, 3), 0.2, np.float32))
    ctx.open_dataset(path)
    p = DataPanel(ctx)
    qtbot.addWidget(p)
    p.show()
    qtbot.waitExposed(p)
    b = p.partial_banner
    assert b.isVisible() and b.level == "warning"
    assert "90 of 225 images written, 135 missing" in b.text and "views 6-14" in b.text
    assert not p.hint_label.isVisible()
    ctx.close_dataset()
    assert not b.isVisible() and p.hint_label.isVisible()


# ---------------------------------------------------------------------------------------------- item 9
def test_review_save_hover_and_cluster_list(qtbot, ctx, tmp_path):
    from btfstudio.app.panels.segmentation import SegmentationPanel
    path = _sparse_dataset(tmp_path / "d.btfd")
    ctx.open_dataset(path)
    p = SegmentationPanel(ctx)
    qtbot.addWidget(p)
    p.resize(1366, 700)
    p.show()
    qtbot.waitExposed(p)
    r = p.review
    assert r is not None and p.cluster_ids() == [0, 1, 2]
    # every cluster is in view in the list (it grows with the pane, not four rows)
    lst = p.cluster_list
    assert all(lst.visualItemRect(lst.item(i)).bottom() <= lst.viewport().height() for i in range(lst.count()))
    # Save needs a name
    p.reviewer_edit.setText("")
    assert not p.save_button.isEnabled() and "name" in p.save_button.toolTip()
    p.reviewer_edit.setText("   ")
    assert not p.save_button.isEnabled()
    p.reviewer_edit.setText("Ada")
    assert p.save_button.isEnabled()
    # the hover label follows an edit of the hovered cell
    cell = (2, 0)                                                     # light 0: cluster 0
    pos = p.cell_position(*cell)
    c = p.index_canvas
    c._on_scene_moved(c.view.mapToScene(pos))        # the mouse over the cell (the path a real move takes)
    assert p.hovered == cell and "row" in c.readout.text() and f"view {cell[0]}" in c.readout.text()
    assert "cluster 0" in p.hover_label.text()
    p.selection = {cell}
    assert p.reassign_selection(2) == 2
    assert "cluster 2" in p.hover_label.text() and p.hovered == cell
    # ids stay: merging 1 into 0 leaves 2 as 2
    assert p.merge_clusters(0, 1) == 0 and p.cluster_ids() == [0, 2]
    assert p.review.cluster_of(*cell) == 2
    v = p.save_review()
    assert v == 2 and p.cluster_ids() == [0, 1]                       # the stored version is 0..D-1
    h = ctx.dataset.load_derived("segmentation", 2).attrs["history"][-1]
    assert h["renumbered"] == {"0": 0, "2": 1}


# ---------------------------------------------------------------------------------------------- item 1
def test_every_panel_fits_a_laptop_screen(qtbot, ctx, tmp_path):
    """At 1366×768 the window is 1366×768 (it was held at 998 px high) and no panel needs its scroll bar; at
    1280×720 none of this issue's panels does either (their minimum sizes fit the page)."""
    from btfstudio.app.main import PanelPage
    path = _sparse_dataset(tmp_path / "d.btfd")
    win = _window(qtbot, ctx, tmp_path)
    ctx.open_dataset(path)
    ctx.jobs.wait_all(30)
    mine = {"Data", "Materials", "Capture", "Rectify", "Range maps", "Segmentation", "Models: reflectance",
            "Models: MRF"}
    for size in ((1366, 768), (1280, 720)):
        win.resize(*size)
        for title in win.panel_titles():
            p = win.show_panel(title)
            QApplication.processEvents()
            img = win.grab()
            assert (img.width(), img.height()) == size, title
            page = p
            while not isinstance(page, PanelPage):
                page = page.parentWidget()
            if title in mine:
                assert not page.scroll.scrolls, (title, size, p.minimumSizeHint())
            assert p.width() >= page.scroll.viewport().width() - 1     # the panel uses the whole page
    win._closing_confirmed = True


def test_screenshot_command_reports_the_window_size(tmp_path):
    import json
    import subprocess
    import sys
    png = tmp_path / "seg.png"
    out = subprocess.run([sys.executable, "-m", "btfstudio", "gui", "--screenshot", str(png), "--panel", "Segmentation",
                          "--window-size", "1366x768", "--platform", "offscreen", "--json"], capture_output=True, text=True,
                         timeout=300, cwd=str(Path(__file__).resolve().parents[2]))
    res = json.loads([ln for ln in out.stdout.splitlines() if ln.startswith("{")][-1])
    assert (res["width"], res["height"]) == (1366, 768) and png.stat().st_size > 10_000


# ---------------------------------------------------------------------------------------------- items 1, 2, 4
def test_every_long_job_panel_shows_its_own_job_bar(qtbot, ctx, tmp_path):
    """Each workflow panel has its job bar in its own layout (progress, ETA, Cancel where the work is), and the
    Data panel's shows the imports started from the File menu."""
    from btfstudio.app import importers
    win = _window(qtbot, ctx, tmp_path)
    for title in ("Data", "Materials", "Capture", "Rectify", "Range maps", "Segmentation", "Models: reflectance",
                  "Models: MRF"):
        p = win.panel(title)
        bar = p.job_bar()
        assert p.isAncestorOf(bar), title
    fmts = {f.name: f for f in importers.available_formats()}
    if "utia" in fmts:
        job = win.start_import(fmts["utia"], tmp_path / "no-such-utia-folder", tmp_path / "x.btfd",
                               open_when_done=False)
        assert win.panel("Data").job_bar().job is job
        job.wait(30)
    win._closing_confirmed = True


def test_panel_state_is_restored(qtbot, ctx, tmp_path):
    from btfstudio.app.main import MainWindow
    from PySide6.QtWidgets import QSplitter
    win = _window(qtbot, ctx, tmp_path)
    seg = win.panel("Segmentation")
    seg.bins_spin.setValue(128)
    sp = seg.findChildren(QSplitter)[0]
    sp.setSizes([300, 700])
    QApplication.processEvents()
    sizes = sp.sizes()
    win.show_panel("Range maps")
    win.panel("Range maps").robust_check.setChecked(False)
    win._closing_confirmed = True
    win.close()
    win2 = MainWindow(ctx)                                            # the same settings: the next start
    qtbot.addWidget(win2)
    win2.resize(1366, 768)
    win2.show()
    qtbot.waitExposed(win2)
    assert win2.current_panel().TITLE == "Range maps"
    assert win2.panel("Segmentation").bins_spin.value() == 128
    assert not win2.panel("Range maps").robust_check.isChecked()
    sp2 = win2.panel("Segmentation").findChildren(QSplitter)[0]
    assert abs(sp2.sizes()[0] - sizes[0]) <= 2
    win2._closing_confirmed = True


def test_rectify_output_follows_the_offered_session(qtbot, ctx, tmp_path):
    """The output dataset always belongs to the session shown: a session offered by Capture brings its own
    output, never the dataset of the session before (the '222 already rectified' of the issue)."""
    from btfstudio.app.panels.rectify import RectifyPanel
    from btfstudio.core.rectify.sim import write_session
    rng = np.random.default_rng(1)
    sample = (0.2 + 0.6 * rng.random((48, 48, 3))).astype(np.float32)
    a = write_session(tmp_path / "sess_a", [(0, 0)], lights_deg=[(0, 0), (30, 90)], sample_image=sample,
                      width=320, height=240, focal_px=700.0, px_per_mm=3.0, seed=1)
    b = write_session(tmp_path / "sess_b", [(0, 0), (45, 30)], lights_deg=[(0, 0)], sample_image=sample,
                      width=320, height=240, focal_px=700.0, px_per_mm=3.0, seed=2)
    p = RectifyPanel(ctx)
    qtbot.addWidget(p)
    p.set_session(a, tmp_path / "mine.btfd")
    assert Path(p.out_edit.text()) == tmp_path / "mine.btfd"
    p.size_spin.setValue(32)
    assert p.run_rectify().wait(120)
    qtbot.waitUntil(lambda: p.summary is not None, timeout=30000)
    ctx.offer("session", b)                                          # Capture finished session B
    assert Path(p.session_edit.text()).resolve() == Path(b).resolve()
    assert Path(p.out_edit.text()) == p.default_out(b) and "a new dataset" in p.stats_label.text()
    assert "offered by Capture" in p.offer_label.text()
    ctx.offer("session", a)                                          # back to A: the output chosen for A
    assert Path(p.out_edit.text()) == tmp_path / "mine.btfd" and "already rectified" in p.stats_label.text()
