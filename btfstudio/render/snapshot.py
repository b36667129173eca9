"""PNG snapshots of the viewport that carry their scene: the settings travel in the PNG's text chunks.

``btfstudio-scene`` holds the scene JSON (camera, light, meshes, materials), ``btfstudio-render`` the
render's own facts (source, size, frame time, fetches). :func:`read_png_scene` gives the scene back, so
a snapshot can be opened as a scene file.
"""
from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

from ..core import atomic
from ..core.errors import InputError

__all__ = ["write_png_with_scene", "read_png_scene", "read_png_metadata"]


def write_png_with_scene(path, image8, scene_dict: dict, render_info: dict | None = None) -> Path:
    """Write uint8 RGB (H, W, 3) as PNG with the scene (and render facts) in text chunks, atomically."""
    from PIL import Image, PngImagePlugin
    a = np.asarray(image8)
    if a.dtype != np.uint8 or a.ndim != 3 or a.shape[2] != 3:
        raise InputError(path, "an 8-bit RGB picture (H, W, 3)", f"{a.dtype} {a.shape}")
    info = PngImagePlugin.PngInfo()
    info.add_itxt("btfstudio-scene", json.dumps(scene_dict, default=str))
    if render_info:
        info.add_itxt("btfstudio-render", json.dumps(render_info, default=str))
    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(a)).save(buf, format="PNG", pnginfo=info)
    atomic.write_bytes(path, buf.getvalue(), durable=False)
    return Path(path)


def read_png_metadata(path) -> dict:
    """The BTF Studio text chunks of a PNG, parsed ({} when there are none)."""
    from PIL import Image
    try:
        with Image.open(path) as im:
            text = dict(getattr(im, "text", {}) or {})
    except (OSError, ValueError) as exc:
        raise InputError(path, "a PNG file", f"unreadable ({exc})") from exc
    out = {}
    for k in ("btfstudio-scene", "btfstudio-render"):
        if k in text:
            try:
                out[k] = json.loads(text[k])
            except ValueError as exc:
                raise InputError(path, f"JSON in the PNG's {k!r} text", f"{exc}") from exc
    return out


def read_png_scene(path):
    """The :class:`~btfstudio.render.scene.Scene` stored in a snapshot PNG."""
    from .scene import Scene
    meta = read_png_metadata(path)
    if "btfstudio-scene" not in meta:
        raise InputError(path, "a BTF Studio snapshot (a PNG with a 'btfstudio-scene' text chunk)", "none")
    return Scene.from_dict(meta["btfstudio-scene"], Path(path).parent, str(path))
