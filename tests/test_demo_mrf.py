"""The probabilistic-model demo stage (stage 60) on the quick built-in dataset."""
import json

from btfstudio.demo import run_demo


def test_demo_stage_mrf(tmp_path):
    out = run_demo(tmp_path / "demo", quick=True, only=["stage_05", "stage_60"])
    assert not out["failed"], out
    rep = json.loads((tmp_path / "demo" / "report.json").read_text())
    sec = [s for s in rep["sections"] if s["title"].startswith("Probabilistic BTF model")][0]
    assert sec["status"] == "ok"
    f = sec["figures"]
    assert f["subspaces"] >= 1 and f["model_bytes"] > 0
    assert f["compression"] == round(f["raw_bytes_8bit"] / f["model_bytes"], 1)
    assert 0 < f["similarity_wrong_texture"] < f["similarity_bump"] <= 1
    assert f["negative_pixels"] == 0 and 0 <= f["histogram_distance"] < 0.2
    imgs = list((tmp_path / "demo" / "img").glob("probabilistic-btf-model*.png"))
    assert len(imgs) >= 3
