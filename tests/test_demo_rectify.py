"""The rectification demo stage on a small synthetic session: runs, scores against the truth, shows images."""
from __future__ import annotations

from btfstudio.core.rectify.sim import write_session


def test_demo_stage_rectify(tmp_path):
    from btfstudio.demo.report import Report
    from btfstudio.demo import DemoContext
    import btfstudio.demo.stage_25_rectify as stage

    sess = write_session(tmp_path / "sess", [(0, 0), (45, 90)], width=640, height=480, focal_px=1340.0,
                         px_per_mm=6.0)
    ctx = DemoContext(out=tmp_path, work=tmp_path, size=32, quick=True)
    ctx.state["session"] = str(sess)
    rep = Report(tmp_path)
    sec = rep.section(stage.TITLE)
    stage.run(ctx, sec)
    assert sec.figures["frames_written"] == 2 and sec.figures["frames_flagged"] == 0
    assert sec.figures["registration_rmse_px (vs truth)"] < 0.25
    assert ctx.state["rectified"].endswith("rectified.btfd")
    assert any(b[0] == "img" for b in sec.blocks)
