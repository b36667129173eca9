"""Frames of the renderer keep their own pictures (the Compare panel's split and difference panes draw two
sources at one size), and the targets adaptive resolution leaves behind stay bounded. Renders ≤ 32²."""
import numpy as np
import pytest

from btfstudio.render.scene import Camera, Light, Material, Scene, SceneObject

pytestmark = pytest.mark.gl


@pytest.fixture(scope="module")
def renderer():
    from btfstudio.render import Renderer
    r = Renderer()
    yield r
    r.release()


def _flat(value):
    from btfstudio.render.sources import PlainSource
    return PlainSource(image=np.full((8, 8, 3), value))


SCENE = Scene([SceneObject("sphere", "x")], {"x": Material("plain")}, Camera(50, 250, 300),
              Light(0, 0, 300, directional=True), background=(0.0, 0.0, 0.0))


def test_two_frames_of_one_size_keep_their_pictures(renderer):
    dark, bright = _flat(0.2), _flat(0.8)
    a = renderer.draw(SCENE, dark, (32, 32))
    b = renderer.draw(SCENE, bright, (32, 32))
    assert a.texture is not b.texture
    la, ma = a.read()
    lb, mb = b.read()
    assert ma.sum() > 100 and np.array_equal(ma, mb)
    assert lb[mb].mean() > 2.5 * la[ma].mean()
    d = renderer.present_difference(a, b, 1.0, background=(0, 0, 0), colorbar=False)
    assert d[ma].mean() > 40                 # not the difference of a frame with itself
    s = renderer.present_split(a, b, 0.5, background=(0, 0, 0))
    pa, pb = renderer.present(a, background=(0, 0, 0)), renderer.present(b, background=(0, 0, 0))
    assert np.array_equal(s[:, :12], pa[:, :12]) and np.array_equal(s[:, 20:], pb[:, 20:])
    assert not np.array_equal(pa[ma], pb[mb])


def test_a_dropped_frame_frees_its_target_and_spares_are_bounded(renderer):
    src = _flat(0.5)
    a = renderer.draw(SCENE, src, (24, 24))
    tex = a.texture
    del a
    b = renderer.draw(SCENE, src, (24, 24))
    assert b.texture is tex                  # reused once nobody holds it
    ctx = renderer.ctx
    col = ctx.texture((40, 40), 4)
    fbo = ctx.framebuffer([col])
    for k in range(30):                      # adaptive resolution: many sizes, upsampled into a viewport
        renderer.present(renderer.draw(SCENE, src, (8 + k, 8 + k)), fbo, (0, 0, 40, 40))
    fbo.release(); col.release()
    for kind in ("linear", "display"):
        assert len([k for k in renderer._targets if k[0] == kind]) <= renderer.SPARE_FRAME_TARGETS + 2
    frame_targets = sum(len(v) for v in renderer._frame_slots.values())     # the frames' own pool
    assert 1 <= frame_targets <= renderer.SPARE_FRAME_TARGETS + 2
    assert b.read()[1].sum() > 50            # a held frame survives the eviction
