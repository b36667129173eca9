"""GUI tests of the Segmentation panel: run, reassign, merge, split, representative, undo/redo, save."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PySide6.QtCore import Qt
from PySide6.QtWidgets import QApplication

from btfstudio.core import segment as S
from btfstudio.core.geometry import sparse
from btfstudio.core.segment.synth import GroupBTF
from _appdata import shot_path

REPO = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.gui


@pytest.fixture
def group_dataset(tmp_path):
    g = GroupBTF(sparse(), sparse(), 24, n_groups=4, assignment="light-rings", specular=0.3, seed=2)
    g.write(tmp_path / "groups.btfd").close()
    return tmp_path / "groups.btfd"


@pytest.fixture
def panel(qtbot, ctx, group_dataset):
    from btfstudio.app.panels.segmentation import SegmentationPanel
    ctx.open_dataset(group_dataset)
    p = SegmentationPanel(ctx)
    qtbot.addWidget(p)
    p.resize(1300, 850)
    p.show()
    qtbot.waitExposed(p)
    job = p.run_segmentation(clusters=4)
    assert job.wait(60)
    assert p.review is not None and p.review.n_clusters == 4 and p.version == 1
    return p


def _click(qtbot, p, v, l, mod=Qt.NoModifier):
    qtbot.mouseClick(p.index_canvas.click_target(), Qt.LeftButton, mod, p.cell_position(v, l))


def test_panel_is_discovered():
    from btfstudio.app.panels import discover_panels
    from btfstudio.app.panels.segmentation import SegmentationPanel
    assert SegmentationPanel in discover_panels() and SegmentationPanel.ORDER == 40


def test_click_shows_cell_and_reassign_undo(qtbot, panel):
    p = panel
    r = p.review
    v, l = 3, 7
    _click(qtbot, p, v, l)
    assert p.current == (v, l) and p.selection == {(v, l)}
    assert f"view {v}" in p.preview_label.text() and f"light {l}" in p.preview_label.text()
    assert p.cluster_list.currentRow() == r.cluster_of(v, l)
    # hovering shows another cell's image; leaving the picture returns to the clicked one
    p._on_hover(9 * p.cell, 2 * p.cell)
    assert "view 2 " in p.preview_label.text() and "light 9 " in p.preview_label.text()
    assert "view 2 " in p.hover_label.text()
    p._on_hover(-1, -1)
    assert f"view {v} " in p.preview_label.text() and p.hover_label.text() == " "
    _click(qtbot, p, 4, 7, Qt.ControlModifier)
    assert p.selection == {(3, 7), (4, 7)}
    before = r.index
    target = (r.cluster_of(v, l) + 1) % r.n_clusters
    p.other_combo.setCurrentIndex(p.other_combo.findData(target))
    qtbot.mouseClick(p.reassign_button, Qt.LeftButton)
    after = p.review.index
    assert after[3, 7] == after[4, 7] == target
    assert np.count_nonzero(after != before) == 2
    assert p.undo_button.isEnabled() and "unsaved" in p.summary_label.text()
    qtbot.mouseClick(p.undo_button, Qt.LeftButton)
    assert np.array_equal(p.review.index, before) and not p.undo_button.isEnabled()
    qtbot.mouseClick(p.redo_button, Qt.LeftButton)
    assert np.array_equal(p.review.index, after)
    # to a new cluster
    _click(qtbot, p, 0, 0)
    p.other_combo.setCurrentIndex(p.other_combo.count() - 1)  # "new cluster"
    qtbot.mouseClick(p.reassign_button, Qt.LeftButton)
    assert p.review.n_clusters == 5 and p.gallery.count() == 5 and p.cluster_list.count() == 5
    p.activateWindow()
    p.index_canvas.setFocus()
    qtbot.waitUntil(lambda: p.index_canvas.hasFocus(), timeout=30000)
    qtbot.keyClick(p.index_canvas, Qt.Key_Z, Qt.ControlModifier)
    assert p.review.n_clusters == 4 and p.gallery.count() == 4


def test_merge_split_and_undo(qtbot, panel):
    p = panel
    start = p.review.index
    p._set_current_cluster(0)
    p.other_combo.setCurrentIndex(p.other_combo.findData(2))
    n0, n2 = (p.review.sizes()[[0, 2]]).tolist()
    qtbot.mouseClick(p.merge_button, Qt.LeftButton)
    # stable ids: cluster 2 is gone, the others keep their ids (and colours); nothing is renumbered
    assert p.review.live_clusters() == [0, 1, 3] and p.review.sizes()[0] == n0 + n2
    assert p.cluster_ids() == [0, 1, 3] and p.gallery.count() == 3
    assert np.array_equal(p.review.index == 3, start == 3)
    # split the merged cluster back into two: the new part takes the next id (4)
    p._set_current_cluster(0)
    p.split_spin.setValue(2)
    qtbot.mouseClick(p.split_button, Qt.LeftButton)
    assert p.review.live_clusters() == [0, 1, 3, 4]
    assert sorted(p.review.sizes()[p.review.live_clusters()].tolist()) == sorted(np.bincount(start.ravel()).tolist())
    # renumber only on request
    assert p.renumber_button.isEnabled()
    qtbot.mouseClick(p.renumber_button, Qt.LeftButton)
    assert p.review.live_clusters() == [0, 1, 2, 3] and not p.renumber_button.isEnabled()
    qtbot.mouseClick(p.undo_button, Qt.LeftButton)
    assert p.review.live_clusters() == [0, 1, 3, 4]
    qtbot.mouseClick(p.undo_button, Qt.LeftButton)
    assert p.review.live_clusters() == [0, 1, 3]
    qtbot.mouseClick(p.undo_button, Qt.LeftButton)
    assert np.array_equal(p.review.index, start)


def test_representative_and_save_new_version(qtbot, panel):
    p = panel
    c = p.review.cluster_of(5, 10)
    _click(qtbot, p, 5, 10)
    qtbot.mouseClick(p.rep_button, Qt.LeftButton)
    assert tuple(p.review.representatives[c]) == (5, 10)
    p.reviewer_edit.setText("Ada")
    p.note_edit.setPlainText("highlights checked")
    qtbot.mouseClick(p.save_button, Qt.LeftButton)
    assert p.version == 2 and not p.review.modified
    ds = p.ctx.dataset
    assert ds.derived_versions(S.PRODUCT) == [1, 2]
    d = ds.load_derived(S.PRODUCT, 2)
    assert d.attrs["reviewer"] == "Ada" and d.attrs["note"] == "highlights checked" and d.attrs["based_on"] == 1
    assert d.attrs["history"][0]["edits"][0]["op"] == "representative"
    assert tuple(d["representatives"][c]) == (5, 10)
    assert p.version_combo.count() == 2 and "Ada" in p.version_combo.itemText(0)
    # the earlier version can be loaded again
    p.load_version(1)
    assert p.version == 1 and not p.review.modified
    assert not S.load_segmentation(ds, 1)[1].attrs.get("reviewed")


def test_screenshot_segmentation_panel(qtbot, ctx, tmp_path):
    from btfstudio.app.panels.segmentation import SegmentationPanel
    from btfstudio.core.geometry import bonn81
    g = GroupBTF(bonn81(), bonn81(), 16, n_groups=6, assignment="light-rings", shading=0.4, specular=0.4,
                 noise=0.01, seed=3)
    g.write(tmp_path / "b81.btfd").close()
    ctx.open_dataset(tmp_path / "b81.btfd")
    p = SegmentationPanel(ctx)
    qtbot.addWidget(p)
    p.resize(1400, 900)
    p.show()
    qtbot.waitExposed(p)
    job = p.run_segmentation()
    assert job.wait(120)
    assert p.review.n_clusters >= 4
    # a review in progress: the grazing-light ring (θ = 75°) came out as two interleaved clusters
    # (the group's gain spread); the analyst merges them and notes why
    ring = np.flatnonzero(np.isclose(ctx.dataset.lights.angles_deg[:, 0], 75))
    counts = np.bincount(p.review.index[:, ring].ravel(), minlength=p.review.n_clusters)
    a, b = np.argsort(-counts)[:2]
    n_before = len(p.review.live_clusters())
    p._set_current_cluster(int(min(a, b)))
    p.other_combo.setCurrentIndex(p.other_combo.findData(int(max(a, b))))
    qtbot.mouseClick(p.merge_button, Qt.LeftButton)
    assert len(p.review.live_clusters()) == n_before - 1 and p.undo_button.isEnabled()
    p.reviewer_edit.setText("A. Analyst")
    p.note_edit.setPlainText("θl = 75° ring: two clusters of one appearance (gain spread) merged")
    _click(qtbot, p, 30, 50)
    _click(qtbot, p, 31, 50, Qt.ControlModifier)
    _click(qtbot, p, 32, 50, Qt.ControlModifier)
    qtbot.mouseMove(p.index_canvas.click_target(), p.cell_position(30, 50))
    p._on_hover(50 * p.cell + 1, 30 * p.cell + 1)
    QApplication.processEvents()
    out = shot_path("segmentation_panel.png")
    out.parent.mkdir(parents=True, exist_ok=True)
    img = p.grab()
    assert img.width() >= 1000 and img.save(str(out))
    assert out.stat().st_size > 10_000
