"""GUI tests of the Compare panel (issue 15, item 6): four panes of one scene under one camera and one light,
split and difference panes, adaptive resolution, snapshots, scene files, meshes.

Runs under Xvfb with GLX from Mesa llvmpipe (the panes are a ``QOpenGLWidget``). The dataset is the
viewport tests' small synthetic BTF with models made directly (no fitting); renders stay small.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

pytestmark = [pytest.mark.gui, pytest.mark.gl]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    from btfstudio.core.geometry import sparse
    from test_viewport import _save_models, _synthetic_btf
    root = tmp_path_factory.mktemp("compare")
    path = _synthetic_btf(root / "synthetic.btfd", sparse(), sparse())
    _save_models(path)
    return path


def _grab(view) -> np.ndarray:
    """What the view shows now (RGB uint8, device pixels)."""
    from PySide6.QtGui import QImage
    img = view.grabFramebuffer().convertToFormat(QImage.Format_RGB888)
    a = np.frombuffer(img.constBits(), np.uint8).reshape(img.height(), img.bytesPerLine())
    return a[:, :img.width() * 3].reshape(img.height(), img.width(), 3).copy()


def _pane(img, rect):
    return img[rect.top():rect.bottom() + 1, rect.left():rect.right() + 1]


def _still(qtbot, view):
    """Wait until the view has gone back to full resolution after a move."""
    qtbot.waitUntil(lambda: not view.moving, timeout=5000)


def _drag(view, start, end, modifiers=None, button=None, steps=4):
    from PySide6.QtCore import QEvent, QPointF, Qt
    from PySide6.QtGui import QMouseEvent
    from PySide6.QtWidgets import QApplication
    mods = modifiers if modifiers is not None else Qt.NoModifier
    button = button if button is not None else Qt.LeftButton
    p0, p1 = np.asarray(start, float), np.asarray(end, float)

    def send(kind, p, btn, btns):
        q = QPointF(float(p[0]), float(p[1]))
        QApplication.sendEvent(view, QMouseEvent(kind, q, view.mapToGlobal(q), btn, btns, mods))
    send(QEvent.MouseButtonPress, p0, button, button)
    for k in range(1, steps + 1):
        send(QEvent.MouseMove, p0 + (p1 - p0) * k / steps, Qt.NoButton, button)
    send(QEvent.MouseButtonRelease, p1, button, Qt.NoButton)


@pytest.fixture
def panel(qtbot, ctx, dataset):
    from btfstudio.app.panels.compare import ComparePanel
    ctx.open_dataset(dataset)
    p = ComparePanel(ctx)
    qtbot.addWidget(p)
    p.resize(900, 560)
    p.show()
    qtbot.waitExposed(p)
    assert p.job is None and not p.view.sources      # nothing prepared before the panel is first shown
    p.activated()
    assert ctx.jobs.wait_all(120)
    qtbot.waitUntil(lambda: len(p.view.sources) == 4, timeout=10000)
    p.view.repaint()
    _still(qtbot, p.view)
    return p


def test_panel_is_discovered():
    from btfstudio.app.panels import discover_panels
    from btfstudio.app.panels.compare import ComparePanel
    assert ComparePanel in discover_panels() and ComparePanel.ORDER == 65


def test_default_panes_show_the_four_sources(qtbot, panel):
    p = panel
    assert [s.a for s in p.specs] == ["original", "plm", "plmc", "mrf"]
    assert {p.entries[k].kind for k in p.needed()} == {"original", "plm", "plmc", "mrf"}
    assert set(p.entries) >= {"original", "lm", "plm", "plmc", "mrf", "plain"}
    assert p.entries["mrf"].material.path.endswith("model-car2d/001")
    img = _grab(p.view)
    rects = p.view.pane_rects()
    assert len(rects) == 4 and all(i["drawn"] and i["scale"] == 1.0 for i in p.view.last)
    panes = [_pane(img, r) for r in rects]
    for a in panes:                                     # the armrest covers a good part of each pane
        assert np.mean(np.any(a != a[2, 2], -1)) > 0.1
    for i in range(4):
        for j in range(i + 1, 4):
            assert not np.array_equal(panes[i], panes[j])
    titles = [o.title.text() for o in p.view._overlays]
    assert titles[0] == "original" and titles[1] == "PLM" and titles[2] == "PLM-C" and "MRF" in titles[3]
    assert all(o.time.text().endswith("ms") for o in p.view._overlays)    # frame time in each corner


def test_orbit_and_light_in_one_pane_move_all_panes(qtbot, panel):
    from PySide6.QtCore import Qt
    p = panel
    v = p.view
    rects = v.pane_rects()
    before = _grab(v)
    cam0 = v.scene.camera
    c = rects[0].center()
    _drag(v, (c.x(), c.y()), (c.x() + 40, c.y() + 10))      # orbit in the first pane
    assert v.scene.camera.phi != cam0.phi and v.scene.camera.theta != cam0.theta
    assert p.scene.camera is v.scene.camera                    # one camera for every pane
    _still(qtbot, v)
    after = _grab(v)
    for r in rects:
        assert np.mean(np.any(_pane(after, r) != _pane(before, r), -1)) > 0.05
    # the light: Ctrl-drag in the last pane moves it for all, and the θ/φ boxes follow
    L0, cam1 = v.scene.light, v.scene.camera
    c = rects[3].center()
    _drag(v, (c.x(), c.y()), (c.x() - 50, c.y() + 25), modifiers=Qt.ControlModifier)
    L1 = v.scene.light
    assert L1.phi != L0.phi and L1.theta > L0.theta and v.scene.camera == cam1
    assert p.light_theta.value() == pytest.approx(L1.theta, abs=0.05)
    assert p.light_phi.value() == pytest.approx(L1.phi, abs=0.05)
    _still(qtbot, v)
    lit = _grab(v)
    for r in rects:
        assert np.mean(np.any(_pane(lit, r) != _pane(after, r), -1)) > 0.05
    # and numerically
    p.light_theta.setValue(10.0)
    assert v.scene.light.theta == 10.0
    _still(qtbot, v)
    top = _grab(v)
    for r in rects:
        assert np.mean(np.any(_pane(top, r) != _pane(lit, r), -1)) > 0.05
    # pan (Shift-drag) moves the target, the wheel the distance
    t0, d0 = np.array(v.scene.camera.target), v.scene.camera.distance
    _drag(v, (c.x(), c.y()), (c.x() + 30, c.y()), modifiers=Qt.ShiftModifier)
    assert np.linalg.norm(np.array(v.scene.camera.target) - t0) > 1.0
    v.zoom(2)
    assert v.scene.camera.distance == pytest.approx(d0 * 0.81)


def _frames(view, keys):
    """Linear frames and masks of sources ``keys`` at the first pane's size, from the view's own renderer."""
    r = view.pane_rects()[0]
    d = view.devicePixelRatioF()
    size = (int(round(r.width() * d)), int(round(r.height() * d)))
    view.makeCurrent()
    try:
        out = [view.renderer.draw(view.scene, view.sources[k], size).read() for k in keys]
    finally:
        view.doneCurrent()
    return out


def test_split_slider_and_difference_pane(qtbot, panel):
    from btfstudio.core.colour import linear_to_srgb
    from btfstudio.render import colormap
    p = panel
    v = p.view
    p.set_layout(1)
    p.set_pane(0, "original")
    _still(qtbot, v)
    a = _grab(v)
    p.set_pane(0, "plm")
    b = _grab(v)
    assert np.mean(np.any(a != b, -1)) > 0.05
    p.set_pane(0, "original", "split", "plm")
    W = a.shape[1]
    for value in (300, 700):
        p.split_slider.setValue(value)
        s = _grab(v)
        x = int(W * value / 1000)
        assert np.array_equal(s[:, :x - 2], a[:, :x - 2]) and np.array_equal(s[:, x + 2:], b[:, x + 2:])
        assert np.all(s[:, x - 1:x + 2] == 255, axis=(0, 2)).any()          # the split line
    assert "original  |  PLM" in v._overlays[0].title.text()
    # difference of a source with itself: colour map 0 wherever the object is
    p.gain_spin.setValue(8.0)
    p.set_pane(0, "original", "difference", "original")
    cm = colormap(256)
    (la, ma), (lb, mb) = _frames(v, ["original", "plm"])
    same = _grab(v)
    inner = ma.copy()
    inner[:, -20:] = False                                                  # left of the colour bar
    assert np.all(same[inner] == cm[0])
    bar = same[:, -8]
    assert np.abs(bar[5].astype(int) - cm[-1]).max() <= 12 and np.abs(bar[-5].astype(int) - cm[0]).max() <= 12
    assert v._overlays[0].bar_top.text() == "0.125" and v._overlays[0].bar_bottom.text() == "0"
    # original against PLM: |enc a − enc b| × gain through the colour map, pixel by pixel
    p.set_pane(0, "original", "difference", "plm")
    df = _grab(v)
    both = ma & mb
    both[:, -20:] = False
    enc = lambda x: linear_to_srgb(np.clip(x, 0, 1))
    d = np.clip(np.abs(enc(la) - enc(lb)).max(-1) * 8.0, 0, 1)
    expect = cm[np.round(d * 255).astype(int)].astype(int)
    err = np.abs(df[both].astype(int) - expect[both]).max(-1)
    assert np.percentile(err, 99) <= 6 and d[both].max() > 0.2
    neither = ~(ma | mb)
    neither[:, -20:] = False
    assert np.all(df[neither] == df[2, 2])                                  # background where neither covers


def test_adaptive_resolution_while_moving(qtbot, panel):
    p = panel
    v = p.view
    v.adaptive.target_ms = 1.0                     # far below any real frame: the smallest scale
    v._still.setInterval(3000)                     # 'still' only well after this test's frame
    frames = []
    v.drawn.connect(frames.append)
    v.orbit(10, 0)
    qtbot.waitUntil(lambda: bool(frames), timeout=3000)
    assert v.moving and all(i["scale"] < 1.0 for i in frames[-1])
    assert "%" in v._overlays[0].time.text()
    _still(qtbot, v)                               # then full resolution again, by itself
    qtbot.waitUntil(lambda: all(i["scale"] == 1.0 for i in frames[-1]), timeout=5000)
    assert "%" not in v._overlays[0].time.text()


def test_snapshot_writes_png_with_the_scene(qtbot, panel, tmp_path):
    from PIL import Image
    p = panel
    p.set_pane(1, "plm", "split", "lm")
    _still(qtbot, p.view)
    shown = _grab(p.view)
    out = p.snapshot(tmp_path / "snap.png")
    with Image.open(out) as im:
        img = np.asarray(im.convert("RGB"))
        text = dict(im.text)
    assert img.shape == shown.shape
    assert np.mean(np.abs(img.astype(int) - shown.astype(int))) < 0.5
    scene = json.loads(text["btfstudio-scene"])
    info = json.loads(text["btfstudio-render"])
    cam = p.scene.camera
    assert scene["format"] == "btfstudio-scene" and scene["camera"]["phi"] == pytest.approx(cam.phi)
    assert scene["light"]["theta"] == pytest.approx(p.scene.light.theta)
    assert set(scene["materials"]) == {"original", "plm", "lm", "plmc", "mrf"}
    assert scene["compare"]["panes"][1] == {"a": "plm", "mode": "split", "b": "lm"}
    assert scene["objects"][0]["mesh"]["kind"] == "armrest"
    assert [q["title"] for q in info["panes"]][1] == "PLM  |  LM" and info["size"] == [img.shape[1], img.shape[0]]
    # the snapshot opens as a scene
    p.set_pane(1, "original")
    p.open_scene(out)
    assert p.specs[1] == type(p.specs[1])("plm", "split", "lm")


def test_scene_files_round_trip_and_bad_files_say_why(qtbot, panel, tmp_path):
    from btfstudio.core.errors import InputError
    p = panel
    p.set_layout(2)
    p.set_pane(0, "plmc", "difference", "plm")
    p.gain_spin.setValue(16.0)
    p.light_phi.setValue(200.0)
    cam = p.scene.camera
    path = p.save_scene(tmp_path / "a.scene.json")
    d = json.loads(path.read_text())
    assert d["compare"]["panes"] == [{"a": "plmc", "mode": "difference", "b": "plm"},
                                     {"a": "plm", "mode": "single", "b": None}]
    from btfstudio.render.scene import Scene
    assert set(Scene.load(path).materials) == {"plmc", "plm"}           # a scene `btfstudio render` reads
    p.set_layout(4)
    p.set_pane(0, "original")
    p.gain_spin.setValue(2.0)
    p.light_phi.setValue(10.0)
    p.view.orbit(30, 30)
    p.open_scene(path)
    assert p.n_panes() == 2 and p.specs[0].mode == "difference" and p.view.gain == 16.0
    assert p.scene.light.phi == 200.0 and p.light_phi.value() == 200.0
    assert p.scene.camera.phi == pytest.approx(cam.phi) and p.scene.camera.distance == pytest.approx(cam.distance)
    # bad files: a clear error naming the file, and nothing changes
    bad = tmp_path / "broken.json"
    bad.write_text("{not json")
    with pytest.raises(InputError, match=r"broken.json: expected a scene file \(JSON\), found unreadable"):
        p.open_scene(bad)
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"format": "something-else"}))
    with pytest.raises(InputError, match="other.json: expected a scene file"):
        p.open_scene(other)
    wrong = tmp_path / "wrong.json"
    d["compare"]["panes"][0]["a"] = "nonexistent"
    wrong.write_text(json.dumps(d))
    with pytest.raises(InputError, match="wrong.json: expected a 'compare' section.*'nonexistent'"):
        p.open_scene(wrong)
    assert p.specs[0].a == "plmc" and p.n_panes() == 2
    p._file_action("Open scene", p.open_scene, bad)                       # what the button does
    assert "broken.json" in p.status_label.text() and "Open scene failed" in p.status_label.text()
    assert any(level == "error" and "broken.json" in msg for _t, level, msg, _s in p.ctx.records)


def test_mesh_choice_and_a_bad_mesh_file(qtbot, panel, tmp_path):
    p = panel
    job = p.set_mesh("sphere")
    assert job.wait(60)
    assert p.scene.objects[0].mesh.source["kind"] == "sphere" and p.mesh_combo.currentData() == "sphere"
    _still(qtbot, p.view)
    assert all(i["drawn"] for i in p.view.last)
    quad = tmp_path / "quad.obj"
    quad.write_text("v 0 0 0\nv 80 0 0\nv 80 60 0\nv 0 60 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n"
                    "f 1/1 2/2 3/3\nf 1/1 3/3 4/4\n")
    job = p.set_mesh({"kind": "file", "path": str(quad)})
    assert job.wait(60) and job.state == "done"
    assert p.scene.objects[0].mesh.n_faces == 2 and p.mesh_combo.currentData() == "file"
    assert p.scene_dict()["objects"][0]["mesh"] == {"kind": "file", "path": str(quad), "unit_mm": 1.0}
    assert np.allclose(p.scene.camera.target, (40, 30, 0))            # the camera fits the new mesh
    pts = tmp_path / "points.obj"
    pts.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    job = p.set_mesh({"kind": "file", "path": str(pts)})
    job.wait(60)
    assert job.state == "failed"
    assert "points.obj" in p.status_label.text() and "no faces" in p.status_label.text()
    assert p.scene.objects[0].mesh.n_faces == 2                          # the scene keeps its mesh


def test_compare_panel_screenshots(qtbot, ctx, dataset):
    """The Compare panel in the workstation, armrest in four sources, at 1366×768 and 1920×1080."""
    from _appdata import shot_path
    from btfstudio.app.main import MainWindow
    from btfstudio.app.panels.compare import ComparePanel
    from btfstudio.app.panels.data import DataPanel
    win = MainWindow(ctx, panels=[DataPanel, ComparePanel])
    qtbot.addWidget(win)
    ctx.open_dataset(dataset)
    win.show()
    p = win.show_panel("Compare")
    for size in ((1366, 768), (1920, 1080)):
        win.resize(*size)
        qtbot.waitUntil(lambda: win.size().toTuple() == size, timeout=5000)
        assert ctx.jobs.wait_all(120)
        qtbot.waitUntil(lambda: len(p.view.sources) == 4, timeout=10000)
        _still(qtbot, p.view)
        img = win.grab()
        assert (img.width(), img.height()) == size
        out = shot_path(f"compare_{size[0]}x{size[1]}.png")
        assert img.save(str(out))
        assert all(i["drawn"] for i in p.view.last)
        r = p.view.pane_rects()[3]
        assert r.width() > 200 and r.height() > 120                          # panes keep a useful size


def test_a_missing_gl_context_is_named(qtbot, ctx, dataset, monkeypatch):
    import moderngl
    from btfstudio.app.panels.compare import ComparePanel

    def no_context(*a, **k):
        raise Exception("glXCreateContext failed")
    monkeypatch.setattr(moderngl, "create_context", no_context)
    ctx.open_dataset(dataset)
    p = ComparePanel(ctx)
    qtbot.addWidget(p)
    p.resize(700, 500)
    p.show()
    qtbot.waitUntil(lambda: p.view.gl_error is not None, timeout=5000)
    p.view.repaint()
    assert "OpenGL context of the Compare view" in p.view.gl_error and "glXCreateContext failed" in p.view.gl_error
    assert "OpenGL context of the Compare view" in p.status_label.text()
    assert p.view._message.text() == p.view.gl_error
    assert any(level == "error" and "glXCreateContext" in msg for _t, level, msg, _s in ctx.records)
    from btfstudio.core.errors import BTFStudioError
    with pytest.raises(BTFStudioError, match="OpenGL context of the Compare view"):
        p.view.render_image()
