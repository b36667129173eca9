"""render.compare: the Compare panel's panes without Qt (layout, scene-file section, headless picture) and
``btfstudio render --scene S --panes``. Renders ≤ 160 × 80."""
import json

import numpy as np
import pytest

from btfstudio.core.errors import InputError
from btfstudio.render.compare import Layout, PaneSpec, compare_dict, load_compare, pane_rects


def test_pane_rects_tile_the_picture():
    assert pane_rects(1, 300, 200) == [(0, 0, 300, 200)]
    assert pane_rects(2, 302, 200) == [(0, 0, 150, 200), (152, 0, 150, 200)]
    four = pane_rects(4, 302, 202)
    assert four == [(0, 0, 150, 100), (152, 0, 150, 100), (0, 102, 150, 100), (152, 102, 150, 100)]


def test_layout_section_is_checked():
    mats = {"original": 1, "plm": 2}
    lay = Layout.from_dict({"panes": [{"a": "original", "mode": "split", "b": "plm"}, {"a": "plm"}],
                            "split": 0.25, "gain": 8}, mats)
    assert lay.panes == [PaneSpec("original", "split", "plm"), PaneSpec("plm")] and lay.split == 0.25
    assert Layout.from_dict(lay.to_dict(), mats) == lay
    bad = [({"panes": [{"a": "mrf"}]}, "'mrf' is not among the materials"),
           ({"panes": [{"a": "plm", "mode": "blend", "b": "original"}]}, "pane mode 'blend'"),
           ({"panes": [{"a": "plm", "mode": "difference"}]}, "without its second source"),
           ({"panes": [{"a": "plm"}] * 3}, "3 panes"),
           ({"panes": [{"a": "plm"}], "split": 2}, "split 2.0"),
           ({"pane": []}, "KeyError")]
    for d, why in bad:
        with pytest.raises(InputError, match=r"s.json: expected a 'compare' section.*" + why.replace("(", r"\(")):
            Layout.from_dict(d, mats, "s.json")


@pytest.fixture(scope="module")
def btf(tmp_path_factory):
    from btfstudio.core.geometry import sparse
    from test_viewport import _save_models, _synthetic_btf
    path = _synthetic_btf(tmp_path_factory.mktemp("cmp") / "s.btfd", sparse(), sparse(), H=16, W=16)
    _save_models(path)
    return path


def _scene_file(tmp_path, btf, compare=True):
    from btfstudio.render.scene import Camera, Light, Material, Scene, SceneObject
    sc = Scene([SceneObject("sphere", "original")],
               {"original": Material("original", str(btf)), "plm": Material("plm", str(btf), {"dataset": str(btf)})},
               Camera(50, 250, 300), Light(40, 130, 400), background=(0.0, 0.0, 0.0))
    lay = Layout([PaneSpec("original", "split", "plm"), PaneSpec("original", "difference", "plm")], 0.5, 8.0)
    d = compare_dict(sc, lay) if compare else sc.to_dict()
    path = tmp_path / "c.scene.json"
    path.write_text(json.dumps(d))
    return path, sc, lay


@pytest.mark.gl
def test_panes_headless_equal_their_sources(tmp_path, btf):
    from btfstudio.render import Renderer
    from btfstudio.render.compare import render_panes
    path, sc, lay = _scene_file(tmp_path, btf)
    scene, layout = load_compare(path)
    assert layout == lay
    r = Renderer()
    try:
        img, info = render_panes(r, scene, layout, (162, 80))
        assert img.shape == (80, 162, 3) and [i["size"] for i in info] == [[80, 80], [80, 80]]
        assert all(i["drawn"] and i["ms"] > 0 for i in info)
        a = r.present(r.draw(scene, "original", (80, 80)), background=(0, 0, 0))
        b = r.present(r.draw(scene, "plm", (80, 80)), background=(0, 0, 0))
        assert np.array_equal(img[:, :38], a[:, :38]) and np.array_equal(img[:, 42:80], b[:, 42:80])
        fa, fb = r.draw(scene, "original", (80, 80)), r.draw(scene, "plm", (80, 80))
        d = r.present_difference(fa, fb, 8.0, background=(0, 0, 0))
        assert np.array_equal(img[:, 82:], d) and not np.array_equal(a, b)
    finally:
        r.release()
    # without a 'compare' section: the objects' materials, one per pane
    path2, _, _ = _scene_file(tmp_path, btf, compare=False)
    assert load_compare(path2)[1].panes == [PaneSpec("original")]


@pytest.mark.gl
def test_render_cli_panes(tmp_path, btf):
    from PIL import Image
    from btfstudio.cli import main
    path, _, _ = _scene_file(tmp_path, btf)
    out = tmp_path / "p.png"
    assert main(["render", "--scene", str(path), "--panes", "--size", "162x80", "--out", str(out), "--json"]) == 0
    with Image.open(out) as im:
        assert im.size == (162, 80)
        meta = json.loads(im.text["btfstudio-scene"])
        info = json.loads(im.text["btfstudio-render"])
    assert meta["compare"]["panes"][1] == {"a": "original", "mode": "difference", "b": "plm"}
    assert [p["mode"] for p in info["panes"]] == ["split", "difference"]
    assert load_compare(out)[1].panes[0] == PaneSpec("original", "split", "plm")     # the PNG opens as its scene
    with pytest.raises(InputError, match="--panes.*no --scene"):
        from btfstudio.commands.render import run_panes
        import argparse
        run_panes(argparse.Namespace(scene=None))
