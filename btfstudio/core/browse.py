"""Browsing a BTF dataset: direction labels, one image, and the ABRDF image of a pixel (thesis fig. 2.4).

The ABRDF representation (thesis sec. 2.3, eq. 2.9, fig. 2.4) treats the BTF as one image per planar
position (r1, r2): "the view, illumination position represent horizontal, vertical index in ABRDF
image respectively". :func:`abrdf_image` returns exactly that picture for one pixel: an (L, V, 3) array
whose row is the light index and whose column is the view index, in the dataset's sampling order (for
bonn81: rings of increasing θ, azimuths increasing from φ = 0 within each ring).
"""
from __future__ import annotations

import numpy as np

from .errors import InputError

__all__ = ["direction_label", "direction_labels", "abrdf_image", "ring_boundaries", "read_image_safe",
           "completeness", "index_ranges"]


def direction_label(index: int, theta_deg: float, phi_deg: float) -> str:
    """``'12: θ 30° φ 60°'``: index and angles (rounded to 0.1°) of one sample direction."""
    def fmt(a):
        a = float(a)
        return f"{a:.0f}" if abs(a - round(a)) < 0.05 else f"{a:.1f}"
    return f"{index}: θ {fmt(theta_deg)}° φ {fmt(phi_deg)}°"


def direction_labels(sampling) -> list[str]:
    """:func:`direction_label` of every direction of a :class:`~btfstudio.core.geometry.Sampling`."""
    return [direction_label(i, t, p) for i, (t, p) in enumerate(zip(sampling.theta_deg, sampling.phi_deg))]


def ring_boundaries(sampling, tol_deg: float = 1e-6) -> list[int]:
    """Indices where θ changes in the sampling order (start of each ring after the first).

    Used to draw ring separators over an ABRDF image.
    """
    t = np.asarray(sampling.theta_deg, np.float64)
    return [int(i) for i in np.nonzero(np.abs(np.diff(t)) > tol_deg)[0] + 1]


def abrdf_image(ds, y: int, x: int, *, cell: int = 1, allow_missing: bool = True) -> np.ndarray:
    """The ABRDF of pixel (y, x) as the view × light image of thesis fig. 2.4.

    Parameters
    ----------
    ds : btfstudio.core.store.BTFDataset
        An open dataset.
    y, x : int
        Pixel row and column in the dataset's images.
    cell : int
        Each (view, light) sample becomes a ``cell`` × ``cell`` block (nearest-neighbour enlargement
        for display and reports); 1 keeps one pixel per sample.
    allow_missing : bool
        Images not yet written give NaN (True) or raise :class:`~btfstudio.core.errors.DatasetError`.

    Returns
    -------
    numpy.ndarray
        float32 linear RGB of shape (L * cell, V * cell, 3): row = light index, column = view index.
    """
    if int(cell) < 1:
        raise InputError("cell", "a positive block size in pixels", repr(cell))
    a = ds.read_abrdf(int(y), int(x), allow_missing=allow_missing)   # (V, L, 3)
    img = np.ascontiguousarray(np.transpose(a, (1, 0, 2)))           # (L, V, 3)
    if cell > 1:
        img = np.repeat(np.repeat(img, int(cell), axis=0), int(cell), axis=1)
    return img


def read_image_safe(ds, view: int, light: int) -> np.ndarray:
    """``ds.read_image(view, light)`` with unwritten images as NaN (for browsing partial datasets)."""
    return ds.read_image(int(view), int(light), allow_missing=True)


def index_ranges(indices) -> str:
    """``[0, 1, 2, 5, 7, 8]`` as ``"0-2, 5, 7-8"``."""
    idx = sorted(int(i) for i in indices)
    parts, start, prev = [], None, None
    for i in idx + [None]:
        if start is None:
            start = prev = i
            continue
        if i is not None and i == prev + 1:
            prev = i
            continue
        parts.append(f"{start}" if start == prev else f"{start}-{prev}")
        start = prev = i
    return ", ".join(parts)


def completeness(ds) -> dict:
    """How complete a dataset is: ``written``, ``total``, ``missing`` image counts, ``complete``, and the
    views and lights with missing images (``views_missing``/``lights_missing``: index lists; ``text``: one
    line for a banner, '' when complete)."""
    m = np.asarray(ds.written, bool)
    total, written = int(m.size), int(m.sum())
    vm = [int(v) for v in np.flatnonzero(~m.all(axis=1))]
    lm = [int(l) for l in np.flatnonzero(~m.all(axis=0))]
    text = ""
    if written < total:
        empty_views = [int(v) for v in np.flatnonzero(~m.any(axis=1))]
        text = (f"Partial dataset: {written} of {total} images written, {total - written} missing "
                f"({len(vm)} of {m.shape[0]} views incomplete: {index_ranges(vm)}"
                + (f"; no image at all in views {index_ranges(empty_views)}" if empty_views else "")
                + "). Missing images are shown magenta; steps that need them refuse or skip them.")
    return {"written": written, "total": total, "missing": total - written, "complete": written == total,
            "views_missing": vm, "lights_missing": lm, "text": text}
