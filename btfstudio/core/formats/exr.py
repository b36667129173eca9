"""OpenEXR reading and writing for the formats (linear RGB, half or full float).

The OpenCV wheel used here is built without OpenEXR (``cv2.getBuildInformation()`` says
``OpenEXR: NO``, so ``OPENCV_IO_ENABLE_OPENEXR`` cannot help); we use the Academy Software
Foundation's own Python bindings (package ``openexr``, module ``OpenEXR``), which ship wheels with
the library inside and need no system packages.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import atomic
from ..errors import FormatError


def _module():
    try:
        import OpenEXR  # noqa: N813
    except ImportError as exc:  # pragma: no cover - dependency declared in pyproject
        raise FormatError("OpenEXR", "the 'openexr' Python package (pip install openexr)", "it missing") from exc
    return OpenEXR


def read_exr(path) -> np.ndarray:
    """Read an EXR file as float32 linear RGB (H, W, 3). Y-only files are repeated to RGB, alpha dropped."""
    OpenEXR = _module()
    path = Path(path)
    try:
        with OpenEXR.File(str(path)) as f:
            chans = f.channels()
            if "RGB" in chans:
                a = np.asarray(chans["RGB"].pixels)
            elif "RGBA" in chans:
                a = np.asarray(chans["RGBA"].pixels)[..., :3]
            elif all(k in chans for k in ("R", "G", "B")):
                a = np.stack([np.asarray(chans[k].pixels) for k in ("R", "G", "B")], axis=-1)
            elif "Y" in chans:
                y = np.asarray(chans["Y"].pixels)
                a = np.repeat(y[..., None], 3, axis=2)
            else:
                raise FormatError(path, "an EXR image with R, G, B (or Y) channels", f"channels {sorted(chans)}")
    except FormatError:
        raise
    except Exception as exc:  # the bindings raise RuntimeError/ValueError/... on corrupt files
        raise FormatError(path, "a readable OpenEXR image", f"{type(exc).__name__}: {exc}") from exc
    if a.ndim != 3 or a.shape[2] != 3:
        raise FormatError(path, "an RGB image", f"pixel array of shape {a.shape}")
    return np.ascontiguousarray(a, dtype=np.float32)


def write_exr(path, image, *, half: bool = True, compression: str = "zip") -> Path:
    """Write linear RGB (H, W, 3) as EXR, atomically; ``half`` stores 16-bit floats (else 32-bit)."""
    OpenEXR = _module()
    a = np.ascontiguousarray(np.asarray(image)[..., :3], dtype=np.float16 if half else np.float32)
    comp = {"zip": OpenEXR.ZIP_COMPRESSION, "none": OpenEXR.NO_COMPRESSION,
            "piz": OpenEXR.PIZ_COMPRESSION}.get(compression)
    if comp is None:
        raise FormatError(path, "EXR compression 'zip', 'piz' or 'none'", repr(compression))
    header = {"compression": comp, "type": OpenEXR.scanlineimage}
    path = Path(path)
    with atomic.atomic_path(path, durable=False) as tmp:
        tmp_exr = tmp.with_suffix(".exr")
        try:
            with OpenEXR.File(header, {"RGB": a}) as f:
                f.write(str(tmp_exr))
            tmp_exr.replace(tmp)
        finally:
            if tmp_exr.exists():
                tmp_exr.unlink()
    return path
