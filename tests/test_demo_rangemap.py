"""The range-map demo stage on the quick built-in dataset."""
import json

from btfstudio.demo import run_demo


def test_demo_stage_rangemap(tmp_path):
    out = run_demo(tmp_path / "demo", quick=True, only=["stage_05", "stage_30"])
    assert not out["failed"], out
    rep = json.loads((tmp_path / "demo" / "report.json").read_text())
    sec = [s for s in rep["sections"] if s["title"].startswith("Range map")][0]
    assert sec["status"] == "ok"
    f = sec["figures"]
    assert f["n_lights"] >= 3 and 0 < f["mean_angular_error_deg_robust"] < 5
    assert {"height_rmse_relative_dct", "height_rmse_relative_fc", "height_rmse_relative_local"} <= set(f)
    imgs = list((tmp_path / "demo" / "img").glob("range-map*.png"))
    assert len(imgs) >= 5
