"""GUI test of the Sessions panel: design over a dataset with a fitted model, create (stimuli rendered in a
job), simulate, analyse, see the report; the panel in the workstation; screenshots of the panel and of
the report page."""
from __future__ import annotations

import json

import pytest
from _appdata import shot_path

pytestmark = pytest.mark.gui


@pytest.fixture
def model_dataset(tmp_path):
    from btfstudio.core.geometry import Sampling, sparse
    from btfstudio.core.materials import simulate_dataset
    from btfstudio.core.models.reflectance.fitting import fit_model
    views = Sampling.from_rings("v", ((0, 1), (45, 4)))
    from btfstudio.core.store import open_dataset
    simulate_dataset("leather", 32, views, sparse(), tmp_path / "leather.btfd", seed=0).close()
    with open_dataset(tmp_path / "leather.btfd", "a") as ds:
        fit_model(ds, "lm", max_iter=15, init_sample=512)
    return tmp_path / "leather.btfd"


def test_panel_is_registered_in_the_workstation(qtbot, ctx):
    from btfstudio.app.main import MainWindow
    from btfstudio.app.panels import discover_panels
    from btfstudio.app.panels.sessions import SessionsPanel
    assert SessionsPanel in discover_panels() and SessionsPanel.ORDER == 70
    w = MainWindow(ctx, panels=[SessionsPanel])
    qtbot.addWidget(w)
    assert w.panel_titles() == ["Sessions"]


def test_design_create_simulate_analyse(qtbot, ctx, model_dataset, tmp_path):

    from PySide6.QtWidgets import QTextBrowser
    from btfstudio.app.panels.sessions import SessionsPanel
    from btfstudio.core.sessions.store import open_session
    p = SessionsPanel(ctx)
    qtbot.addWidget(p)
    p.resize(1366, 768)
    p.show()
    qtbot.waitExposed(p)
    assert not p.create_button.isEnabled() and not p.analyse_button.isEnabled()
    ctx.open_dataset(model_dataset)
    labels = [p.sources_list.item(k).text() for k in range(p.sources_list.count())]
    assert labels[0].startswith("original") and any("model-lm" in t for t in labels)
    assert p.create_button.isEnabled()
    p.view_edit.setText("45,90")
    p.trials_spin.setValue(12)
    p.catch_spin.setValue(2)
    p.practice_spin.setValue(1)
    d = p.design_dict()
    assert d["materials"][0]["sources"][1]["kind"] == "model" and d["scenes"][0]["view"] == [45.0, 90.0]
    assert d["trials"] == 12 and d["catch"] == 2
    p.save_design(tmp_path / "design.json")                     # the CLI reads the same design
    assert json.loads((tmp_path / "design.json").read_text())["protocol"] == "2afc-reference"
    p.view_edit.setText("forty")
    assert p.create(tmp_path / "bad.sqlite") is None and "θ,φ" in p.design_hint.text()
    p.view_edit.setText("45,90")
    job = p.create(tmp_path / "s.sqlite")
    assert job.wait(120) and job.state == "done"
    assert p.session_path == tmp_path / "s.sqlite" and p.run_button.isEnabled()
    obs = tmp_path / "obs.json"
    obs.write_text(json.dumps({"seed": 1, "true_jod": {"original": 0, "lm": -1.2}, "thurstone": 6, "random": 1}))
    job = p.simulate(obs)
    assert job.wait(120) and job.state == "done"
    with open_session(p.session_path) as st:
        assert st.n_answered() == 7 * 15
    job = p.analyse()
    assert job.wait(120) and job.state == "done"
    a = p.analysis
    c = {x["source"]: x for x in a["groups"][0]["conditions"]}
    assert c["original"]["jod"] == 0 and c["lm"]["jod"] < 0 and c["lm"]["texsim"] is not None
    assert (tmp_path / "s.report" / "index.html").exists()
    text = p.report_view.toPlainText()
    assert "JOD" in text and "Observers" in text and "sim-random01" in text
    assert "flagged" in p.summary_label.text()
    p.grab().save(str(shot_path("sessions_panel.png")))
    p.resize(1920, 1080)
    qtbot.wait(50)
    p.grab().save(str(shot_path("sessions_panel_large.png")))
    # the report page alone, tall enough for the whole page
    b = QTextBrowser()
    qtbot.addWidget(b)
    b.setSearchPaths([str(tmp_path / "s.report")])
    from PySide6.QtCore import QUrl
    b.setSource(QUrl.fromLocalFile(str(tmp_path / "s.report" / "index.html")))
    b.resize(1200, 900)
    b.document().setTextWidth(1180)
    b.resize(1200, int(b.document().size().height()) + 20)
    b.show()
    qtbot.waitExposed(b)
    img = b.grab()
    assert img.height() > 900
    img.save(str(shot_path("session_report.png")))
    # reopening the panel's session shows the stored report without analysing again
    p2 = SessionsPanel(ctx)
    qtbot.addWidget(p2)
    assert p2.open_session(tmp_path / "s.sqlite") and "JOD" in p2.report_view.toPlainText()
    # a bad file: a clear error in the log, nothing opened
    (tmp_path / "junk.sqlite").write_text("junk")
    assert not p2.open_session(tmp_path / "junk.sqlite") and p2.session_path == tmp_path / "s.sqlite"
    # the export button writes every answer
    res = p.export(tmp_path / "answers.csv")
    assert res["rows"] == 7 * 15



@pytest.mark.gl
def test_object_scene_renders_through_the_viewport(qtbot, ctx, model_dataset, tmp_path):
    """An object chosen in the panel makes a 'scene' design; its stimuli are the viewport's renders of the
    armrest; a trial of it in the observer window (screenshot, looked at)."""
    from PySide6.QtCore import Qt
    from btfstudio.app.observer import ObserverWindow
    from btfstudio.app.panels.sessions import SessionsPanel
    from btfstudio.core.sessions.store import open_session
    p = SessionsPanel(ctx)
    qtbot.addWidget(p)
    ctx.open_dataset(model_dataset)
    p.object_combo.setCurrentIndex(p.object_combo.findData("armrest"))
    p.view_edit.setText("55,250")
    p.light_edit.setText("40,130")
    p.trials_spin.setValue(3)
    p.catch_spin.setValue(1)
    p.practice_spin.setValue(0)
    d = p.design_dict()
    assert d["scenes"][0]["mesh"] == "armrest" and d["renderer"] == "scene"
    p.object_combo.setCurrentIndex(p.object_combo.findData(""))
    assert "mesh" not in p.design_dict()["scenes"][0] and p.design_dict()["renderer"] == "sample"
    p.object_combo.setCurrentIndex(p.object_combo.findData("armrest"))
    job = p.create(tmp_path / "armrest.sqlite")
    assert job.wait(300) and job.state == "done", getattr(job, "error", None)
    with open_session(tmp_path / "armrest.sqlite") as st:
        stims = st.stimuli()
        assert {x["renderer"] for x in stims} == {"scene"} and {(x["width"], x["height"]) for x in stims} == {(192, 128)}
        assert all(x["settings"]["render"]["viewport_scene"]["objects"][0]["mesh"] == "armrest" for x in stims)
    w = ObserverWindow(tmp_path / "armrest.sqlite", "P01", fullscreen=False)
    qtbot.addWidget(w)
    w.resize(1366, 768)
    w.show()
    qtbot.waitExposed(w)
    w.setFocus()
    qtbot.keyClick(w, Qt.Key_Space)
    qtbot.waitUntil(lambda: w.state == "stimulus", timeout=5000)
    w.grab().save(str(shot_path("observer_window_armrest.png")))
    w.close()
