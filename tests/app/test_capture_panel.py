"""GUI test of the Capture panel: connect to the simulated rig, jog/home, plan estimate, start, pause,
resume, abort, live preview and fault messages; a screenshot taken mid-run."""
from __future__ import annotations

from pathlib import Path

import pytest
from _appdata import shot_path

REPO = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.gui


def test_panel_is_discovered():
    from btfstudio.app.panels import discover_panels
    from btfstudio.app.panels.capture import CapturePanel
    assert CapturePanel in discover_panels() and CapturePanel.ORDER == 20


def test_capture_panel_mid_run(qtbot, ctx, tmp_path):
    from btfstudio.app.panels.capture import CapturePanel
    from btfstudio.commands.info import describe
    p = CapturePanel(ctx)
    qtbot.addWidget(p)
    p.resize(1300, 860)
    p.show()
    qtbot.waitExposed(p)
    p.frame_edit.setText("320x240")
    p.scale_spin.setValue(0.02)
    p.faults_edit.setText("stall@robot=0.12,garble@camera=0.03,seed=3")
    p.material_combo.setCurrentText("fabric")
    assert p.connect_rig() is not None
    qtbot.waitUntil(lambda: p.status_table.rowCount() == 4, timeout=30000)
    assert {p.status_table.item(i, 0).text() for i in range(4)} == {"robot", "rail", "lamp", "camera"}
    # home, then jog the robot's yaw by +5°
    assert p.home().wait(30)
    p.jog_device.setCurrentText("robot")
    p.jog_axis.setCurrentText("yaw")
    assert p.jog(+1).wait(30)
    assert p.controller.conn.motion["robot"].position()["yaw"] == pytest.approx(5.0)
    # the plan estimate
    p.plan_combo.setCurrentText("rings:0/1,45/4")
    assert p.estimate_job.wait(60)
    qtbot.waitUntil(lambda: "25</b> frames" in p.estimate_label.text(), timeout=30000)
    ctx.jobs.wait_all()                          # the earlier estimate (sparse) must not overwrite it
    assert "25</b> frames" in p.estimate_label.text()
    # start, and take the screenshot mid-run with a preview and progress showing
    out = tmp_path / "session"
    p.out_edit.setText(str(out))
    job = p.start()
    assert job is not None and not p.start_btn.isEnabled() and p.pause_btn.isEnabled()
    qtbot.waitUntil(lambda: p._preview_index is not None and p.job_bar().bar.value() > 150, timeout=60000)
    qtbot.wait(300)
    shot = shot_path("capture_panel.png")
    shot.parent.mkdir(parents=True, exist_ok=True)
    assert p.grab().save(str(shot))
    assert "ETA" in p.progress_label.text() and "last frame" in p.preview_label.text()
    # pause: the job ends paused, frames so far are kept; resume; abort; resume to the end
    p.pause()
    assert job.wait(60) and p.state == "paused" and p.resume_btn.isEnabled()
    n = p.result["captured"]
    assert 0 < n < 25 and describe(out)["captured"] == n
    job = p.resume()
    qtbot.waitUntil(lambda: p.controller.last_frame["index"] >= n + 1, timeout=60000)
    p.abort()
    assert job.wait(60) and p.state == "aborted"
    job = p.resume()
    assert job.wait(120) and p.state == "done"
    d = describe(out)
    assert (d["planned"], d["captured"], d["missing"], d["duplicates"]) == (25, 25, 0, 0)
    texts = [p.messages.item(i).text() for i in range(p.messages.count())]
    assert any("fault at frame" in t for t in texts), texts[-10:]
    assert any("paused: paused by the operator" in t for t in texts)
    p.disconnect_rig()
    assert p.connect_btn.isEnabled()
