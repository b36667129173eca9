"""The photometric-set demo stage: export to DiLiGenT with a disc mask, import back, masked range map."""
import json

from btfstudio.demo import run_demo


def test_demo_stage_photometric_set(tmp_path):
    out = run_demo(tmp_path / "demo", quick=True, only=["stage_05", "stage_32"])
    assert not out["failed"], out
    rep = json.loads((tmp_path / "demo" / "report.json").read_text())
    sec = [s for s in rep["sections"] if s["title"].startswith("Real measurements")][0]
    assert sec["status"] == "ok"
    f = sec["figures"]
    assert f["photometric_set_solved_outside_mask"] == 0 and f["photometric_set_mask_pixels"] > 0
    assert 0 < f["normal_error_mean_deg_imported"] < 10
    assert abs(f["normal_error_mean_deg_imported"] - f["normal_error_mean_deg_original"]) < 0.05
