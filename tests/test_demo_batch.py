"""The batch demo stage (stage 80) on the quick plan: in process and on two local workers, identical."""
import json

from btfstudio.demo import run_demo


def test_demo_stage_batch(tmp_path):
    out = run_demo(tmp_path / "demo", quick=True, only=["stage_80"])
    assert not out["failed"], out
    rep = json.loads((tmp_path / "demo" / "report.json").read_text())
    sec = [s for s in rep["sections"] if s["title"].startswith("Batch:")][0]
    f = sec["figures"]
    assert f["identical"] is True and f["files_compared"] > 50
    assert f["rerun_ran"] == 0 and f["finished_twice"] == 0 and f["tasks"] > 20
    assert list((tmp_path / "demo" / "img").glob("batch*renders*.png"))
