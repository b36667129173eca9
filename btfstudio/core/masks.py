"""Pixel masks of a dataset: which pixels belong to the object (photometric-stereo sets, cut-outs).

A dataset's mask is the derived product ``mask`` (array ``mask``, bool (H, W)), stored by the
photometric-stereo importer or by :func:`attach_mask` (``btfstudio truth attach DATASET --mask FILE``).
Range maps, segmentation and model fits take ``mask`` as:

* ``"dataset"`` (the default): the dataset's mask when it has one, else every pixel;
* ``"none"`` (or None): every pixel;
* a file (an image, non-zero = inside, or a ``.npy`` array) or a bool array of the image size.

Outside the mask nothing is solved or integrated, and errors against ground truth are computed
inside it only.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import DatasetError, InputError

__all__ = ["dataset_mask", "resolve_mask", "attach_mask", "MASK_HELP"]

MASK_HELP = ("pixels to use: 'dataset' (default: the dataset's stored mask, if any), 'none' (every pixel) or a "
             "mask file (image, non-zero inside, or .npy)")


def dataset_mask(ds) -> np.ndarray | None:
    """The latest version of the dataset's ``mask`` product, or None."""
    if not ds.has_derived("mask"):
        return None
    m = np.asarray(ds.load_derived("mask").array("mask"), bool)
    if m.shape != (ds.height, ds.width):
        raise DatasetError(ds.path, f"a stored mask of {ds.height}x{ds.width} pixels", f"shape {m.shape}")
    return m


def resolve_mask(ds, mask="dataset") -> tuple[np.ndarray | None, str]:
    """``(bool (H, W) or None, where it came from)`` for a ``mask`` argument (see the module docstring)."""
    if mask is None or (isinstance(mask, str) and mask == "none"):
        return None, "none"
    if isinstance(mask, str) and mask == "dataset":
        m = dataset_mask(ds)
        return (m, f"{ds.path}/derived/mask (v{ds.derived_versions('mask')[-1]})") if m is not None else (None, "none")
    if isinstance(mask, np.ndarray):
        m = np.asarray(mask, bool)
        if m.shape != (ds.height, ds.width):
            raise InputError("mask", f"a boolean array of {ds.height}x{ds.width}", f"shape {m.shape}")
        if not m.any():
            raise InputError("mask", "at least one pixel inside", "an empty mask")
        return m, "array"
    p = Path(mask)
    if not p.exists():
        raise InputError(p, "a mask file (image or .npy), 'dataset' or 'none'", "no such file")
    from .formats.photometric import read_mask
    return read_mask(p, (ds.height, ds.width)), str(p)


def attach_mask(ds, path) -> object:
    """Store the mask file ``path`` as a new version of the dataset's ``mask`` product; returns it."""
    from .formats.photometric import read_mask
    from .store import provenance_step
    m = read_mask(path, (ds.height, ds.width))
    return ds.save_derived("mask", {"mask": m}, {"source": str(Path(path).resolve()), "pixels": int(m.sum())},
                           [provenance_step("truth.attach.mask", {}, [str(path)])])
