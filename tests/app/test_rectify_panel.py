"""GUI test of the Rectify panel: rectify a session, list frames and flags, inspect a frame, screenshot."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PySide6.QtWidgets import QApplication
from _appdata import shot_path

REPO = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.gui


@pytest.fixture
def session(tmp_path):
    import tifffile
    from btfstudio.core.rectify.sim import read_journal, write_session
    import cv2
    rng = np.random.default_rng(4)
    noise = cv2.GaussianBlur(rng.standard_normal((96, 96)).astype(np.float32), (0, 0), 3.0)
    sample = np.clip(0.3 + 1.2 * noise[..., None] * np.array([1.0, 0.8, 0.55], np.float32)
                     + np.array([0.05, 0.0, -0.08], np.float32), 0.02, 0.8).astype(np.float32)
    s = write_session(tmp_path / "sess", [(0, 0), (45, 30), (60, 120)], lights_deg=[(0, 0), (30, 90)],
                      sample_image=sample, width=800, height=600, focal_px=1680.0, px_per_mm=6.0, seed=1)
    recs = read_journal(s)
    # one frame all black: it must be flagged and kept out
    tifffile.imwrite(str(s / recs[3]["file"]), np.zeros((600, 800, 3), np.uint16), photometric="rgb")
    return s


def test_panel_is_discovered():
    from btfstudio.app.panels import discover_panels
    from btfstudio.app.panels.rectify import RectifyPanel
    assert RectifyPanel in discover_panels() and RectifyPanel.ORDER == 25


def test_rectify_panel_run_inspect_and_screenshot(qtbot, ctx, session, tmp_path):
    from btfstudio.app.panels.rectify import RectifyPanel
    from btfstudio.core.store import open_dataset
    p = RectifyPanel(ctx)
    qtbot.addWidget(p)
    p.resize(1400, 860)
    p.show()
    qtbot.waitExposed(p)
    out = tmp_path / "rect.btfd"
    p.set_session(session, out)
    assert p.frame_list.count() == 6 and "pending" in p.frame_list.item(0).text()
    p.size_spin.setValue(128)
    job = p.run_rectify()
    assert job.wait(120)
    qtbot.waitUntil(lambda: p.summary is not None, timeout=30000)
    assert p.summary["written"] == 5 and len(p.summary["flagged"]) == 1
    assert p.flag_list.count() == 1 and "underexposed" in p.flag_list.item(0).text()
    assert "5</b> of 6 images written" in p.stats_label.text()
    with open_dataset(out) as ds:
        assert ds.written.sum() == 5
    # inspecting the flagged frame shows the raw frame and no rectified image
    p.flag_list.setCurrentRow(0)
    qtbot.waitUntil(lambda: p.inspected is not None, timeout=30000)
    assert not p.inspected["ok"] and p.inspected["rectified"] is None and "FLAGGED" in p.frame_label.text()
    # a good grazing frame: detection drawn, rectified result beside it
    p.inspected = None
    p.frame_list.setCurrentRow(4)
    qtbot.waitUntil(lambda: p.inspected is not None, timeout=30000)
    assert p.inspected["ok"] and p.inspected["rectified"].shape == (128, 128, 3)
    assert p.raw_canvas.image_shape[0] > 0 and p.rect_canvas.image_shape == (128, 128)
    QApplication.processEvents()
    shot = shot_path("rectify_panel.png")
    shot.parent.mkdir(parents=True, exist_ok=True)
    img = p.grab()
    assert img.width() >= 1000 and img.save(str(shot))
    assert shot.stat().st_size > 10_000
