"""Pictures of range maps, normal maps and their errors, for the report, the Range maps panel and the CLI.

The plain pictures (:func:`normal_rgb`, :func:`height_gray`, :func:`hillshade`, :func:`error_rgb`,
:func:`relief_3d`) are uint8 or float arrays made from arrays; :func:`result_pictures` is the set the
Range maps panel shows for one result, and :func:`range_map_with_pictures`, :func:`sfs_with_pictures` and
:func:`compare_methods_with_pictures` are the panel's background jobs: the stored workflow step of
:mod:`btfstudio.core.rangemap` plus its pictures.
"""
from __future__ import annotations

import numpy as np

from . import integrate as _int

__all__ = ["normal_rgb", "height_gray", "hillshade", "error_rgb", "relief_3d", "result_pictures",
           "stored_pictures", "range_map_with_pictures", "sfs_with_pictures", "compare_methods_with_pictures"]


def normal_rgb(normals) -> np.ndarray:
    """uint8 (H, W, 3) picture of a normal map: RGB = (n + 1) / 2 (flat = lavender)."""
    n = np.nan_to_num(np.asarray(normals, np.float64), nan=0.0)
    return np.round(np.clip(n * 0.5 + 0.5, 0, 1) * 255).astype(np.uint8)


def height_gray(height) -> np.ndarray:
    """uint8 (H, W, 3) grey picture of a height map, normalised to its range (NaN black)."""
    h = np.asarray(height, np.float64)
    fin = np.isfinite(h)
    out = np.zeros(h.shape)
    if fin.any():
        lo, hi = float(h[fin].min()), float(h[fin].max())
        out[fin] = (h[fin] - lo) / max(hi - lo, 1e-300)
    return np.repeat(np.round(out * 255).astype(np.uint8)[..., None], 3, axis=2)


def hillshade(height, *, spacing: float = 1.0, light_deg=(45.0, 135.0), exaggeration: float = 1.0) -> np.ndarray:
    """uint8 (H, W, 3) shaded relief of a height map lit from ``light_deg`` (θ, φ), for display."""
    from ..geometry import sph_to_vec_deg
    h = np.nan_to_num(np.asarray(height, np.float64), nan=0.0)
    p, q = _int.heights_to_gradients(h * exaggeration, spacing=spacing)
    n = _int.gradients_to_normals(p, q)
    s = np.clip(n @ sph_to_vec_deg(*light_deg), 0, 1)
    img = 0.15 + 0.85 * s
    return np.repeat(np.round(img * 255).astype(np.uint8)[..., None], 3, axis=2)


def error_rgb(err, vmax: float | None = None) -> np.ndarray:
    """uint8 (H, W, 3) false-colour picture of a non-negative error map (black → red → yellow → white)."""
    e = np.nan_to_num(np.asarray(err, np.float64), nan=0.0)
    vmax = float(np.percentile(e, 99)) if vmax is None else float(vmax)
    t = np.clip(e / max(vmax, 1e-300), 0, 1)
    rgb = np.stack([np.clip(3 * t, 0, 1), np.clip(3 * t - 1, 0, 1), np.clip(3 * t - 2, 0, 1)], -1)
    return np.round(rgb * 255).astype(np.uint8)


def relief_3d(height, *, spacing: float = 1.0, view_theta: float = 55.0, view_phi: float = 270.0,
              exaggeration: float = 3.0, size: int | None = None) -> np.ndarray:
    """float32 (N, N, 3) oblique 3-D rendering of a height map (the virtual-material renderer).

    The height is turned into a grey Lambertian sample and rendered at the view (θ, φ) with masking
    and cast shadows under a light at (40°, 300°): a perspective-free "3-D surface" without OpenGL.
    """
    from ..materials import Material, render_image
    h = np.nan_to_num(np.asarray(height, np.float64), nan=0.0)
    n = min(h.shape) if size is None else int(size)
    h = h[:n, :n]
    # heights in sample widths (the renderer's pixel pitch is 1/N)
    hw = (h - h.mean()) / (spacing * n) * exaggeration
    mat = Material.from_maps(hw, albedo=0.75)
    return render_image(mat, 40.0, 300.0, view_theta, view_phi, shadows=True, masking=True)


def result_pictures(normals, albedo, height, spacing: float, truth=None, exaggeration: float = 3.0) -> dict:
    """The pictures of one range-map result: ``normals``, ``albedo``, ``height`` (grey), ``relief3d`` (an
    oblique rendering), ``hillshade`` and, with a ground truth holding normals, ``error`` (angular error,
    0–10°). All uint8 (H, W, 3)."""
    from ..display import to_display
    from .photometric import angular_error_deg
    alb = albedo if albedo.shape[-1] == 3 else np.repeat(albedo, 3, axis=-1)
    pics = {"normals": normal_rgb(normals), "albedo": to_display(alb),
            "height": height_gray(height),
            "relief3d": to_display(relief_3d(height, spacing=spacing, exaggeration=exaggeration)),
            "hillshade": hillshade(height, spacing=spacing, exaggeration=exaggeration)}
    if truth is not None and "normals" in truth:
        pics["error"] = error_rgb(angular_error_deg(normals, truth["normals"]), vmax=10.0)
    return pics


def _with_pictures(path, res, relief_exaggeration, progress) -> dict:
    from ..store import open_dataset
    from .workflow import height_spacing, load_ground_truth
    with open_dataset(path) as ds:
        truth = load_ground_truth(ds)
        spacing, units = height_spacing(ds)
    if progress is not None:
        progress.update(0.85, 1.0, "3-D rendering")
    pics = result_pictures(res.normals, res.albedo, res.height, spacing, truth, relief_exaggeration)
    return {"result": res, "truth": truth, "spacing": spacing, "units": units, "pictures": pics}


def range_map_with_pictures(path, options=None, relief_exaggeration: float = 3.0, progress=None, **overrides) -> dict:
    """The range map of a view (:func:`~btfstudio.core.rangemap.range_map_from_dataset` with ``options`` and
    ``overrides``, stored in the dataset) and its pictures: ``{"result", "truth", "spacing", "units",
    "pictures"}``."""
    from .workflow import range_map_from_dataset
    res = range_map_from_dataset(path, options=options, progress=progress.sub(0.0, 0.8) if progress else None,
                                 **overrides)
    return _with_pictures(path, res, relief_exaggeration, progress)


def sfs_with_pictures(path, view: int, light: int, lam: float = 0.5, relief_exaggeration: float = 3.0,
                      progress=None) -> dict:
    """Shape from shading of one image (:func:`~btfstudio.core.rangemap.sfs_from_dataset`, stored) and its
    pictures, as :func:`range_map_with_pictures`."""
    from .workflow import sfs_from_dataset
    res = sfs_from_dataset(path, view=int(view), light=int(light), lam=lam,
                           progress=progress.sub(0.0, 0.8) if progress else None)
    return _with_pictures(path, res, relief_exaggeration, progress)


def compare_methods_with_pictures(normals, spacing: float, truth=None, fc_kernel: str | None = None,
                                  progress=None) -> dict:
    """Every integration method on one normal map (:func:`~btfstudio.core.rangemap.compare_methods`), each
    with the grey picture of its range map under ``"picture"``."""
    from .workflow import compare_methods
    from .options import RangeMapOptions
    th = truth.get("height") if truth else None
    cm = compare_methods(normals, spacing=spacing, true_height=th, fc_kernel=fc_kernel or RangeMapOptions.fc_kernel)
    for k, v in cm.items():
        v["picture"] = height_gray(v["height"])
        if progress is not None:
            progress.update(list(cm).index(k) + 1, len(cm), k)
    return cm


def stored_pictures(ds, exaggeration: float = 3.0) -> dict | None:
    """The pictures of the dataset's latest stored range map with its normal map and albedo, or None when
    one of the three products is missing: ``{"pictures", "normals", "truth", "spacing", "units", "range_map"}``
    (the last the Derived of the range map)."""
    from .workflow import height_spacing, load_ground_truth
    try:
        h = ds.load_derived("range_map")
        n = ds.load_derived("normal_map")
        a = ds.load_derived("albedo")
    except Exception:  # a product without the others: nothing to show yet
        return None
    spacing, units = height_spacing(ds)
    truth = load_ground_truth(ds)
    return {"pictures": result_pictures(n["normals"], a["albedo"], h["height"], spacing, truth, exaggeration),
            "normals": n["normals"], "truth": truth, "spacing": spacing, "units": units, "range_map": h}
