"""The sessions demo stage (stage 70) on the quick built-in dataset, after the model stages."""
import json

import pytest

from btfstudio.demo import run_demo


@pytest.mark.slow
def test_demo_stage_sessions(tmp_path):
    out = run_demo(tmp_path / "demo", quick=True, only=["stage_05", "stage_50", "stage_60", "stage_70"])
    assert not out["failed"], out
    rep = json.loads((tmp_path / "demo" / "report.json").read_text())
    sec = [s for s in rep["sections"] if s["title"].startswith("Blind comparison session")][0]
    assert sec["status"] == "ok"
    f = sec["figures"]
    assert f["sources"] == 4 and f["random_observer_flagged"]
    assert f["renderer"] == "scene" and f["stimulus_size"] == [192, 128]      # the armrest, by the viewport
    assert f["jod_original"] == 0 and f["jod_car2d"] < f["jod_plm"]
    assert set(f["verdicts"]) == {"plm", "plmc", "car2d"}
    svg = list((tmp_path / "demo" / "img").glob("blind-comparison*-jod.svg"))
    assert len(svg) == 1 and "<svg" in svg[0].read_text()
    html = (tmp_path / "demo" / "index.html").read_text()
    assert "blind-comparison" in html and "-jod.svg" in html
