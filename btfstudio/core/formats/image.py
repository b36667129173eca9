"""Single photographs (or a sparse set of them) as a dataset: ``btfstudio import image PHOTO --light θ,φ``.

The thesis models rough textures from a sparse set of images or from one image only (7.4.2): the MRF models
the texture, shape from shading gives the range map, and the range map relights it for other light
directions. This importer brings such photographs in: each photograph is one image of a dataset with one
view (head-on by default) and one light per photograph, the light direction given by the user (the
photograph does not say it). How code values become radiance is ``encoding`` (``--encoding``; 'auto':
8-bit PNG/JPEG are sRGB and linearised, 16-bit PNG/TIFF and EXR linear; :func:`btfstudio.core.imageio.read_image`),
reported per file.

As the other importers, the dataset is built in a hidden folder beside ``out`` and renamed at the end, so
a failed import leaves nothing behind.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import FormatError, InputError
from ..progress import report
from ..store import create_dataset, provenance_step
from ._common import check_finite, check_image_shape, parse_size, resize_image, staged_dataset

__all__ = ["import_image", "parse_direction"]


def parse_direction(text, what: str = "--light") -> tuple[float, float]:
    """'θ,φ' (degrees) or a pair to (θ, φ), θ in [0°, 90°)."""
    if isinstance(text, str):
        try:
            t, p = (float(x) for x in text.split(","))
        except ValueError:
            raise InputError(what, "two comma-separated angles θ,φ in degrees", repr(text)) from None
    else:
        try:
            t, p = (float(x) for x in text)
        except (TypeError, ValueError):
            raise InputError(what, "a direction (θ, φ) in degrees", repr(text)) from None
    if not (0.0 <= t < 90.0) or not np.isfinite(p):
        raise InputError(what, "a polar angle θ in [0°, 90°) and a finite azimuth φ", f"θ={t}, φ={p}")
    return t, p % 360.0


def import_image(src, out, *, light=(0.0, 0.0), view=(0.0, 0.0), size=None, resize: str = "area",
                 dtype: str = "float32", material: str | None = None, encoding: str = "auto",
                 overwrite: bool = False, progress=None) -> dict:
    """Import one photograph (or several, each with its light) into a new dataset of one view.

    Parameters
    ----------
    src : path or list of paths
        The photograph(s).
    out : path
        The dataset folder to create.
    light : (θ, φ), 'θ,φ', or a list of them (one per photograph)
        The light direction of each photograph, degrees in the sample frame.
    view : (θ, φ) or 'θ,φ'
        The view direction of the photographs (default head-on).
    size, resize, dtype, material, encoding, overwrite, progress
        As for the other importers (:func:`btfstudio.core.formats.utia.import_utia`).
    """
    srcs = [Path(s) for s in (src if isinstance(src, (list, tuple)) else [src])]
    if not srcs:
        raise InputError("import image", "at least one photograph", "none")
    lights_in = light if (isinstance(light, (list, tuple)) and light and not np.isscalar(light[0])) else [light]
    if len(lights_in) == 1 and len(srcs) > 1:
        raise InputError("--light", f"one light direction per photograph ({len(srcs)})", "1")
    if len(lights_in) != len(srcs):
        raise InputError("--light", f"one light direction per photograph ({len(srcs)})", f"{len(lights_in)}")
    lights = [parse_direction(l, "--light") for l in lights_in]
    if len({(round(t, 6), round(p, 6)) for t, p in lights}) != len(lights):
        raise InputError("--light", "a different light direction for every photograph", f"{lights}")
    vdeg = parse_direction(view, "--view")
    target = parse_size(size)
    from ..imageio import check_encoding, read_image
    check_encoding(encoding)
    imgs, encodings = [], []
    first_shape = None
    for f in srcs:
        if not f.is_file():
            raise FormatError(f, "a photograph (PNG, JPEG, TIFF or EXR)", "no such file")
        try:
            img, info = read_image(f, encoding)
        except FormatError:
            raise
        except InputError as exc:
            raise FormatError(f, "a readable photograph (PNG, JPEG, TIFF or EXR)", str(exc)) from exc
        encodings.append(info.get("encoding"))
        first_shape = check_image_shape(img, first_shape, f, "this photograph")
        check_finite(img, f, "the photograph")
        if float(img.min()) < 0:
            raise FormatError(f, "non-negative radiance", f"minimum {float(img.min()):.3g}")
        imgs.append(img)
    H0, W0 = first_shape
    H, W = resize_image(np.zeros((H0, W0, 3), np.float32), target, resize).shape[:2] if target else (H0, W0)
    prov = provenance_step("import", {"format": "image", "light_deg": [list(l) for l in lights],
                                      "view_deg": list(vdeg), "size": list(target) if target else None,
                                      "resize": resize, "dtype": dtype, "encoding": encoding},
                           [str(f.resolve()) for f in srcs])
    with staged_dataset(out, overwrite=overwrite) as stage:
        ds = stage.open(lambda p: create_dataset(
            p, np.array([vdeg]), np.array(lights), H, W, dtype=dtype, material=material or srcs[0].stem,
            provenance=prov, attrs={"source_format": "image", "source_files": [f.name for f in srcs],
                                    "source_size": [H0, W0], "source_encodings": encodings}))
        with ds:
            for i, img in enumerate(imgs):
                ds.write_image(0, i, resize_image(img, target, resize))
                report(progress, i + 1, len(imgs), srcs[i].name)
    return {"dataset": str(out), "format": "image", "views": 1, "lights": len(lights), "height": int(H),
            "width": int(W), "images": len(imgs), "light_deg": [list(l) for l in lights], "view_deg": list(vdeg),
            "source_encoding": encodings[0] if len(set(encodings)) == 1 else "mixed", "source_encodings": encodings}
