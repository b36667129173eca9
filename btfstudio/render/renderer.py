"""The viewport renderer: scenes → frames on any moderngl context (standalone EGL or a Qt widget's).

See :mod:`btfstudio.render` for the API summary. Two passes share one vertex stage:

* the **fragment-data pass** (``fragdata.frag``) writes, per fragment, (θv, φv, θl, φl), uv (mm), the
  level of detail, the light factor, the world position and the primitive: what the CPU reference and
  the angle test read back;
* a **source pass** (``src_*.glsl`` + ``source_main.glsl``) writes linear radiance (RGBA32F, alpha =
  coverage) into an offscreen :class:`Frame`, which :meth:`Renderer.present` (and ``present_split``,
  ``present_difference``) put on the caller's framebuffer (exposure, sRGB), or read back.

Interactive frames (``draw(..., scale < 1)``, adaptive resolution) take the **deferred path**: a G-buffer
pass (``gbuffer.frag``) stores each fragment's ``Frag`` (tangent-frame view and light, uv, level of
detail, light factor), then one full-frame pass per source (``deferred_main.glsl`` + the same
``shade()``) shades every covered pixel once. A software rasteriser (llvmpipe) runs the fragment shader
on whole 4×4 blocks per triangle, so at 1/8 scale, where the armrest's triangles cover a pixel or less,
the forward pass ran a source's shader several times per pixel. The G-buffer depends only on the
geometry (camera, light, objects, size), so panes of one size drawn in a row with different sources
share it (the Compare panel's four panes rasterise the mesh once). The result equals the forward pass.
"""
from __future__ import annotations

import json
import time
import weakref
from collections import OrderedDict
from dataclasses import dataclass, field
from importlib import resources

import numpy as np

from ..core.errors import InputError
from ..core.geometry import sph_to_vec
from .mesh import Mesh, coarser, make_mesh
from .scene import Material, Scene
from .sources import Source, open_source

__all__ = ["Renderer", "Frame", "FragmentData", "AdaptiveResolution", "standalone_context", "colormap",
           "require_context"]

GLSL_VERSION = "#version 330\n"
#: at most this many internal render targets (display, G-buffer, fragment data) stay allocated
TARGET_CACHE = 24
#: at most this many frame targets no Frame holds stay allocated
FREE_FRAME_TARGETS = 8


def _shader(name: str) -> str:
    return resources.files("btfstudio").joinpath("shaders", name).read_text()


def standalone_context(backend: str = "egl"):
    """A headless OpenGL 3.3 context (EGL by default; Mesa's llvmpipe where there is no GPU)."""
    import moderngl
    try:
        return moderngl.create_standalone_context(backend=backend, require=330)
    except Exception as exc:  # moderngl / glcontext raise plain Exceptions
        raise InputError(f"OpenGL ({backend.upper()} standalone context)", "an OpenGL 3.3 context",
                         f"none could be made ({exc}); install libegl1 and libgl1-mesa-dri, or pass the "
                         f"context of a GL widget") from exc


def require_context(ctx):
    """Check that ``ctx`` is a usable moderngl context of OpenGL ≥ 3.3; raise :class:`InputError` naming it."""
    try:
        import moderngl
    except ImportError as exc:  # pragma: no cover - moderngl is a dependency
        raise InputError("OpenGL", "the moderngl package", "not installed") from exc
    if ctx is None or not isinstance(ctx, moderngl.Context):
        raise InputError("OpenGL context", "a moderngl.Context (moderngl.create_context() in the widget's GL "
                         "callback, or render.standalone_context())", "None" if ctx is None else type(ctx).__name__)
    try:
        version = int(ctx.version_code)
        renderer = ctx.info.get("GL_RENDERER", "?")
    except Exception as exc:
        raise InputError("OpenGL context", "a current, live context", f"unusable ({exc})") from exc
    if version < 330:
        raise InputError(f"OpenGL context ({renderer})", "OpenGL 3.3 or later", f"version {version / 100:.1f}")
    return ctx


def colormap(n: int = 256) -> np.ndarray:
    """The difference colour map (viridis, polynomial fit) as (n, 3) uint8, for the panel's colour bar."""
    t = np.linspace(0, 1, n)[:, None]
    c = [np.array(v) for v in ((0.2777273272234177, 0.005407344544966578, 0.3340998053353061),
                               (0.1050930431085774, 1.404613529898575, 1.384590162594685),
                               (-0.3308618287255563, 0.214847559468213, 0.09509516302823659),
                               (-4.634230498983486, -5.799100973351585, -19.33244095627987),
                               (6.228269936347081, 14.17993336680509, 56.69055260068105),
                               (4.776384997670288, -13.74514537774601, -65.35303263337234),
                               (-5.435455855934631, 4.645852612178535, 26.3124352495832))]
    rgb = c[6]
    for k in range(5, -1, -1):
        rgb = c[k] + t * rgb
    return np.round(np.clip(rgb, 0, 1) * 255).astype(np.uint8)


def _encode(v):
    v = np.clip(np.asarray(v, np.float64), 0, 1)
    return np.where(v <= 0.0031308, v * 12.92, 1.055 * v ** (1 / 2.4) - 0.055)


@dataclass
class FragmentData:
    """Per-pixel data of the fragment-data pass, flattened (row 0 = top of the picture).

    Angles in radians; ``u``, ``v`` in mm of the sample; ``lod_mm`` = log2 of the pixel footprint in mm;
    ``att`` the light factor; ``pos`` world position (mm); ``prim`` the primitive, ``obj`` the object.
    """

    shape: tuple
    mask: np.ndarray
    theta_v: np.ndarray
    phi_v: np.ndarray
    theta_l: np.ndarray
    phi_l: np.ndarray
    u: np.ndarray
    v: np.ndarray
    lod_mm: np.ndarray
    att: np.ndarray
    pos: np.ndarray
    prim: np.ndarray
    obj: np.ndarray

    def view_vectors(self, sel=slice(None)) -> np.ndarray:
        return sph_to_vec(self.theta_v[sel], self.phi_v[sel])

    def light_vectors(self, sel=slice(None)) -> np.ndarray:
        return sph_to_vec(self.theta_l[sel], self.phi_l[sel])

    def image(self, name: str) -> np.ndarray:
        a = getattr(self, name)
        return a.reshape(self.shape + a.shape[1:])


class Frame:
    """An offscreen frame: linear radiance in an RGBA32F texture (alpha = coverage), ``size`` = (W, H).

    The texture belongs to the frame until the frame is released (:meth:`release`) or garbage: the
    renderer's next draws of the same size use other textures, so frames of two panes can be presented
    together (split, difference)."""

    def __init__(self, renderer, texture, size, source_kind, ms, deferred=False):
        self.renderer = renderer
        self.texture = texture
        self.size = tuple(size)
        self.source = source_kind
        self.ms = ms
        self.deferred = bool(deferred)
        self._slot = None

    def release(self) -> None:
        """Give the frame's texture back to the renderer for its next draws (the frame is unusable after)."""
        if self._slot is not None:
            self._slot[3] = None
            self._slot = None
        self.texture = None

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        """(image (H, W, 3) float32 linear, mask (H, W) bool), row 0 at the top."""
        W, H = self.size
        a = np.frombuffer(self.texture.read(), np.float32).reshape(H, W, 4)[::-1]
        return np.ascontiguousarray(a[..., :3]), a[..., 3] > 0.5


class AdaptiveResolution:
    """Render scale for interaction: while the camera or light moves, the largest scale (≤ 1, ≥
    ``min_scale``) whose predicted frame time meets ``target_ms``; full resolution when still.

    Use: ``s = ar.scale(moving)``; draw at ``s``; ``ar.update(frame_ms, s)``.
    """

    def __init__(self, target_ms: float = 80.0, min_scale: float = 0.125):
        self.target_ms = float(target_ms)
        self.min_scale = float(min_scale)
        self._full_ms = None   # predicted frame time at scale 1
        self._fixed_ms = 0.0   # time that does not scale with pixels (presentation, uploads)

    def scale(self, moving: bool) -> float:
        if not moving or self._full_ms is None:
            return 1.0 if not moving else 0.5
        budget = max(self.target_ms - self._fixed_ms, 1e-3)
        s = float(np.sqrt(budget / max(self._full_ms, 1e-6)))
        s = np.floor(s * 32.0) / 32.0   # steps of 1/32: a few frame sizes, not a new one every frame
        return float(np.clip(s, self.min_scale, 1.0))

    def update(self, frame_ms: float, scale: float, fixed_ms: float = 0.0) -> None:
        full = max(frame_ms - fixed_ms, 1e-3) / max(scale * scale, 1e-6)
        self._full_ms = full if self._full_ms is None else 0.5 * (self._full_ms + full)
        self._fixed_ms = float(fixed_ms)


def lod_factor(scale: float) -> int:
    """How much coarser procedural meshes are drawn at a render ``scale`` (deferred frames): 4 at ≤ 0.15,
    2 below 0.5, else 1 (their facets stay a fraction of a pixel off the true surface at that scale)."""
    return 4 if scale <= 0.15 else (2 if scale < 0.5 else 1)


class Renderer:
    """Render :class:`~btfstudio.render.scene.Scene` objects with any source on a moderngl context.

    Parameters
    ----------
    ctx : a moderngl context (a Qt ``QOpenGLWidget``: ``moderngl.create_context()`` inside
        ``initializeGL``/``paintGL``), or None for a standalone EGL context.
    """

    def __init__(self, ctx=None, *, backend: str = "egl"):
        self.ctx = require_context(ctx if ctx is not None else standalone_context(backend))
        self._own_ctx = ctx is None
        self._programs: dict = {}
        self._meshes: dict = {}
        self._buffers_gl: dict = {}
        self._vaos: dict = {}
        self._sources: dict = {}
        self._targets: OrderedDict = OrderedDict()   # internal targets, least recently used first
        self._frame_slots: dict = {}                 # size -> [[fbo, colour, depth, owner weakref], ...]
        self._gbuf_keys: dict = {}                   # size -> geometry key of the G-buffer's content
        self._spheres: dict = {}                     # id(mesh) -> (bounding-box centre, radius)
        self._present = None
        #: how a frame smaller than the viewport is enlarged: "linear" (bilinear) or "nearest"
        self.upsample = "linear"
        #: reduced-scale deferred frames draw procedural shapes at a lower resolution (see :func:`lod_factor`)
        self.lod = True
        self._lods: dict = {}
        self.timings: dict = {}

    # ------------------------------------------------------------------ resources
    def release(self) -> None:
        for s in self._sources.values():
            s.release()
        for d in (self._vaos, self._targets):
            for v in d.values():
                for x in (v if isinstance(v, tuple) else (v,)):
                    x.release()
        for slots in self._frame_slots.values():
            for sl in slots:
                for x in sl[:3]:
                    x.release()
        self._frame_slots.clear(); self._gbuf_keys.clear(); self._spheres.clear(); self._lods.clear()
        for vbo, ibo in self._buffers_gl.values():
            vbo.release(); ibo.release()
        for p in self._programs.values():
            p.release()
        if self._present:
            for v in self._present.values():
                for x in (v if isinstance(v, tuple) else (v,)):
                    x.release()
            self._present = None
        self._programs.clear(); self._meshes.clear(); self._buffers_gl.clear(); self._vaos.clear(); self._sources.clear(); self._targets.clear()
        if self._own_ctx:
            self.ctx.release()

    def source(self, scene: Scene | None, which) -> Source:
        """The (cached) :class:`Source` for a material name of ``scene``, a :class:`Material` or a Source."""
        if isinstance(which, Source):
            return which
        mat = which if isinstance(which, Material) else scene.material(which)
        base = None if scene is None else scene.base
        key = (mat.key(), None if base is None else str(base))
        src = self._sources.get(key)
        if src is None:
            src = open_source(mat, base)
            self._sources[key] = src
        return src

    def mesh(self, spec) -> Mesh:
        if isinstance(spec, str) and spec in self._meshes:   # the common case, without json
            return self._meshes[spec]
        key = id(spec) if isinstance(spec, Mesh) else (spec if isinstance(spec, str) else
                                                       json.dumps(spec, sort_keys=True, default=str))
        m = self._meshes.get(key)
        if m is None:
            m = self._meshes[key] = make_mesh(spec)
        return m

    def _lod_mesh(self, mesh: Mesh, factor: int) -> Mesh:
        if factor <= 1:
            return mesh
        key = (id(mesh), factor)
        m = self._lods.get(key)
        if m is None or m[1] is not mesh:
            m = self._lods[key] = (coarser(mesh, factor, floor=16), mesh)
        return m[0]

    def _buffers(self, mesh: Mesh):
        key = id(mesh)
        b = self._buffers_gl.get(key)
        if b is None:
            b = (self.ctx.buffer(mesh.interleaved().tobytes()), self.ctx.buffer(mesh.faces.tobytes()))
            self._buffers_gl[key] = b
        return b

    def _program(self, frag_parts, defines=(), vertex_defines=(), fullscreen=False):
        key = (tuple(frag_parts), tuple(defines), tuple(vertex_defines), fullscreen)
        p = self._programs.get(key)
        if p is None:
            d = "".join(f"#define {k} {v}\n" for k, v in defines)
            vd = "".join(f"#define {k} {v}\n" for k, v in vertex_defines)
            if fullscreen:   # a triangle over the viewport (the deferred shading pass)
                vs = _shader("present.vert")
            else:
                vs = GLSL_VERSION + vd + (_shader("atlas.glsl") if vertex_defines else "") + _shader("scene.vert")
            fs = GLSL_VERSION + d + "".join(_shader(f) for f in frag_parts)
            try:
                p = self.ctx.program(vertex_shader=vs, fragment_shader=fs)
            except Exception as exc:
                raise InputError(f"shaders {', '.join(frag_parts)}", "GLSL 3.30 that this context compiles",
                                 f"{type(exc).__name__}: {exc}") from exc
            self._programs[key] = p
        return p

    def _source_program(self, src: Source, deferred: bool = False):
        parts = ["common.glsl", "atlas.glsl"]
        if src.uses_lookup:
            parts.append("dirlut.glsl")
        if deferred:
            parts += [src.glsl, "deferred_main.glsl"]
            return self._program(parts, (("DEFERRED", 1),) + tuple(sorted(src.defines.items())), (), True)
        parts += [src.glsl, "source_main.glsl"]
        vdef = (("DISPLACE", 1),) if src.displacement else ()
        return self._program(parts, tuple(sorted(src.defines.items())), vdef)

    def _fullscreen_vao(self, prog):
        key = (id(prog), None)
        v = self._vaos.get(key)
        if v is None:
            v = self._vaos[key] = self.ctx.vertex_array(prog, [])
        return v

    def _vao(self, prog, mesh):
        key = (id(prog), id(mesh))
        v = self._vaos.get(key)
        if v is None:
            vbo, ibo = self._buffers(mesh)
            sizes = {"in_pos": 3, "in_nrm": 3, "in_tan": 4, "in_uv": 2}
            names = [n for n in sizes if n in prog]
            fmt = " ".join(f"{k}f" if n in names else f"{4 * k}x" for n, k in sizes.items())
            v = self.ctx.vertex_array(prog, [(vbo, fmt, *names)], index_buffer=ibo, index_element_size=4)
            self._vaos[key] = v
        return v

    #: frame targets kept for reuse that no live Frame holds, and display targets kept (adaptive resolution
    #: makes many sizes)
    SPARE_FRAME_TARGETS = FREE_FRAME_TARGETS

    def _frame_target(self, size):
        """A linear RGBA32F target (fbo, colour, depth, slot) that no live :class:`Frame` holds."""
        size = tuple(size)
        slots = self._frame_slots.setdefault(size, [])
        for sl in slots:
            if sl[3] is None or sl[3]() is None:
                break
        else:
            col = self.ctx.texture(size, 4, dtype="f4")
            col.filter = (self._mgl().LINEAR, self._mgl().LINEAR)
            col.repeat_x = col.repeat_y = False
            depth = self.ctx.depth_renderbuffer(size)
            sl = [self.ctx.framebuffer([col], depth), col, depth, None]
            slots.append(sl)
            self._trim_frame_targets(size)
        return sl

    def _trim_frame_targets(self, keep):
        """Release free frame targets beyond :data:`FREE_FRAME_TARGETS`, other sizes first."""
        free = [(sz, sl) for sz, slots in self._frame_slots.items() for sl in slots
                if sl[3] is None or sl[3]() is None]
        free.sort(key=lambda x: x[0] == keep)
        for sz, sl in free[:max(0, len(free) - self.SPARE_FRAME_TARGETS)]:
            for x in sl[:3]:
                x.release()
            self._frame_slots[sz].remove(sl)
            if not self._frame_slots[sz]:
                del self._frame_slots[sz]

    def _target(self, size, kind="display"):
        key = (kind, tuple(size))
        t = self._targets.get(key)
        if t is None:
            if kind == "fragdata":
                cols = [self.ctx.texture(size, 4, dtype="f4") for _ in range(4)]
                depth = self.ctx.depth_renderbuffer(size)
                t = (self.ctx.framebuffer(cols, depth), *cols, depth)
            elif kind == "gbuffer":
                cols = [self.ctx.texture(size, 4, dtype="f4") for _ in range(3)]
                depth = self.ctx.depth_renderbuffer(size)
                t = (self.ctx.framebuffer(cols, depth), *cols, depth)
            else:  # display (8-bit, filtered for the upsampling pass)
                col = self.ctx.texture(size, 4)
                col.filter = (self._mgl().LINEAR, self._mgl().LINEAR)
                col.repeat_x = col.repeat_y = False
                t = (self.ctx.framebuffer([col]), col)
            self._targets[key] = t
            if kind == "display":      # used within one present call only: keep the few latest sizes
                old = [k for k in self._targets if k[0] == "display" and k != key]
                for k in old[:max(0, len(old) - self.SPARE_FRAME_TARGETS)]:
                    for x in self._targets.pop(k):
                        x.release()
            while len(self._targets) > TARGET_CACHE:   # least recently used first
                (k, sz), old = self._targets.popitem(last=False)
                if k == "gbuffer":
                    self._gbuf_keys.pop(sz, None)
                for x in old:
                    x.release()
        else:
            self._targets.move_to_end(key)
        return t

    @staticmethod
    def _mgl():
        import moderngl
        return moderngl

    # ------------------------------------------------------------------ uniforms
    @staticmethod
    def _set(prog, name, value):
        if name in prog:
            u = prog[name]
            if isinstance(value, np.ndarray):
                value = tuple(float(x) for x in value.T.ravel()) if value.ndim == 2 else tuple(float(x) for x in value)
            u.value = value

    def _frame_values(self, scene: Scene, size) -> dict:
        """The per-frame uniforms (camera, light) as GL values, computed once per draw."""
        W, H = size
        cam = scene.camera
        near, far = self._depth_range(scene)
        VP = np.asarray(cam.projection_matrix(W / H, near, far) @ cam.view_matrix(), np.float32)
        L = scene.light
        lv = L.direction if L.directional else L.position(cam.target)
        return {"view_proj": tuple(float(x) for x in VP.T.ravel()), "cam_pos": tuple(map(float, cam.position)),
                "cam_back": tuple(map(float, cam.direction)), "cam_ortho": int(bool(cam.ortho)),
                "light_vec": tuple(map(float, lv)), "light_directional": int(bool(L.directional)),
                "light_intensity": float(L.intensity), "light_ref": float(L.distance)}

    @staticmethod
    def _apply(prog, values: dict) -> None:
        for k, v in values.items():
            if k in prog:
                prog[k].value = v

    def _frame_uniforms(self, prog, scene: Scene, size):
        self._apply(prog, self._frame_values(scene, size))

    @staticmethod
    def _object_values(obj) -> dict:
        M = obj.model_matrix()
        N = np.linalg.inv(M[:3, :3]).T
        return {"model": tuple(float(x) for x in np.asarray(M, np.float32).T.ravel()),
                "model_n": tuple(float(x) for x in np.asarray(N, np.float32).T.ravel())}

    def _object_uniforms(self, prog, obj):
        self._apply(prog, self._object_values(obj))

    def _sphere(self, m: Mesh):
        """(bounding-box centre, bounding-sphere radius) of a mesh, cached."""
        s = self._spheres.get(id(m))
        if s is None or s[2] is not m:
            s = self._spheres[id(m)] = (m.bounds().mean(0), m.radius(), m)
        return s[0], s[1]

    def _depth_range(self, scene: Scene):
        cam = scene.camera
        cp = cam.position
        lo, hi = np.inf, 0.0
        for o in scene.objects:
            m = self.mesh(o.mesh)
            M = o.model_matrix()
            centre, radius = self._sphere(m)
            c = M[:3, :3] @ centre + M[:3, 3]
            r = radius * float(o.scale) * 1.05 + 1e-3
            d = float(np.linalg.norm(cp - c))
            lo, hi = min(lo, d - r), max(hi, d + r)
        far = max(hi, 1e-2)
        near = max(lo, far * 1e-3)
        return near, far

    # ------------------------------------------------------------------ passes
    def fragment_data(self, scene: Scene, size, source=None) -> FragmentData:
        """The fragment-data pass at ``size`` = (W, H) (with ``source``'s vertex stage: displacement)."""
        W, H = (int(size[0]), int(size[1]))
        t = self._target((W, H), "fragdata")
        fbo = t[0]
        fbo.use()
        fbo.viewport = (0, 0, W, H)
        fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        self.ctx.enable(self.ctx.DEPTH_TEST)
        self.ctx.disable(self.ctx.BLEND)
        for i, o in enumerate(scene.objects):
            which = source if source is not None else (o.material if o.material in scene.materials else None)
            src = None if which is None else self.source(scene, which)
            vdef = (("DISPLACE", 1),) if src is not None and src.displacement else ()
            prog = self._program(["common.glsl", "fragdata.frag"], (), vdef)
            self._frame_uniforms(prog, scene, (W, H))
            if vdef:
                src.upload(self.ctx)
                src.bind(prog, 0, self._set)
            self._object_uniforms(prog, o)
            self._set(prog, "object_id", i)
            self._vao(prog, self.mesh(o.mesh)).render(self.ctx.TRIANGLES)
        self.ctx.disable(self.ctx.DEPTH_TEST)
        arr = [np.frombuffer(tx.read(), np.float32).reshape(H, W, 4)[::-1].reshape(-1, 4) for tx in t[1:5]]
        d, uv, pos, ids = arr
        return FragmentData((H, W), ids[:, 1] > 0.5, d[:, 0].astype(np.float64), d[:, 1].astype(np.float64),
                            d[:, 2].astype(np.float64), d[:, 3].astype(np.float64), uv[:, 0].astype(np.float64),
                            uv[:, 1].astype(np.float64), uv[:, 2].astype(np.float64), uv[:, 3].astype(np.float64),
                            pos[:, :3].astype(np.float64), np.round(pos[:, 3]).astype(np.int64),
                            np.round(ids[:, 0]).astype(np.int64))

    def draw(self, scene: Scene, source=None, size=(640, 480), *, scale: float = 1.0, sync: bool = True,
             deferred: bool | None = None) -> Frame:
        """Render ``scene`` into an offscreen linear :class:`Frame` of ``size`` × ``scale``.

        ``source`` (a material name, :class:`Material` or :class:`Source`) is worn by every object; None:
        each object wears its own material. With ``sync`` the call waits for the GPU (so ``Frame.ms`` is
        the frame's real time; interactive loops pass False and let the buffer swap wait). ``deferred``:
        shade through the G-buffer (default: when ``scale`` < 1, i.e. the interactive frames)."""
        W = max(1, int(round(size[0] * scale)))
        H = max(1, int(round(size[1] * scale)))
        use_def = (scale < 1.0) if deferred is None else bool(deferred)
        tp = time.perf_counter()
        jobs, groups = [], {}
        lod = lod_factor(scale) if (use_def and self.lod) else 1
        for o in scene.objects:   # sources, uploads and programs first: not part of the frame time
            src = self.source(scene, source if source is not None else o.material)
            src.upload(self.ctx)
            gid = groups.setdefault(id(src), (len(groups), src))[0]
            mesh = self._lod_mesh(self.mesh(o.mesh), lod)
            prog = None if use_def else self._source_program(src)
            jobs.append((o, src, gid, mesh, prog, None if use_def else self._vao(prog, mesh)))
        shading = [(gid, src, self._source_program(src, True)) for gid, src in groups.values()] if use_def else []
        self.timings["prepare_ms"] = (time.perf_counter() - tp) * 1e3
        t0 = time.perf_counter()
        values = self._frame_values(scene, (W, H))
        slot = self._frame_target((W, H))
        fbo, col = slot[0], slot[1]
        reused = False
        if use_def:
            gtex, reused = self._gbuffer(scene, jobs, (W, H), values)
        fbo.use()
        fbo.viewport = (0, 0, W, H)
        fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        self.ctx.disable(self.ctx.BLEND)
        if use_def:
            self.ctx.disable(self.ctx.DEPTH_TEST)
            for gid, src, prog in shading:
                unit = src.bind(prog, 0, self._set)
                for name, tex in zip(("gbuf_v", "gbuf_l", "gbuf_uv"), gtex):
                    tex.use(location=unit)
                    prog[name].value = unit
                    unit += 1
                prog["group_id"].value = float(gid)
                self._fullscreen_vao(prog).render(self.ctx.TRIANGLES, vertices=3)
        else:
            self.ctx.enable(self.ctx.DEPTH_TEST)
            for o, src, gid, mesh, prog, vao in jobs:
                self._apply(prog, values)
                src.bind(prog, 0, self._set)
                self._object_uniforms(prog, o)
                vao.render(self.ctx.TRIANGLES)
            self.ctx.disable(self.ctx.DEPTH_TEST)
        if sync:
            self.ctx.finish()
        ms = (time.perf_counter() - t0) * 1e3
        self.timings["draw_ms"] = ms
        self.timings["deferred"] = use_def
        self.timings["gbuffer_reused"] = reused
        self.timings["triangles"] = sum(j[3].n_faces for j in jobs)
        kinds = sorted({src.kind for _, src in groups.values()})
        frame = Frame(self, col, (W, H), "+".join(kinds), ms, use_def)
        slot[3] = weakref.ref(frame)
        frame._slot = slot
        return frame

    def _geometry_key(self, scene: Scene, jobs) -> tuple:
        """What the G-buffer depends on: camera, light, objects (mesh, placement, shading group, a
        displacing source)."""
        c, L = scene.camera, scene.light
        objs = tuple((id(mesh), tuple(map(float, o.position)), tuple(map(float, o.rotation_deg)), float(o.scale),
                      gid, id(src) if src.displacement else None) for o, src, gid, mesh, _, _ in jobs)
        return (float(c.theta), float(c.phi), float(c.distance), tuple(map(float, c.target)), float(c.fov_deg),
                bool(c.ortho), c.ortho_height, float(L.theta), float(L.phi), float(L.distance),
                float(L.intensity), bool(L.directional), objs)

    def _gbuffer(self, scene: Scene, jobs, size, values):
        """The G-buffer textures (view+factor, light+lod, uv+group+coverage) of the scene at ``size``;
        the previous pass's when the geometry is the same (panes of one size drawn in a row)."""
        t = self._target(size, "gbuffer")
        key = self._geometry_key(scene, jobs)
        if self._gbuf_keys.get(size) == key:
            return t[1:4], True
        self._gbuf_keys.pop(size, None)
        W, H = size
        fbo = t[0]
        fbo.use()
        fbo.viewport = (0, 0, W, H)
        fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        self.ctx.enable(self.ctx.DEPTH_TEST)
        self.ctx.disable(self.ctx.BLEND)
        for o, src, gid, mesh, _, _ in jobs:
            vdef = (("DISPLACE", 1),) if src.displacement else ()
            prog = self._program(["common.glsl", "gbuffer.frag"], (), vdef)
            self._apply(prog, values)
            if vdef:
                src.bind(prog, 0, self._set)
            self._object_uniforms(prog, o)
            prog["group_id"].value = float(gid)
            self._vao(prog, mesh).render(self.ctx.TRIANGLES)
        self.ctx.disable(self.ctx.DEPTH_TEST)
        self._gbuf_keys[size] = key
        return t[1:4], False

    def read_linear(self, scene: Scene, source=None, size=(640, 480)):
        """(image (H, W, 3) float32 linear, mask (H, W)) of ``scene`` with ``source``."""
        return self.draw(scene, source, size).read()

    # ------------------------------------------------------------------ presentation
    def _present_program(self, mode: int):
        if self._present is None:
            cm = colormap(256)
            tex = self.ctx.texture((256, 1), 3, np.ascontiguousarray(cm).tobytes())
            tex.filter = (self._mgl().LINEAR, self._mgl().LINEAR)
            tex.repeat_x = False
            blit = self.ctx.program(vertex_shader=_shader("blit.vert"), fragment_shader=_shader("blit.frag"))
            quad = self.ctx.buffer(np.array([0, 0, 1, 0, 0, 1, 1, 1], np.float32).tobytes())
            self._present = {"cmap": tex, "quad": quad,
                             "blit": (blit, self.ctx.vertex_array(blit, [(quad, "2f", "in_p")]))}
        if mode not in self._present:
            fs = GLSL_VERSION + f"#define MODE {int(mode)}\n" + _shader("present.frag")
            prog = self.ctx.program(vertex_shader=_shader("present.vert"), fragment_shader=fs)
            self._present[mode] = (prog, self.ctx.vertex_array(prog, []))
        return self._present[mode]

    def _composite(self, mode, a: Frame, b: Frame | None, fbo, viewport, exposure, background, split=0.5,
                   gain=4.0, colorbar=True):
        """Display ``a`` (and ``b``) at the frame's resolution; upsample into ``viewport`` when it is larger."""
        prog, vao = self._present_program(mode)
        t0 = time.perf_counter()
        W, H = a.size
        ret = fbo is None
        if fbo is None:
            viewport = (0, 0, W, H)
        elif viewport is None:
            viewport = (0, 0) + tuple(fbo.size)
        viewport = tuple(int(x) for x in viewport)
        direct = not ret and tuple(viewport[2:]) == (W, H)
        if direct:
            target, vp = fbo, viewport
        else:
            t = self._target((W, H), "display")
            target, vp = t[0], (0, 0, W, H)
        target.use()
        target.viewport = vp
        self.ctx.disable(self.ctx.DEPTH_TEST)
        self.ctx.disable(self.ctx.BLEND)
        a.texture.use(location=0)
        (b or a).texture.use(location=1)
        self._present["cmap"].use(location=2)
        s = self._set
        s(prog, "tex_a", 0); s(prog, "tex_b", 1); s(prog, "cmap", 2)
        s(prog, "split", float(split)); s(prog, "gain", float(gain))
        s(prog, "scale", float(2.0 ** float(exposure)))
        s(prog, "bg", tuple(float(x) for x in _encode(background)))
        s(prog, "vp", tuple(float(x) for x in vp))
        s(prog, "colorbar", int(bool(colorbar)))
        vao.render(self.ctx.TRIANGLES, vertices=3)
        out = None
        if ret:
            img = np.frombuffer(t[1].read(), np.uint8).reshape(H, W, 4)[::-1, :, :3]
            out = np.ascontiguousarray(img)
        elif not direct:   # adaptive resolution: an upsampling pass (a textured quad) into the caller's viewport
            bp, bvao = self._present["blit"]
            fbo.use()
            fbo.viewport = viewport
            f = self._mgl().NEAREST if self.upsample == "nearest" else self._mgl().LINEAR
            t[1].filter = (f, f)
            t[1].use(location=0)
            s(bp, "tex", 0)
            bvao.render(self.ctx.TRIANGLE_STRIP)
        self.timings["present_ms"] = (time.perf_counter() - t0) * 1e3
        return out

    def present(self, frame: Frame, fbo=None, viewport=None, *, exposure: float = 0.0,
                background=(0.08, 0.08, 0.09)):
        """Show ``frame`` (exposure in stops, sRGB) on ``fbo`` (a moderngl Framebuffer, e.g.
        ``ctx.detect_framebuffer(widget.defaultFramebufferObject())``) in ``viewport`` (x, y, w, h; default
        the whole framebuffer); frames smaller than the viewport are upsampled (adaptive resolution).
        Without ``fbo``: returns the 8-bit sRGB picture (H, W, 3)."""
        return self._composite(0, frame, None, fbo, viewport, exposure, background)

    def present_split(self, a: Frame, b: Frame, split: float = 0.5, fbo=None, viewport=None, *,
                      exposure: float = 0.0, background=(0.08, 0.08, 0.09)):
        """``a`` left of x = ``split`` (0…1 of the width), ``b`` right of it, a white line between."""
        return self._composite(1, a, b, fbo, viewport, exposure, background, split=split)

    def present_difference(self, a: Frame, b: Frame, gain: float = 4.0, fbo=None, viewport=None, *,
                           exposure: float = 0.0, background=(0.08, 0.08, 0.09), colorbar: bool = True):
        """max over RGB of |enc(a) − enc(b)| × ``gain`` (display-encoded values) through :func:`colormap`,
        where both frames cover the pixel; a colour bar (0 at the bottom, 1/gain at the top) at the right."""
        if a.size != b.size:
            raise InputError("difference", f"two frames of one size {a.size}", f"{b.size}")
        return self._composite(2, a, b, fbo, viewport, exposure, background, gain=gain, colorbar=colorbar)

    def render(self, scene: Scene, source=None, size=(640, 480), fbo=None, viewport=None, *, scale: float = 1.0,
               exposure: float | None = None):
        """``draw`` then ``present``: returns the 8-bit sRGB picture (H, W, 3) without ``fbo``, else None."""
        f = self.draw(scene, source, size, scale=scale)
        img = self.present(f, fbo, viewport, exposure=scene.exposure if exposure is None else exposure,
                           background=scene.background)
        self.timings["total_ms"] = self.timings["draw_ms"] + self.timings["present_ms"]
        return img

    # ------------------------------------------------------------------ the CPU reference
    def reference(self, scene: Scene, source=None, size=(64, 64), fd: FragmentData | None = None):
        """The CPU reference render: each object's source evaluated per pixel (numpy, core functions) at the
        fragment directions, uv and levels of detail of the GL fragment-data pass. Returns
        (image (H, W, 3) float64 linear, mask (H, W), fragment data)."""
        from .cpu import reference_image
        if fd is None:
            fd = self.fragment_data(scene, size, source)
        return reference_image(self, scene, source, fd) + (fd,)
