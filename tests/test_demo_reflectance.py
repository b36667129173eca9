"""The reflectance-model demo stage (stage 50) on the quick built-in dataset."""
import json

from btfstudio.demo import run_demo


def test_demo_stage_reflectance(tmp_path):
    out = run_demo(tmp_path / "demo", quick=True, only=["stage_05", "stage_50"])
    assert not out["failed"], out
    rep = json.loads((tmp_path / "demo" / "report.json").read_text())
    sec = [s for s in rep["sections"] if s["title"].startswith("Reflectance")][0]
    assert sec["status"] == "ok"
    f = sec["figures"]
    # PLM beats the plain LM, and so does the level-wise mapping floor; PLM-C compresses far more than PLM
    assert 0 < f["mae_plm"] < f["mae_lm"] and 0 < f["mae_plm_bound"] < f["mae_lm"]
    assert f["compression_plmc"] > 5 * f["compression_plm"] > 0
    imgs = list((tmp_path / "demo" / "img").glob("*.png"))
    assert len(imgs) >= 2
