"""Ground truth from files: normals (and heights) measured elsewhere, attached to a dataset.

``btfstudio truth attach DATASET --normals FILE [--depth FILE] [--mask FILE]`` stores a new version of
the dataset's ``ground_truth`` product (the one the virtual materials carry and ``btfstudio rangemap``
compares with): array ``normals`` (H, W, 3) float32, unit vectors in the sample frame (x right, y up,
z towards the viewer; zero vectors where the truth is unknown, e.g. DiLiGenT's background) and, with
``--depth``, ``height`` (H, W) float32 in pixel units along +z (``depth_scale`` converts: −1 for a
camera-distance depth map, the pixel pitch for metric heights).

Readers (:mod:`btfstudio.core.formats.photometric`): ``.npy``; ``.mat`` (``Normal_gt`` as DiLiGenT, or the
only 3-D array; v7.3 files through h5py); DiLiGenT's ``normal.txt`` (one row per pixel, row-major);
8/16-bit images (code c → n = 2c − 1) and float images. Arrays of the previous version that are not
replaced are kept (attaching normals to a simulated dataset keeps its albedo), unless ``replace``.
"""
from __future__ import annotations

from pathlib import Path

from .errors import InputError
from .store import BTFDataset, open_dataset, provenance_step

__all__ = ["attach_truth"]


def attach_truth(dataset, *, normals=None, depth=None, mask=None, depth_scale: float = 1.0,
                 replace: bool = False) -> dict:
    """Attach ground-truth files to ``dataset`` (a path or an open dataset); returns what was stored.

    Returns
    -------
    dict
        ``dataset``, ``ground_truth`` (``{"version", "path", "arrays"}``) when normals or depth were
        given, ``mask`` (``{"version", "path", "pixels"}``) when a mask was given.
    """
    from .formats.photometric import read_depth, read_normals
    if normals is None and depth is None and mask is None:
        raise InputError("truth attach", "--normals, --depth or --mask", "none of them")
    own = not isinstance(dataset, BTFDataset)
    ds = open_dataset(dataset, "a") if own else dataset
    try:
        shape = (ds.height, ds.width)
        arrays = {}
        files = {}
        if normals is not None:
            arrays["normals"] = read_normals(normals, shape)
            files["normals"] = str(Path(normals).resolve())
        if depth is not None:
            arrays["height"] = read_depth(depth, shape, depth_scale)
            files["depth"] = str(Path(depth).resolve())
        out = {"dataset": str(ds.path)}
        if mask is not None:
            from .masks import attach_mask
            d = attach_mask(ds, mask)
            out["mask"] = {"version": d.version, "path": str(d.path), "pixels": int(d.attrs.get("pixels", 0))}
        if arrays:
            merged = {}
            attrs = {}
            if ds.has_derived("ground_truth") and not replace:
                prev = ds.load_derived("ground_truth")
                merged = {k: prev.array(k) for k in prev.array_names}
                attrs = dict(prev.attrs)
            merged.update(arrays)
            attrs.update({"files": {**attrs.get("files", {}), **files}, "depth_scale": float(depth_scale),
                          "frame": "x right, y up, z towards the viewer", "height_units": "pixels"})
            d = ds.save_derived("ground_truth", merged, attrs,
                                [provenance_step("truth.attach", {"depth_scale": float(depth_scale),
                                                                  "replace": bool(replace)}, list(files.values()))],
                                ground_truth=True)
            out["ground_truth"] = {"version": d.version, "path": str(d.path), "arrays": sorted(merged)}
        return out
    finally:
        if own:
            ds.close()
