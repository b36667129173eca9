"""GUI test of the Models (reflectance) panel: fit PLM and PLM-C with progress, MAE curves, comparison."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from _appdata import shot_path

REPO = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.gui


@pytest.fixture
def material_dataset(tmp_path):
    from btfstudio.core.geometry import Sampling, bonn81
    from btfstudio.core.materials import simulate_dataset
    views = Sampling.from_rings("v", ((0, 1), (45, 3), (75, 3)))
    simulate_dataset("leather", 24, views, bonn81(), tmp_path / "leather.btfd", seed=0).close()
    return tmp_path / "leather.btfd"


def test_panel_is_discovered():
    from btfstudio.app.panels import discover_panels
    from btfstudio.app.panels.models_reflectance import ModelsReflectancePanel
    assert ModelsReflectancePanel in discover_panels() and ModelsReflectancePanel.ORDER == 50


def test_fit_curves_and_comparison(qtbot, ctx, material_dataset):
    from btfstudio.app.panels.models_reflectance import ModelsReflectancePanel
    ctx.open_dataset(material_dataset)
    p = ModelsReflectancePanel(ctx)
    qtbot.addWidget(p)
    p.resize(1100, 820)
    p.show()
    qtbot.waitExposed(p)
    assert p.plot.curves == {}
    job = p.run_fit("plm", max_iter=25)
    assert job.wait(120)
    qtbot.waitUntil(lambda: "plm" in p.models, timeout=30000)
    assert p.models["plm"].attrs["settings"]["refine"] == 3  # the panel's Refine knob reaches the fit
    assert p.models["plm"].attrs["settings"]["refine_domain"] == "both"  # and its domain
    p.refine_spin.setValue(0)
    p.domain_combo.setCurrentIndex(p.domain_combo.findData("encoded-l1"))
    job = p.run_fit("plmc", clusters=32)
    assert job.wait(120)
    qtbot.waitUntil(lambda: "plmc" in p.models, timeout=30000)
    assert p.models["plmc"].attrs["settings"]["refine"] == 0
    assert p.models["plmc"].attrs["settings"]["refine_domain"] == "encoded-l1"
    assert set(p.plot.curves) == {"LM", "PLM", "PLM-C"}
    lm, plm = p.plot.curves["LM"][1], p.plot.curves["PLM"][1]
    assert len(lm) == 7 and np.all(plm < lm)  # PLM beats LM on every reflectance field
    assert p.last_result["kind"] == "plmc" and p.last_result["compression"] > 1
    p.view_combo.setCurrentIndex(4)
    p.light_combo.setCurrentIndex(60)
    for name in ("original", "LM", "PLM", "PLM-C"):
        assert p.canvases[name].image_shape == (24, 24)
    assert "MAE" in p.captions["PLM"].text()
    out = shot_path("models_reflectance_panel.png")
    out.parent.mkdir(parents=True, exist_ok=True)
    assert p.grab().save(str(out))
