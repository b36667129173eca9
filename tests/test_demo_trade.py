"""The trade demo stage on the quick built-in dataset: fronts plotted, extremes finite or flagged."""
import json

from btfstudio.demo import run_demo


def test_demo_stage_trade(tmp_path):
    out = run_demo(tmp_path / "demo", quick=True, only=["stage_05", "stage_70"])
    assert not out["failed"], out
    rep = json.loads((tmp_path / "demo" / "report.json").read_text())
    sec = [s for s in rep["sections"] if s["title"].startswith("Trade")][0]
    assert sec["status"] == "ok"
    f = sec["figures"]
    assert f["photometric_settings"] == 4 and f["reflectance_settings"] == 12
    assert 1 <= f["reflectance_front_points"] <= f["reflectance_settings"]
    assert f["photometric_silent_nonfinite"] == 0 and f["reflectance_silent_nonfinite"] == 0
    assert f["photometric_extremes_failed"] == 0
    imgs = sorted(p.name for p in (tmp_path / "demo" / "img").glob("trade*.png"))
    assert len(imgs) == 2, imgs
