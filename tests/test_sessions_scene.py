"""Blind comparison sessions on the scene viewport (issues 15 + 16): designs whose scenes name a mesh are
rendered by the viewport's 'scene' stimulus renderer (btfstudio.render.stimuli), stored by content hash
with their scene settings, and run with simulated observers. GL renders stay ≤ 96×64."""
from __future__ import annotations

import json

import numpy as np
import pytest

from btfstudio.core.errors import InputError
from btfstudio.core.geometry import sparse
from btfstudio.core.sessions.design import design_from_dict

pytestgl = pytest.mark.gl


@pytest.fixture(scope="module")
def btf_models(tmp_path_factory):
    from test_viewport import _save_models, _synthetic_btf
    root = tmp_path_factory.mktemp("sessions_scene")
    btf = _synthetic_btf(root / "synthetic.btfd", sparse(), sparse())
    return btf, _save_models(btf)


def _design(btf, models, **scene):
    sc = {"id": "armrest", "mesh": "armrest", "view": [55, 250], "light": [40, 130], "size": [96, 64], **scene}
    return {"name": "armrest", "protocol": "2afc-reference", "trials": 6, "catch": 1, "practice": 0, "seed": 1,
            "materials": [{"id": "syn", "dataset": str(btf), "sources": [
                {"id": "original"}, {"id": "plm", "kind": "model", "model": str(models["plm"])},
                {"id": "mrf", "kind": "model", "model": str(models["mrf"]), "seed": 1}]}],
            "scenes": [sc]}


# --------------------------------------------------------------------------- designs (no GL)

def test_mesh_designs_default_to_the_scene_renderer(tmp_path):
    mats = [{"id": "m", "preset": "leather", "size": 24, "sources": [
        {"id": "original"}, {"id": "b", "kind": "distorted", "distortion": "blur"}]}]
    flat = design_from_dict({"materials": mats, "scenes": [{"id": "s", "view": [30, 0], "light": [45, 90]}]})
    assert flat.options.renderer == "sample"
    d = design_from_dict({"materials": mats, "scenes": [
        {"id": "a", "mesh": "armrest", "view": [55, 250], "light": [40, 130], "size": [192, 128],
         "camera": [55, 250, 420], "light_distance": 500},
        {"id": "f", "mesh": "objs/part.obj", "view": [30, 0], "light": [45, 90]}]}, tmp_path)
    assert d.options.renderer == "scene"
    a, f = d.scenes
    assert a["mesh"] == "armrest" and a["size"] == [192, 128] and a["camera"] == [55, 250, 420]
    assert f["mesh"] == str((tmp_path / "objs" / "part.obj").resolve())       # files relative to the design
    explicit = design_from_dict({"materials": mats, "renderer": "sample",
                                 "scenes": [{"id": "a", "mesh": "sphere", "view": [0, 0], "light": [0, 0]}]})
    assert explicit.options.renderer == "sample"                              # a named renderer is kept
    with pytest.raises(InputError, match=r"camera.*only with a 'mesh'"):
        design_from_dict({"materials": mats, "scenes": [{"id": "s", "view": [0, 0], "light": [0, 0],
                                                         "camera": [10, 0, 300]}]})
    with pytest.raises(InputError, match=r"scene a camera: \[θ, φ\]"):
        design_from_dict({"materials": mats, "scenes": [{"id": "a", "mesh": "armrest", "view": [0, 0],
                                                         "light": [0, 0], "camera": "above"}]})
    with pytest.raises(InputError, match=r"size H"):
        design_from_dict({"materials": mats, "scenes": [{"id": "a", "view": [0, 0], "light": [0, 0],
                                                         "size": [64, 2]}]})


def test_flat_sample_renderer_takes_a_rectangle_and_refuses_meshes():
    from btfstudio.core.sessions.stimuli import SampleRenderer
    r = SampleRenderer()
    mat = {"id": "m", "preset": "leather", "size": 32, "seed": 0}
    img = r({"material": mat, "source": {"id": "original", "kind": "original"},
             "scene": {"id": "s", "view": [0, 0], "light": [30, 0], "size": [24, 16]}})
    assert img.shape == (16, 24, 3)
    with pytest.raises(InputError, match="mesh"):
        r({"material": mat, "source": {"id": "original", "kind": "original"},
           "scene": {"id": "s", "view": [0, 0], "light": [30, 0], "mesh": "armrest"}})


def test_unregistered_scene_renderer_says_who_registers_it(monkeypatch):
    from btfstudio.core.sessions import stimuli
    monkeypatch.setattr(stimuli, "_RENDERERS", {k: v for k, v in stimuli._RENDERERS.items() if k != "scene"})
    with pytest.raises(InputError, match=r"btfstudio\.render\.stimuli\.register"):
        stimuli.get_renderer("scene")


# --------------------------------------------------------------------------- GL: the scene renderer

@pytestgl
def test_scene_renderer_draws_each_source_and_hashes_its_pixels(btf_models):
    from btfstudio.core.sessions.stimuli import render_display
    from btfstudio.render.stimuli import SceneStimulusRenderer
    btf, models = btf_models
    des = design_from_dict(_design(btf, models))
    r = SceneStimulusRenderer()
    try:
        stims, lins = {}, {}
        for cid, c in des.conditions.items():
            if c.spec["source"].get("kind") == "distorted":
                continue
            stims[c.source], lins[c.source] = render_display(c.spec, r, 1.0)
            assert stims[c.source].pixels.shape == (64, 96, 3)
            drawn = stims[c.source].settings["render"]
            assert drawn["viewport_scene"]["objects"][0]["mesh"] == "armrest"
            assert drawn["viewport_scene"]["camera"]["distance"] > 0            # fitted to the picture
            assert 0.1 < drawn["coverage"] < 0.9
        assert stims["mrf"].settings["render"]["source_kind"] == "mrf"
        assert stims["plm"].settings["render"]["source_kind"] == "plm"
        # the sources differ where the armrest is; where it is not, the surround grey (NaN in linear)
        bg = np.isnan(lins["original"]).any(-1)
        assert bg.mean() > 0.2 and np.all(stims["original"].pixels[bg] == 128)
        assert stims["original"].settings["background"] == 128
        for a, b in (("original", "plm"), ("original", "mrf"), ("plm", "mrf")):
            pa, pb = stims[a].pixels.astype(int), stims[b].pixels.astype(int)
            assert stims[a].hash != stims[b].hash
            assert np.mean(np.abs(pa - pb).max(-1)[~bg] > 2) > 0.2, (a, b)
            assert np.array_equal(pa[bg], pb[bg])
        spec = des.conditions["syn/plm/armrest"].spec
        # the same settings give the same pixels, in another renderer (another GL context) too
        r2 = SceneStimulusRenderer()
        try:
            again, _ = render_display(spec, r2, 1.0)
        finally:
            r2.release()
        assert again.hash == stims["plm"].hash
        moved = design_from_dict(_design(btf, models, view=[55, 230])).conditions["syn/plm/armrest"].spec
        assert render_display(moved, r, 1.0)[0].hash != stims["plm"].hash      # another camera, other pixels
        lit = design_from_dict(_design(btf, models, background=[0.2, 0.2, 0.2])).conditions["syn/plm/armrest"].spec
        px = render_display(lit, r, 0.0)[0].pixels
        assert np.all(px[bg] == round(255 * ((1.055 * 0.2 ** (1 / 2.4)) - 0.055)))  # a background of its own
    finally:
        r.release()


@pytestgl
def test_armrest_session_renders_through_the_scene_renderer_and_runs(btf_models, tmp_path, capsys):
    from btfstudio.cli import main
    from btfstudio.core.sessions.analysis import AnalysisOptions
    from btfstudio.core.sessions.report import analyse_session
    from btfstudio.core.sessions.store import open_session
    btf, models = btf_models
    (tmp_path / "d.json").write_text(json.dumps(_design(btf, models)))
    s = str(tmp_path / "s.sqlite")
    assert main(["session", "new", str(tmp_path / "d.json"), "--out", s, "--json"]) == 0
    info = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert info["renderer"] == "scene" and info["stimuli"] == 4 and info["conditions"] == 4
    with open_session(s) as st:
        stims = st.stimuli()
        assert {x["renderer"] for x in stims} == {"scene"}
        assert all(x["width"] == 96 and x["height"] == 64 for x in stims)
        assert all(x["settings"]["render"]["viewport_scene"]["light"]["distance"] == 600.0 for x in stims)
        conds = {c["source"]: c for c in st.conditions()}
        assert len({conds[k]["stimulus"] for k in ("original", "plm", "mrf")}) == 3
    (tmp_path / "o.json").write_text(json.dumps({"seed": 4, "true_jod": {"original": 0.0, "plm": -0.4, "mrf": -2.0},
                                                 "thurstone": 6, "random": 1}))
    assert main(["session", "run", s, "--simulate", str(tmp_path / "o.json"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["responses"] == 7 * 7
    a = analyse_session(s, tmp_path / "rep", AnalysisOptions(bootstrap=60, seed=0))
    c = {x["source"]: x for x in a["groups"][0]["conditions"]}
    assert c["original"]["jod"] == 0 and c["mrf"]["jod"] < 0 and "sim-random01" in a["flagged"]
    assert (tmp_path / "rep" / "index.html").exists()
