"""The demo's workstation stage: a headless (offscreen) screenshot of the main window on a dataset."""
from __future__ import annotations

import numpy as np

from btfstudio.core.geometry import sparse
from btfstudio.demo.report import Report
from btfstudio.demo import DemoContext
from btfstudio.demo import stage_90_workstation as stage


def test_workstation_stage_makes_a_screenshot(tmp_path):
    from btfstudio.core.store import create_dataset
    ds_path = tmp_path / "d.btfd"
    rng = np.random.default_rng(3)
    with create_dataset(ds_path, sparse(), sparse(), 8, 8, material="noise") as ds:
        for v in range(15):
            for l in range(15):
                ds.write_image(v, l, rng.random((8, 8, 3)).astype(np.float32))
    work = tmp_path / "work"
    work.mkdir()
    ctx = DemoContext(out=tmp_path, work=work, quick=True, state={"dataset": str(ds_path)})
    sec = Report(tmp_path).section(stage.TITLE)
    stage.run(ctx, sec)
    png = work / "workstation.png"
    import cv2
    img = cv2.imread(str(png))
    assert img is not None and img.shape[1] == 1400 and img.shape[0] >= 900
    assert img.std() > 10                                  # a picture, not a blank frame
    assert sec.figures["panels"] == 1                      # quick: the Data panel alone
    assert any(kind == "img" for kind, _ in sec.blocks)
    assert "ABRDF of pixel (4, 4) as a 15 views × 15 lights image" in " ".join(
        b for kind, b in sec.blocks if kind == "p")
