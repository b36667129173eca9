"""Reflectance models (LM, PLM, PLM-C) rendered by OpenGL: the GPU half of thesis 8.2.5.

The thesis notes that PLM needs "only several additional linear operations which can be possibly
implemented in contemporary graphical hardware". :class:`GLReflectanceRenderer` does that with the
shaders ``btfstudio/shaders/plm.vert`` / ``plm.frag``. Each view's lobe parameters live on the GPU
as one RGBA32F texture array (two layers per channel); a frame evaluates eq. 8.13 per pixel for the
light, with the mapping coefficients interpolated between the three nearest lights on the CPU. The
three nearest views are blended additively with their barycentric weights. The result equals
:meth:`~btfstudio.core.models.reflectance.model.ReflectanceModel.render` to float32 precision (tested on
Mesa llvmpipe). This is where the 3D viewport will get its reflectance images from.

It needs an OpenGL 3.3 context: the caller's (a Qt GL widget's) or a standalone EGL one (headless,
``backend='egl'``). ``core/`` stays free of OpenGL; this module only imports moderngl.
"""
from __future__ import annotations

from importlib import resources

import numpy as np

from ..core.errors import InputError
from ..core.geometry import sph_to_vec_deg
from ..core.models.reflectance.plm import is_identity

__all__ = ["MAX_COEF", "shader_source", "standalone_context", "GLReflectanceRenderer", "GLModel"]

MAX_COEF = 16  # mapping coefficients per channel the shader takes (degree ≤ 15)


def shader_source(name: str) -> str:
    """Text of a shader shipped in ``btfstudio/shaders``."""
    return resources.files("btfstudio").joinpath("shaders", name).read_text()


def standalone_context():
    """A headless OpenGL 3.3 context (EGL; Mesa's llvmpipe where there is no GPU)."""
    import moderngl
    try:
        return moderngl.create_standalone_context(backend="egl", require=330)
    except Exception as exc:  # moderngl raises plain Exceptions for missing EGL/GL
        raise InputError("OpenGL (EGL)", "a standalone OpenGL 3.3 context",
                         f"none could be made ({exc}); install libegl1 and libgl1-mesa-dri") from exc


class GLReflectanceRenderer:
    """Render a :class:`~btfstudio.core.models.reflectance.model.ReflectanceModel` with OpenGL.

    Parameters
    ----------
    model : the reflectance model (lm, plm or plmc).
    ctx : a moderngl context (default: a new standalone EGL context).
    """

    def __init__(self, model, ctx=None):
        self.model = model
        self.ctx = ctx or standalone_context()
        self.program = self.ctx.program(vertex_shader=shader_source("plm.vert"),
                                        fragment_shader=shader_source("plm.frag"))
        self.vao = self.ctx.vertex_array(self.program, [])
        H, W = model.shape
        self.size = (int(W), int(H))
        self.target = self.ctx.texture(self.size, 4, dtype="f4")
        self.fbo = self.ctx.framebuffer(color_attachments=[self.target])
        self._textures = {}
        c = model.arrays.get("coef")
        if c is not None and np.shape(c)[-1] > MAX_COEF:
            raise InputError(getattr(model, "path", "model"), f"mapping polynomials of degree < {MAX_COEF}",
                             f"degree {np.shape(c)[-1] - 1}")

    def release(self) -> None:
        for t in self._textures.values():
            t.release()
        self._textures.clear()
        for obj in (self.fbo, self.target, self.vao, self.program):
            obj.release()

    def _params_texture(self, v: int):
        """The lobe parameters of view ``v`` as a texture array (uploaded once per view)."""
        tex = self._textures.get(v)
        if tex is None:
            P = self.model.view_params(v)  # (H, W, 3, 5)
            H, W = P.shape[:2]
            layers = np.zeros((6, H, W, 4), np.float32)
            for c in range(3):
                layers[2 * c] = P[:, :, c, 0:4]
                layers[2 * c + 1, ..., 0] = P[:, :, c, 4]
            tex = self.ctx.texture_array((W, H, 6), 4, np.ascontiguousarray(layers).tobytes(), dtype="f4")
            import moderngl
            tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
            self._textures[v] = tex
        return tex

    def _set_coef(self, cw) -> None:
        """Uniforms of the mapping for one image: cw (3, K) coefficients or None (LM)."""
        if cw is None:
            self.program["K"].value = 0
            return
        cw = np.asarray(cw, np.float64)
        K = cw.shape[-1]
        flat = np.zeros((3, MAX_COEF), np.float32)
        flat[:, :K] = cw
        self.program["K"].value = K
        self.program["coef"].value = tuple(float(x) for x in flat.ravel())
        self.program["identity"].value = tuple(int(x) for x in is_identity(cw))

    def _draw(self, v: int, light, cw, weight: float) -> None:
        self._params_texture(v).use(location=0)
        self.program["params"].value = 0
        self.program["light"].value = tuple(float(x) for x in light)
        self.program["white"].value = float(self.model.white)
        self.program["weight"].value = float(weight)
        self._set_coef(cw)
        self.vao.render(mode=self.ctx.TRIANGLES, vertices=3)

    def _read(self) -> np.ndarray:
        W, H = self.size
        data = np.frombuffer(self.fbo.read(components=4, dtype="f4"), np.float32).reshape(H, W, 4)
        return data[..., :3].copy()

    def render_view(self, v: int, theta_l: float, phi_l: float) -> np.ndarray:
        """View ``v`` at any light (H, W, 3) linear: :meth:`ReflectanceModel.render_view` on the GPU."""
        light = sph_to_vec_deg(theta_l, phi_l)
        self.fbo.use()
        self.fbo.clear(0.0, 0.0, 0.0, 0.0)
        self.ctx.disable(self.ctx.BLEND)
        self._draw(int(v), light, self.model.mapping_at(int(v), light), 1.0)
        return self._read()

    def render(self, theta_l: float, phi_l: float, theta_v: float, phi_v: float) -> np.ndarray:
        """Any (θl, φl, θv, φv) in degrees (H, W, 3) linear: the three nearest views blended on the GPU."""
        light = sph_to_vec_deg(theta_l, phi_l)
        vi, vw = self.model._view_weights(theta_v, phi_v)
        self.fbo.use()
        self.fbo.clear(0.0, 0.0, 0.0, 0.0)
        self.ctx.enable(self.ctx.BLEND)
        self.ctx.blend_func = (self.ctx.ONE, self.ctx.ONE)
        try:
            for k in range(vi.shape[1]):
                if vw[0, k] <= 0:
                    continue
                v = int(vi[0, k])
                self._draw(v, light, self.model.mapping_at(v, light), float(vw[0, k]))
        finally:
            self.ctx.disable(self.ctx.BLEND)
        return self._read()


class GLModel:
    """A reflectance model whose :meth:`render` runs on the GPU; everything else is the model's own
    (so :func:`~btfstudio.core.models.reflectance.synth.synthesize` tiles GPU renderings unchanged)."""

    def __init__(self, model, renderer: GLReflectanceRenderer | None = None):
        self._model = model
        self.renderer = renderer or GLReflectanceRenderer(model)

    def __getattr__(self, name):
        return getattr(self._model, name)

    def render(self, theta_l, phi_l, theta_v, phi_v):
        return self.renderer.render(theta_l, phi_l, theta_v, phi_v)
