"""GUI test of the Batch panel: a plan of two tiny virtual materials and a corrupt dataset, run in process;
the grid shows every material × stage live and at the end; cancel and resume; screenshots."""
from __future__ import annotations

import os

import numpy as np
import pytest
from PySide6.QtWidgets import QApplication
from _appdata import shot_path

pytestmark = pytest.mark.gui
DIRS = "rings:0/1,45/4"


@pytest.fixture
def plan_file(tmp_path):
    from btfstudio.core.geometry import sampling
    from btfstudio.core.store import create_dataset
    bad = tmp_path / "scan-07.btfd"
    s = sampling(DIRS)
    with create_dataset(bad, s, s, 8, 8) as ds:
        for v in range(len(s)):
            ds.write_reflectance_field(v, np.ones((len(s), 8, 8, 3), np.float32))
    os.truncate(bad / "images.raw", 999)
    p = tmp_path / "lab.toml"
    p.write_text(f"""
[[sources]]
name = "leather"
virtual = "leather"
size = 32
directions = "{DIRS}"
[[sources]]
name = "scan-07"
dataset = "scan-07.btfd"
[[sources]]
name = "wood"
virtual = "wood"
size = 32
directions = "{DIRS}"
[stages.segment]
clusters = 3
[stages.lm]
max_iter = 8
init_sample = 256
[stages.render]
models = ["lm"]
""")
    return p


def test_panel_is_discovered():
    from btfstudio.app.panels import discover_panels
    from btfstudio.app.panels.batch import BatchPanel
    assert BatchPanel in discover_panels()


def test_batch_panel_runs_a_plan_live_and_shows_the_corrupt_source(qtbot, ctx, plan_file):
    from btfstudio.app.panels.batch import BatchPanel
    p = BatchPanel(ctx)
    qtbot.addWidget(p)
    p.resize(1366, 768)
    p.show()
    qtbot.waitExposed(p)
    p.set_plan(plan_file)
    assert p.grid.rowCount() == 3 + 1 and p.grid.columnCount() == 4     # + the 'all' row
    assert [p.grid.horizontalHeaderItem(i).text() for i in range(4)] == ["source", "segment", "lm", "render"]
    assert p.cell_state("leather", "lm") == "waiting"
    job = p.start()
    assert job is not None
    seen_running = []
    qtbot.waitUntil(lambda: (seen_running.append(p.snapshot and any(
        c["state"] == "running" for m in p.snapshot["materials"].values() for c in m.values())) or
        p.report is not None), timeout=240000)
    assert any(seen_running), "the grid never showed a running stage while the run went on"
    r = p.report
    assert r is not None and not r["ok"]
    for m in ("leather", "wood"):
        assert all(p.cell_state(m, c) == "done" for c in ("source", "segment", "lm", "render"))
    assert p.cell_state("scan-07", "source") == "failed" and p.cell_state("scan-07", "lm") == "blocked"
    err = p.errors.toPlainText()
    assert "scan-07 / source" in err and "images.raw" in err and "found 999 bytes" in err
    assert "done with failures" in p.status_label.text() and "scan-07" in p.status_label.text()
    item = p.grid.item(1, 0)
    assert "DatasetError" in item.toolTip()
    assert p.grid.item(3, 2).text().startswith("12/12 tasks") and "1 blocked" in p.grid.item(3, 2).text()
    QApplication.processEvents()
    shot = shot_path("batch_panel.png")
    assert p.grab().save(str(shot)) and shot.stat().st_size > 10_000
    p.resize(1900, 1000)
    QApplication.processEvents()
    assert p.grab().save(str(shot_path("batch_panel_large.png")))
    # a rerun resumes: nothing runs again but the corrupt source's check
    job = p.start()
    qtbot.waitUntil(lambda: not p.running() and p.job.is_finished, timeout=120000)
    assert p.report["tasks"]["ran"] == 0 and p.report["tasks"]["failed"] == 1


def test_batch_panel_cancel_keeps_finished_tasks(qtbot, ctx, plan_file, tmp_path):
    from btfstudio.app.panels.batch import BatchPanel
    from btfstudio.batch.tasks import journal_counts
    p = BatchPanel(ctx)
    qtbot.addWidget(p)
    p.set_plan(plan_file)
    p.start()
    qtbot.waitUntil(lambda: p.snapshot is not None and p.snapshot["done"] >= 4, timeout=120000)
    p.cancel()
    qtbot.waitUntil(lambda: not p.running() and p.job.is_finished, timeout=120000)
    assert p.report is None and "cancelled" in p.status_label.text()
    assert "cancelled" in {p.cell_state(m, c) for m in ("leather", "wood") for c in ("segment", "lm", "render")}
    done_before = sum(c["done"] for c in journal_counts(p.plan.workdir).values())
    p.start()
    qtbot.waitUntil(lambda: not p.running() and p.job.is_finished, timeout=240000)
    assert p.report["tasks"]["done_before"] >= done_before
    counts = journal_counts(p.plan.workdir)
    assert all(c["done"] <= 1 for c in counts.values())
