"""GUI tests of the Materials panel: preview, ground-truth maps, contact sheet, simulate a dataset."""
from __future__ import annotations

import numpy as np
import pytest

pytestmark = pytest.mark.gui


@pytest.fixture
def panel(qtbot, ctx):
    from btfstudio.app.panels.materials import MaterialsPanel
    p = MaterialsPanel(ctx)
    qtbot.addWidget(p)
    p.resize(1300, 800)
    p.show()
    qtbot.waitExposed(p)
    assert p.job is None and p.image is None      # nothing rendered before it is first shown
    p.size_spin.setValue(32)
    assert p.wait_idle(60)
    return p


def test_panel_is_discovered():
    from btfstudio.app.panels import discover_panels
    from btfstudio.app.panels.materials import MaterialsPanel
    assert MaterialsPanel in discover_panels() and MaterialsPanel.ORDER == 15


def test_first_preview_on_activation(qtbot, ctx):
    from btfstudio.app.panels.materials import MaterialsPanel
    p = MaterialsPanel(ctx)
    qtbot.addWidget(p)
    p.size_spin.blockSignals(True)
    p.size_spin.setValue(24)
    p.size_spin.blockSignals(False)
    assert p.job is None and p.image is None
    p.activated()
    assert p.wait_idle(60) and p.image.shape == (24, 24, 3)
    job = p.job
    assert job is not None and not p.running()
    p.activated()                                   # shown again: the preview is kept, not re-rendered
    assert p.job is job and not p.running()


def test_preview_follows_the_controls(qtbot, panel, tmp_path):
    from btfstudio.core.materials import make_material, render_image
    p = panel
    assert p.image.shape == (32, 32, 3) and p.material.size == 32
    assert p.canvas.image_shape == (32, 32)
    for c in p.gt_canvases.values():
        assert c.image_shape == (32, 32)
    # the preview is the core render of the chosen directions
    tl, pl, tv, pv = p.angles
    np.testing.assert_array_equal(p.image, render_image(make_material(p.key[0], 32, 0), tl, pl, tv, pv))
    before = p.image.copy()
    p.angle_spins["light"][0].setValue(75.0)
    assert p.wait_idle(60)
    assert p.angles[0] == 75.0 and not np.array_equal(before, p.image)
    p.preset_combo.setCurrentText("wool")
    assert p.wait_idle(60)
    assert p.material.preset == "wool" and "wool" in p.status_label.text()
    p.grab().save(str(tmp_path / "materials_panel.png"))


def test_contact_sheet_and_simulate(qtbot, panel, ctx, tmp_path):
    p = panel
    job = p.make_sheet()
    assert job.wait(60)
    qtbot.waitUntil(lambda: p.sheet is not None, timeout=30000)
    assert p.sheet.dtype == np.uint8 and p.sheet.shape[1] > 4 * 32
    out = p.save_sheet(tmp_path / "sheet.png")
    assert out.exists() and out.stat().st_size > 1000
    target = tmp_path / "sim.btfd"
    job = p.simulate(out=str(target), directions="rings:0/1,30/2")
    assert job.wait(60)
    qtbot.waitUntil(lambda: ctx.dataset is not None, timeout=30000)
    ds = ctx.dataset
    assert ds.path == target and ds.complete and ds.shape == (3, 3, 32, 32, 3)
    assert ds.load_derived("ground_truth").ground_truth
    assert p.simulate_button.isEnabled()
