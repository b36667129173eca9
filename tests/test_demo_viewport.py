"""The viewport demo stage (stage 75) on the quick built-in dataset."""
import json

import pytest

from btfstudio.demo import run_demo


@pytest.mark.gl
def test_demo_stage_viewport(tmp_path):
    out = run_demo(tmp_path / "demo", quick=True, only=["stage_05", "stage_75"])
    assert not out["failed"], out
    rep = json.loads((tmp_path / "demo" / "report.json").read_text())
    sec = [s for s in rep["sections"] if s["title"].startswith("Scene viewport")][0]
    assert sec["status"] == "ok"
    f = sec["figures"]
    assert f["sources"] == 4
    for s in ("original", "plm", "plmc", "mrf"):
        assert f[f"gl_cpu_within_1_{s}"] >= 0.999 and f[f"ms_{s}"] > 0
    imgs = sorted(p.name for p in (tmp_path / "demo" / "img").glob("scene-viewport*.png"))
    assert any("four-sources" in n for n in imgs) and any("difference" in n for n in imgs)
