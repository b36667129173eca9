"""GUI tests of the Models (MRF) panel: fit with kinds per subspace, gallery, parameters, re-seed, accept."""
from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from btfstudio.core.errors import NumericalWarning
from _appdata import shot_path

REPO = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.gui


def _dataset(path, size=32, preset="leather"):
    """A sparse × sparse simulated dataset with a 3-subspace segmentation by light elevation."""
    from btfstudio.core import geometry, materials, segment
    from btfstudio.core.store import open_dataset
    materials.simulate_dataset(preset, size, geometry.sparse(), geometry.sparse(), path, seed=1).close()
    with open_dataset(path, "a") as ds:
        group = np.digitize(ds.lights.angles_deg[:, 0], [20.0, 50.0])
        index = np.repeat(group[None, :], ds.n_views, axis=0).astype(np.int32)
        reps = np.array([[0, int(np.flatnonzero(group == g)[0])] for g in range(3)], np.int32)
        segment.save_segmentation(ds, segment.Segmentation(index=index, representatives=reps))
    return path


@pytest.fixture
def panel(qtbot, ctx, tmp_path):
    from btfstudio.app.panels.models_mrf import ModelsMRFPanel
    ctx.open_dataset(_dataset(tmp_path / "leather.btfd"))
    p = ModelsMRFPanel(ctx)
    qtbot.addWidget(p)
    p.resize(1300, 850)
    p.show()
    qtbot.waitExposed(p)
    return p


def _wait(qtbot, p):
    assert p.job.wait(120)
    qtbot.waitUntil(lambda: p.synth_job is not None and p.synth_job.is_finished and len(p.syntheses) == len(p.kinds),
                    timeout=60000)


def test_panel_is_discovered():
    from btfstudio.app.panels import discover_panels
    from btfstudio.app.panels.models_mrf import ModelsMRFPanel
    assert ModelsMRFPanel in discover_panels() and ModelsMRFPanel.ORDER == 55


def test_fit_per_subspace_kinds_reseed_accept(qtbot, panel):
    p = panel
    assert p.model is None and p.kinds == ["car2d"] * 3 and p.table.rowCount() == 3
    assert "no model" in p.summary_label.text().lower()
    p.set_kind(1, "car3d")
    p.set_kind(2, "gmrf")
    assert p.table.cellWidget(2, 2).currentData() == "gmrf"
    p.levels_spin.setValue(2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumericalWarning)
        job = p.fit()
        _wait(qtbot, p)
    m = p.model
    assert m is not None and not p.accepted and m.kinds == ["car2d", "car3d", "gmrf"]
    assert [s.kind for s in m.subspaces] == ["car2d", "car3d", "gmrf"] and m.subspaces[0].n_levels == 2
    assert not p.ds.has_derived("model-mrf")                    # a preview is not stored
    assert "preview" in p.summary_label.text()
    # gallery: one (original | synthesis) per subspace; syntheses at the measured size
    assert p.gallery.count() == 3
    assert all(s.shape == (p.ds.height, p.ds.width, 3) and np.all(np.isfinite(s)) for s in p.syntheses)
    # parameters of a subspace: neighbourhood, Θ, σ, regularised flag
    # (a table: one row per pyramid level and plane)
    p.table.setCurrentCell(0, 0)
    t = p.params_table
    cols = [t.horizontalHeaderItem(c).text() for c in range(t.columnCount())]
    assert cols[:3] == ["level", "plane", "model"] and "neighbourhood I_r" in cols and "Θ / a (coefficients)" in cols
    assert t.rowCount() == 2 * 3                                # 2 levels x 3 colour planes (2D CAR)
    assert t.item(0, 2).text() == "CAR" and "(" in t.item(0, cols.index("neighbourhood I_r")).text()
    assert t.item(0, cols.index("regularised")).text().split()[0] in ("yes", "no")
    assert float(t.item(0, cols.index("σ / Σ")).text()) > 0
    p.table.setCurrentCell(1, 0)
    assert t.rowCount() == 2 and t.item(0, 2).text() == "3D CAR" and t.item(0, 1).text() == "RGB"
    assert "[[" in t.item(0, cols.index("σ / Σ")).text()       # the 3x3 Σ
    p.table.setCurrentCell(2, 0)
    assert t.item(0, 2).text() == "GMRF" and "±(" in p.params_text()
    assert p.gallery.currentRow() == 2
    # re-seed: new syntheses of the same model
    before = [s.copy() for s in p.syntheses]
    p.reseed()
    qtbot.waitUntil(lambda: p.synth_job.is_finished and p.syntheses is not None
                    and not np.array_equal(p.syntheses[0], before[0]), timeout=30000)
    assert p.model is m and p.synth_seed_spin.value() == 1
    # relit syntheses
    p.relight_check.setChecked(True)
    qtbot.waitUntil(lambda: p.synth_job.is_finished, timeout=30000)
    assert len(p.syntheses) == 3
    # accept: stored as a new version with the chosen kinds, equal to the preview
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumericalWarning)
        p.accept()
        _wait(qtbot, p)
    assert p.accepted and p.model.path is not None and p.model.path.parent.name == "model-mrf"
    assert p.fit_button.isEnabled() and p.accept_button.isEnabled()
    assert p.model.kinds == ["car2d", "car3d", "gmrf"]
    for a, b in zip(m.subspaces, p.model.subspaces):
        np.testing.assert_allclose(a.pack(), b.pack())
    assert "KB" in p.summary_label.text() and "compression" in p.summary_label.text()
    assert p.version_combo.count() == 1 and p.version_combo.currentData() == "model-mrf/1"
    # a second accept with one kind changed is another version; the first is kept
    p.set_all_kinds("car2d")
    assert "kinds changed" in p.summary_label.text()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumericalWarning)
        p.accept()
        _wait(qtbot, p)
    assert p.model.path.parent.name == "model-car2d" and p.version_combo.count() == 2
    # loading the stored mixed model back
    i = p.version_combo.findData("model-mrf/1")
    assert i >= 0
    p.version_combo.setCurrentIndex(i)
    p._on_version_chosen(i)
    assert p.model.kinds == ["car2d", "car3d", "gmrf"] and p.accepted


def test_reopening_shows_latest_stored_model(qtbot, ctx, tmp_path):
    from btfstudio.app.panels.models_mrf import ModelsMRFPanel
    from btfstudio.core.models.mrf.model import fit_btf_model
    path = _dataset(tmp_path / "d.btfd")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumericalWarning)
        fit_btf_model(path, "gmrf", n_levels=2)
    ctx.open_dataset(path)
    p = ModelsMRFPanel(ctx)
    qtbot.addWidget(p)
    assert p.model is not None and p.accepted and p.model.kinds == ["gmrf"] * 3
    assert p.levels_spin.value() == 2
    qtbot.waitUntil(lambda: len(p.syntheses) == 3, timeout=30000)
    ctx.close_dataset()
    assert p.model is None and p.table.rowCount() == 0


def test_bad_orders_are_refused(qtbot, panel):
    p = panel
    p.orders_edit.setText("a,b")
    assert p.fit() is None and p.model is None


def test_screenshot_models_mrf_panel(qtbot, ctx, tmp_path):
    from btfstudio.app.panels.models_mrf import ModelsMRFPanel
    ctx.open_dataset(_dataset(tmp_path / "shot.btfd", size=64))
    p = ModelsMRFPanel(ctx)
    qtbot.addWidget(p)
    p.resize(1400, 900)
    p.show()
    qtbot.waitExposed(p)
    p.set_kind(1, "car3d")
    p.set_kind(2, "gmrf")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumericalWarning)
        p.accept()
        _wait(qtbot, p)
    p.table.setCurrentCell(0, 0)
    qtbot.wait(200)
    out = shot_path("models_mrf_panel.png")
    out.parent.mkdir(parents=True, exist_ok=True)
    img = p.grab()
    assert img.width() >= 1000 and img.save(str(out))
    assert out.stat().st_size > 10_000


def test_cancelled_fit_leaves_no_model(qtbot, panel):
    from btfstudio.core.errors import Cancelled
    p = panel
    job = p.fit()
    job.cancel()
    assert job.wait(60)
    qtbot.waitUntil(lambda: p.fit_button.isEnabled(), timeout=30000)
    assert isinstance(job.error, Cancelled) and p.model is None
    assert not p.ds.has_derived("model-car2d")
