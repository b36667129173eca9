"""GUI tests of the Trade panel: a measured sweep plotted with its front, hover text, a click applying a
point's settings to the panel of its target, a sweep of the open dataset as a background job."""
from __future__ import annotations

import pytest
from _appdata import shot_path

pytestmark = pytest.mark.gui

SETTINGS = [{"robust": False, "method": "dct", "max_theta": None},
            {"robust": False, "method": "local", "max_theta": None},
            {"robust": True, "iterations": 2, "method": "fc", "max_theta": 60.0}]


@pytest.fixture
def measured(tmp_path):
    from btfstudio.core.geometry import sampling
    from btfstudio.core.materials import simulate_dataset
    from btfstudio.core.store import open_dataset
    from btfstudio.core.trade.sweep import sweep
    path = tmp_path / "lamb.btfd"
    simulate_dataset("leather", 16, sampling("rings:0/1"), sampling("sparse"), path, seed=1).close()
    with open_dataset(path, "a") as ds:
        sweep(ds, "photometric", "leather", settings=SETTINGS, extremes=False)
    return path


def test_panel_plots_hovers_and_applies(qtbot, ctx, measured):
    from btfstudio.app.panels import discover_panels
    from btfstudio.app.panels.rangemap import RangeMapPanel
    from btfstudio.app.panels.trade import TradePanel
    assert TradePanel in discover_panels()
    ctx.open_dataset(measured)
    p = TradePanel(ctx)
    rm = RangeMapPanel(ctx)
    qtbot.addWidget(p)
    qtbot.addWidget(rm)
    p.resize(1366, 768)
    p.show()
    qtbot.waitExposed(p)
    p.stage_combo.setCurrentIndex(p.stage_combo.findData("photometric"))
    assert len(p.shown) == 3 and 1 <= len(p.front) <= 3
    assert p.preset_combo.findData("leather") >= 0
    # every shown point is a data point of the sweep; the front is non-dominated
    for a in p.front:
        assert not any(b["wall_s"] < a["wall_s"] and b["normal_error_deg"] < a["normal_error_deg"] for b in p.shown)
    # hover: through the scatter's own signal
    sc = p.scatters[0]
    spot = sc.points()[0]
    sc.sigHovered.emit(sc, [spot], None)
    i = int(spot.data())
    assert p.shown[i]["label"] in p.info_label.text()
    # click a 'local' point: the Range maps panel takes its integration method
    rm.method_combo.setCurrentIndex(rm.method_combo.findData("dct"))
    j = next(k for k, q in enumerate(p.shown) if q["settings"]["method"] == "local")
    spot = next(s for s in sum((list(s.points()) for s in p.scatters), []) if int(s.data()) == j)
    seen = []
    ctx.options_applied.connect(lambda t, o: seen.append((t, o)))
    spot_item = next(s for s in p.scatters if spot in list(s.points()))
    spot_item.sigClicked.emit(spot_item, [spot], None)
    assert seen and seen[-1][0] == "rangemap" and seen[-1][1]["method"] == "local"
    assert rm.method_combo.currentData() == "local" and not rm.robust_check.isChecked()
    assert "applied to rangemap" in p.info_label.text()
    # the robust fc point: method, robust and θ limit into the controls, iterations kept for the job
    k = next(k for k, q in enumerate(p.shown) if q["settings"].get("robust"))
    assert p.apply_point(k) == "rangemap"
    assert rm.method_combo.currentData() == "fc" and rm.robust_check.isChecked()
    assert rm.theta_spin.value() == 60.0 and rm.DEFAULTS.iterations == 2
    assert rm.options().iterations == 2 and rm.options().max_theta == 60.0
    # the bytes axis: every setting stores the same arrays, so the front is one point
    assert p.set_axes("bytes", "normal_error_deg")
    assert len(p.front) == 1
    p.grab().save(str(shot_path("trade_panel_1366.png")))


def test_sweep_job_stores_the_sweep(qtbot, ctx, tmp_path):
    from btfstudio.app.panels.trade import TradePanel
    from btfstudio.core.geometry import sampling
    from btfstudio.core.materials import simulate_dataset
    path = tmp_path / "m.btfd"
    simulate_dataset("lambertian", 16, sampling("rings:0/1"), sampling("sparse"), path, seed=1).close()
    ctx.open_dataset(path)
    p = TradePanel(ctx)
    qtbot.addWidget(p)
    p.stage_combo.setCurrentIndex(p.stage_combo.findData("photometric"))
    assert p.sweep_button.isEnabled()
    job = p.run_sweep()
    assert job.wait(300)
    qtbot.waitUntil(lambda: "measured" in p.status_label.text(), timeout=60000)
    from btfstudio.core.store import open_dataset
    with open_dataset(path) as ds:
        assert ds.has_derived("trade-photometric")
    assert len(p.shown) == 4          # the quick photometric grid
