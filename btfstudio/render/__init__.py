"""OpenGL rendering (moderngl) without Qt: headless on EGL or on the context of a Qt widget.

GLSL lives in ``btfstudio/shaders``. The scene viewport (issue 15, thesis 4.1–4.3, 7.5, 8.2.5):

Scene (:mod:`.scene`, :mod:`.mesh`)
    ``Scene(objects, materials, camera, light, background, exposure)``; ``SceneObject(mesh, material,
    position, rotation_deg, scale)``; ``Material(source, path, options)`` with ``source`` one of
    original | lm | plm | plmc | mrf | plain; ``Camera(theta, phi, distance, target, fov_deg, ortho,
    ortho_height)`` (turntable, degrees, mm; ``camera.orbit(dθ, dφ, zoom)``); ``Light(theta, phi, distance,
    intensity, directional)``. ``Scene.save(path)`` / ``Scene.load(path)`` (JSON, ``btfstudio-scene``),
    ``Scene.single(mesh, material, camera, light)``. Meshes: ``mesh.SHAPES`` (plane, sphere, cylinder,
    torus, armrest), ``mesh.load_mesh(file, unit_mm=1)`` (OBJ/PLY/glTF via trimesh), ``mesh.make_mesh(spec)``;
    UVs in mm of the sample, per-vertex tangent frames.

Renderer (:mod:`.renderer`) — one per GL context::

    r = Renderer(ctx)                     # ctx: moderngl.create_context() in the widget; None: standalone EGL
    frame = r.draw(scene, "plm", (w, h), scale=1.0)      # offscreen linear RGBA32F Frame; frame.ms
                                                         # scale < 1: deferred (G-buffer shared by panes)
    frame.release()                                      # (or drop it) its texture serves the next draws
    r.present(frame, fbo, viewport, exposure=0.0)        # to the caller's framebuffer (upsampled if scaled)
    r.present_split(frame_a, frame_b, split=0.5, fbo=fbo, viewport=vp)
    r.present_difference(frame_a, frame_b, gain=4.0, fbo=fbo, viewport=vp)   # |enc a − enc b| × gain
    img8 = r.render(scene, "original", (w, h))           # draw + present; no fbo: returns uint8 (h, w, 3)
    lin, mask = frame.read()                             # linear float32 (h, w, 3), coverage
    r.timings                                            # {'draw_ms', 'present_ms', 'total_ms'} of the last calls

``source`` is the name of a scene material (or a ``Material``/``Source``) worn by every object; None lets
each object wear its own. In a ``QOpenGLWidget``: in ``initializeGL`` make ``ctx = moderngl.create_context()``
and ``r = Renderer(ctx)``; in ``paintGL`` wrap ``fbo = ctx.detect_framebuffer(self.defaultFramebufferObject())``
and call ``r.present(r.draw(...), fbo, viewport)`` (viewport in device pixels). ``AdaptiveResolution``
picks ``scale`` while the camera or light moves (``ar.scale(moving)``, then ``ar.update(frame.ms, scale)``).
``colormap()`` is the difference colour map (for a colour bar: 0 at the bottom, 1/gain at the top).

Fragment data and the CPU reference: ``r.fragment_data(scene, size)`` (per-pixel θv, φv, θl, φl, uv mm,
level of detail, light factor, position, primitive), ``r.reference(scene, source, size)`` (numpy evaluation
of the source at those fragments; the tests hold GL to it).

Errors: a missing or too old GL context, bad mesh files, models of another dataset's size raise
:class:`~btfstudio.core.errors.InputError` naming the context, file or model.
"""
from __future__ import annotations

__all__ = ["Renderer", "Frame", "FragmentData", "AdaptiveResolution", "standalone_context", "colormap",
           "Scene", "SceneObject", "Material", "Camera", "Light", "open_source"]

_LAZY = {"Renderer": "renderer", "Frame": "renderer", "FragmentData": "renderer", "AdaptiveResolution": "renderer",
         "standalone_context": "renderer", "colormap": "renderer", "Scene": "scene", "SceneObject": "scene",
         "Material": "scene", "Camera": "scene", "Light": "scene", "open_source": "sources"}


def __getattr__(name):
    if name in _LAZY:
        import importlib
        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(name)
