"""GUI tests of the observer window (issue 16): a short session driven by synthetic key presses.

Checks the stored answers against the keys pressed, the timing fields (response time from the stimulus
onset, wall-clock stamps, presentation time with a time limit), pause/resume, practice trials, resuming
a closed run at the first unanswered trial, and the rating keys. Screenshots at 1366×768 and 1920×1080.
"""
from __future__ import annotations

import numpy as np
import pytest
from PySide6.QtCore import Qt

from _appdata import shot_path

pytestmark = pytest.mark.gui


def _session(tmp_path, name="s", **kw):
    from btfstudio.core.sessions.design import design_from_dict
    from btfstudio.core.sessions.runner import create_session
    d = {"name": "gui", "protocol": "2afc-reference", "trials": 3, "catch": 1, "practice": 1, "seed": 5,
         "blank_ms": 30, "materials": [{"id": "leather", "preset": "leather", "size": 32, "sources": [
             {"id": "original"}, {"id": "blur", "kind": "distorted", "distortion": "blur", "strength": 1.5},
             {"id": "noise", "kind": "distorted", "distortion": "noise", "strength": 0.5}]}],
         "scenes": [{"id": "s0", "view": [30, 0], "light": [45, 90]}]}
    d.update(kw)
    path = tmp_path / f"{name}.sqlite"
    create_session(design_from_dict(d), path).close()
    return path


def _open(qtbot, path, observer="P01", size=(1366, 768)):
    from btfstudio.app.observer import ObserverWindow
    w = ObserverWindow(path, observer, fullscreen=False)
    qtbot.addWidget(w)
    w.resize(*size)
    w.show()
    qtbot.waitExposed(w)
    w.setFocus()
    return w


def _wait_stimulus(qtbot, w, timeout=3000):
    qtbot.waitUntil(lambda: w.state == "stimulus", timeout=timeout)


def test_short_session_with_keys_pause_and_resume(qtbot, tmp_path):
    from btfstudio.core.sessions.store import open_session
    path = _session(tmp_path)
    w = _open(qtbot, path)
    assert w.state == "instructions" and "Space" in w.message and "practice" in w.message
    qtbot.keyClick(w, Qt.Key_Left)                 # no answer before the start
    assert w.state == "instructions"
    qtbot.keyClick(w, Qt.Key_Space)
    _wait_stimulus(qtbot, w)
    assert w.trial.block == "practice"
    qtbot.wait(90)
    qtbot.keyClick(w, Qt.Key_Right)
    qtbot.waitUntil(lambda: w.state == "practice-done", timeout=2000)
    qtbot.keyClick(w, Qt.Key_Space)
    _wait_stimulus(qtbot, w)
    first = w.trial
    qtbot.wait(60)
    qtbot.keyClick(w, Qt.Key_P)                    # pause: the trial is withdrawn
    assert w.state == "paused"
    qtbot.keyClick(w, Qt.Key_Left)
    assert w.state == "paused"
    qtbot.keyClick(w, Qt.Key_Space)
    assert w.state == "blank"
    qtbot.keyClick(w, Qt.Key_Left)                 # during the blank: ignored
    _wait_stimulus(qtbot, w)
    assert w.trial == first
    qtbot.wait(120)
    qtbot.keyClick(w, Qt.Key_Left)
    _wait_stimulus(qtbot, w)
    # screenshot of a trial on screen (1366×768), looked at
    w.grab().save(str(shot_path("observer_window.png")))
    qtbot.wait(50)
    qtbot.keyClick(w, Qt.Key_Right)
    # stop after three answers: pause, then Q
    qtbot.waitUntil(lambda: w.state in ("blank", "stimulus"), timeout=2000)
    qtbot.keyClick(w, Qt.Key_Escape)
    qtbot.keyClick(w, Qt.Key_Q)
    assert not w.isVisible()
    st = open_session(path)
    r = st.responses("P01")
    assert [x["trial"] for x in r] == [0, 1, 2]
    assert [x["answer"] for x in r] == ["right", "left", "right"]
    assert r[0]["block"] == "practice" and r[1]["block"] == "main"
    for x, key in zip(r, ["right", "left", "right"]):
        assert x["chosen"] == (x[key])
    assert r[1]["pauses"] == 1 and r[0]["pauses"] == 0
    assert r[1]["rt_ms"] >= 100 and r[0]["rt_ms"] >= 80 and r[2]["rt_ms"] >= 40
    assert all(x["rt_ms"] < 5000 for x in r)
    for x in r:
        assert x["answered_at"] - x["shown_at"] == pytest.approx(x["rt_ms"] / 1000, abs=0.05)
        assert x["presented_ms"] == pytest.approx(x["rt_ms"]) and x["timed_out"] == 0
    st.close()
    # a new window for the same observer resumes at the first unanswered trial
    w2 = _open(qtbot, path)
    assert "Welcome back: 3 of 5" in w2.message
    qtbot.keyClick(w2, Qt.Key_Space)
    _wait_stimulus(qtbot, w2)
    assert w2.trial.index == 3
    for _ in range(2):
        qtbot.wait(30)
        qtbot.keyClick(w2, Qt.Key_Left)
        qtbot.waitUntil(lambda: w2.state in ("stimulus", "done"), timeout=3000)
    assert w2.state == "done"
    st = open_session(path)
    r = st.responses("P01")
    assert [x["trial"] for x in r] == list(range(5)) and len({x["trial"] for x in r}) == 5
    catch = [x for x in r if x["kind"] == "catch-wrong"]
    assert len(catch) == 1 and catch[0]["correct"] in ("left", "right")
    st.close()
    qtbot.keyClick(w2, Qt.Key_Space)
    assert not w2.isVisible()


def test_time_limit_records_presentation_time(qtbot, tmp_path):
    from btfstudio.core.sessions.store import open_session
    path = _session(tmp_path, trials=1, catch=0, practice=0, time_limit_ms=80)
    w = _open(qtbot, path)
    qtbot.keyClick(w, Qt.Key_Space)
    _wait_stimulus(qtbot, w)
    qtbot.waitUntil(lambda: w.state == "response", timeout=2000)    # stimuli withdrawn, answer still taken
    qtbot.wait(60)
    qtbot.keyClick(w, Qt.Key_Right)
    qtbot.waitUntil(lambda: w.state == "done", timeout=2000)
    st = open_session(path)
    (x,) = st.responses()
    assert x["timed_out"] == 1 and 75 <= x["presented_ms"] < 400 and x["rt_ms"] > x["presented_ms"] + 40
    st.close()
    w.close()


def test_rating_keys_and_large_screenshot(qtbot, tmp_path):
    from btfstudio.core.sessions.store import open_session
    path = _session(tmp_path, protocol="rating", trials=2, catch=0, practice=0)
    w = _open(qtbot, path, size=(1920, 1080))
    qtbot.keyClick(w, Qt.Key_Space)
    _wait_stimulus(qtbot, w)
    lay = w._layout()
    assert set(lay) == {"reference", "left"}
    img = w.grab().toImage()
    # neutral grey surround, the stimuli drawn at one integer magnification
    assert img.pixelColor(5, 5).red() == img.pixelColor(5, 5).green() == img.pixelColor(5, 5).blue() == 128
    assert lay["left"].width() % 32 == 0 and lay["left"].width() >= 32 * 8
    img.save(str(shot_path("observer_window_rating_large.png")))
    qtbot.keyClick(w, Qt.Key_Left)                  # not a rating key
    assert w.state == "stimulus"
    qtbot.keyClick(w, Qt.Key_4)
    _wait_stimulus(qtbot, w)
    qtbot.keyClick(w, Qt.Key_1)
    qtbot.waitUntil(lambda: w.state == "done", timeout=2000)
    st = open_session(path)
    assert [x["answer"] for x in st.responses()] == ["4", "1"] and all(x["chosen"] is None for x in st.responses())
    st.close()
    w.close()


def test_cli_session_run_opens_the_window(qtbot, tmp_path, monkeypatch, capsys):
    """`btfstudio session run S --observer ID --windowed` opens the observer window (the event loop is
    replaced by a scripted observer: start, one answer, close)."""
    import btfstudio.app.observer as obs_mod
    from btfstudio.cli import main
    from btfstudio.core.sessions.store import open_session
    path = _session(tmp_path, trials=2, catch=0, practice=0, blank_ms=0)
    seen = {}

    def fake_exec(app):
        from PySide6.QtWidgets import QApplication
        w = next(x for x in QApplication.topLevelWidgets() if isinstance(x, obs_mod.ObserverWindow) and x.isVisible())
        seen["fullscreen"] = w.isFullScreen()
        w.start()
        qtbot.waitUntil(lambda: w.state == "stimulus", timeout=3000)
        w.answer("right")
        w.close()
        return 0

    monkeypatch.setattr(obs_mod, "_exec", fake_exec)
    assert main(["session", "run", str(path), "--observer", "P9", "--windowed"]) == 0
    assert "1 of 2 trials answered" in capsys.readouterr().out and seen["fullscreen"] is False
    with open_session(path) as st:
        assert [r["answer"] for r in st.responses("P9")] == ["right"]
        assert st.observers()[0]["kind"] == "person" and st.observers()[0]["name"] is None
