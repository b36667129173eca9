"""GUI tests of the Range maps panel: pick view and lights, compute, compare methods, screenshot."""
from __future__ import annotations

from pathlib import Path

import pytest
from PySide6.QtCore import Qt
from PySide6.QtWidgets import QApplication
from _appdata import shot_path

REPO = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.gui


def _simulate(path, preset="lambertian", size=32, views="rings:0/1,45/4", lights="sparse"):
    from btfstudio.core.geometry import sampling
    from btfstudio.core.materials import simulate_dataset
    simulate_dataset(preset, size, sampling(views), sampling(lights), path, seed=1).close()
    return path


@pytest.fixture
def panel(qtbot, ctx, tmp_path):
    from btfstudio.app.panels.rangemap import RangeMapPanel
    ctx.open_dataset(_simulate(tmp_path / "lamb.btfd"))
    p = RangeMapPanel(ctx)
    qtbot.addWidget(p)
    p.resize(1300, 850)
    p.show()
    qtbot.waitExposed(p)
    return p


def test_panel_is_discovered():
    from btfstudio.app.panels import discover_panels
    from btfstudio.app.panels.rangemap import RangeMapPanel
    assert RangeMapPanel in discover_panels() and RangeMapPanel.ORDER == 30


def test_compute_shows_maps_and_errors(qtbot, panel, ctx):
    p = panel
    assert p.view == 0 and len(p.checked_lights()) == 15
    assert p.compute_button.isEnabled()
    empty = p.canvases["normals"].image_shape
    assert empty == (0, 0)
    assert not p.robust_check.isChecked()           # RangeMapOptions.robust, as the command line
    p.robust_check.setChecked(True)
    qtbot.mouseClick(p.compute_button, Qt.LeftButton)
    assert p.job is not None and p.job.wait(60)
    qtbot.waitUntil(lambda: p.result is not None, timeout=30000)
    r = p.result
    assert r.view_index == 0 and r.robust and r.method == "dct"
    assert r.errors["mean_angular_error_deg"] < 1.0
    assert "mean normal error" in p.summary_label.text()
    for k in ("normals", "albedo", "height", "relief3d", "hillshade", "error"):
        assert p.canvases[k].image_shape == (32, 32) != empty, k
    ds = ctx.dataset
    assert ds.has_derived("range_map") and ds.load_derived("range_map").version == r.saved["range_map"]
    # compare methods: three rows, clicking one shows that range map
    qtbot.mouseClick(p.compare_button, Qt.LeftButton)
    assert p.job.wait(60)
    qtbot.waitUntil(lambda: p.table.rowCount() == 3, timeout=30000)
    assert {p.table.item(i, 0).text() for i in range(3)} == {"dct", "fc", "local"}
    assert float(p.table.item(0, 1).text()) < 1.0
    p._on_table(2, 0)


def test_view_and_light_picking(qtbot, panel):
    p = panel
    p.set_view(3)
    assert p.polar.selected["view"] == 3
    p.set_lights_max_theta(30.0)
    assert p.checked_lights() == list(range(7))
    p.set_lights([0, 1])
    assert not p.compute_button.isEnabled()            # fewer than 3 lights
    p._on_polar("light", 5)                            # right-click toggles a light
    assert p.checked_lights() == [0, 1, 5] and p.compute_button.isEnabled()
    p.method_combo.setCurrentIndex(p.method_combo.findData("local"))
    p.robust_check.setChecked(False)
    job = p.compute()
    assert job.wait(60)
    qtbot.waitUntil(lambda: p.result is not None, timeout=30000)
    assert p.result.view_index == 3 and p.result.light_indices == [0, 1, 5]
    assert p.result.method == "local" and not p.result.robust


def test_shape_from_shading_button(qtbot, panel):
    p = panel
    p.set_lights([9])                                   # one light: photometric stereo impossible, SFS fine
    assert not p.compute_button.isEnabled() and p.sfs_button.isEnabled()
    qtbot.mouseClick(p.sfs_button, Qt.LeftButton)
    assert p.job.wait(60)
    qtbot.waitUntil(lambda: p.result is not None, timeout=30000)
    assert p.result.method == "sfs" and p.result.light_indices == [9]
    assert "shape from shading" in p.summary_label.text()
    assert p.canvases["height"].image_shape == (32, 32)


def test_stored_range_map_shown_on_open(qtbot, ctx, tmp_path):
    from btfstudio.app.panels.rangemap import RangeMapPanel
    from btfstudio.core.rangemap import range_map_from_dataset
    path = _simulate(tmp_path / "stored.btfd", size=24)
    range_map_from_dataset(path, robust=True)
    ctx.open_dataset(path)
    p = RangeMapPanel(ctx)
    qtbot.addWidget(p)
    assert p.canvases["height"].image_shape == (24, 24)
    assert "Stored range map v1" in p.summary_label.text()
    assert p.compare_button.isEnabled()


def test_screenshot_rangemap_panel(qtbot, ctx, tmp_path):
    from btfstudio.app.panels.rangemap import RangeMapPanel
    path = _simulate(tmp_path / "leather.btfd", preset="leather", size=96, views="rings:0/1", lights="bonn81")
    ctx.open_dataset(path)
    p = RangeMapPanel(ctx)
    qtbot.addWidget(p)
    p.resize(1400, 900)
    p.show()
    qtbot.waitExposed(p)
    job = p.compute()
    assert job.wait(120)
    qtbot.waitUntil(lambda: p.result is not None, timeout=30000)
    assert p.compare().wait(60)
    qtbot.waitUntil(lambda: p.table.rowCount() == 3, timeout=30000)
    QApplication.processEvents()
    out = shot_path("rangemap_panel.png")
    out.parent.mkdir(parents=True, exist_ok=True)
    img = p.grab()
    assert img.width() >= 1000 and img.save(str(out))
    assert out.stat().st_size > 10_000
