"""The range-map step of a dataset (``btfstudio rangemap``, the demo stage, the Range maps panel):
photometric stereo on one view's reflectance field, then integration, compared with ground truth where
there is one, stored as the derived products ``normal_map``, ``albedo`` and ``range_map`` (see the package
docstring, :mod:`btfstudio.core.rangemap`); shape from shading of one image; every integrator on one
normal map."""
from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from . import integrate as _int
from ..errors import DatasetError, InputError, NumericalWarning
from .photometric import PSResult, angular_error_deg, photometric_stereo
from ..store import BTFDataset, open_dataset, provenance_step
from ..options import resolve
from .options import RangeMapOptions

_D = RangeMapOptions()
_OPTION_NAMES = frozenset(RangeMapOptions.__dataclass_fields__)

#: A range map whose heights span less than this many pixel spacings is *flat*: it carries no relief
#: (shape from shading under a head-on light gives exactly zero) and must not be used as a model's
#: macrostructure without the user's say-so.
FLAT_PTP_PX = 0.01
#: Shape from shading under a light closer than this to the normal (θ in degrees) sees no slope
#: direction: its result is flat (or nearly), whatever the surface.
SFS_MIN_THETA_DEG = 10.0

__all__ = ["RangeMapResult", "estimate_range_map", "sfs_from_dataset", "compare_with_truth", "select_lights",
           "range_map_from_dataset", "compare_methods", "load_ground_truth", "height_spacing",
           "relief_stats", "range_map_inputs", "sfs_light_problem", "FLAT_PTP_PX", "SFS_MIN_THETA_DEG"]


def relief_stats(height, spacing: float = 1.0) -> dict:
    """How much relief a range map holds: ``height_std_px`` and ``height_ptp_px`` (standard deviation and
    peak-to-peak of the finite heights, in pixel spacings) and ``flat`` (peak-to-peak below
    :data:`FLAT_PTP_PX`)."""
    h = np.asarray(height, np.float64)
    h = h[np.isfinite(h)] / (float(spacing) or 1.0)
    if h.size == 0:
        return {"height_std_px": 0.0, "height_ptp_px": 0.0, "flat": True}
    ptp = float(h.max() - h.min())
    return {"height_std_px": float(h.std()), "height_ptp_px": ptp, "flat": bool(ptp < FLAT_PTP_PX)}


def sfs_light_problem(theta_l_deg: float) -> str:
    """Why shape from shading under a light at polar angle ``theta_l_deg`` would give a flat range map
    ('' when it would not)."""
    if float(theta_l_deg) < SFS_MIN_THETA_DEG:
        return (f"light at θ = {float(theta_l_deg):g}° (head-on): shading does not tell the slope direction, "
                f"so shape from shading gives a flat range map; use a light at θ ≥ {SFS_MIN_THETA_DEG:g}°")
    return ""


def range_map_inputs(derived) -> dict:
    """What a stored range map was made from and whether it is usable, for pickers and provenance:
    ``version``, ``method``, ``view_index``, ``lights`` (indices, when recorded), ``n_lights``, ``robust`` and
    :func:`relief_stats` (from its attributes, or computed from the array for versions stored before them)."""
    a = derived.attrs
    out = {"version": int(derived.version), "method": a.get("method"), "view_index": a.get("view_index"),
           "n_lights": a.get("n_lights"), "robust": a.get("robust")}
    prov = derived.provenance[-1].get("params", {}) if derived.provenance else {}
    if "lights" in prov:
        out["lights"] = list(prov["lights"])
    elif "light" in prov:
        out["lights"] = [prov["light"]]
    if "flat" in a and "height_ptp_px" in a:
        out.update({k: a[k] for k in ("height_std_px", "height_ptp_px", "flat")})
    else:
        out.update(relief_stats(derived["height"], float(a.get("spacing", 1.0)) or 1.0))
    return out


@dataclass
class RangeMapResult:
    """Normals, albedo and height of one view, with what was used and (if known) the errors."""

    normals: np.ndarray
    albedo: np.ndarray
    height: np.ndarray
    valid: np.ndarray
    method: str
    robust: bool
    lights_deg: np.ndarray
    view_deg: tuple = (0.0, 0.0)
    view_index: int | None = None
    light_indices: list = field(default_factory=list)
    units: str = "pixels"
    spacing: float = 1.0
    ps: PSResult | None = None
    errors: dict = field(default_factory=dict)
    saved: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    saved_paths: dict = field(default_factory=dict)
    mask: np.ndarray | None = None
    mask_source: str = "none"

    def summary(self) -> dict:
        inside = self.valid if self.mask is None else self.valid[self.mask]
        out = {"method": self.method, "robust": self.robust, "view_deg": list(self.view_deg),
               "view_index": self.view_index, "n_lights": int(len(self.lights_deg)),
               "units": self.units, "valid_fraction": float(np.mean(inside)) if inside.size else 0.0,
               "height_range": [float(np.nanmin(self.height)), float(np.nanmax(self.height))],
               "mask": self.mask_source, "mask_pixels": None if self.mask is None else int(self.mask.sum()),
               "errors": self.errors, "saved": self.saved, "paths": self.saved_paths, "warnings": self.warnings}
        if "normal_error_deg" in self.errors:
            out["normal_error_deg"] = self.errors["normal_error_deg"]
        if "height_rmse" in self.errors:
            out["height_rmse"] = self.errors["height_rmse"]
        return out


def estimate_range_map(images, lights, *, method: str = _D.method, robust: bool = _D.robust, mask=None,
                       spacing: float = 1.0, fc_kernel: str = _D.fc_kernel, progress=None,
                       **ps_options) -> RangeMapResult:
    """Photometric stereo then integration, on arrays.

    Parameters
    ----------
    images : array (N, H, W, C)
        One view under ``N`` lights.
    lights : (N, 2) angles in degrees, (N, 3) vectors or a Sampling
    method : {"dct", "fc", "local"}, default "dct"
        Integration method (see :mod:`btfstudio.core.rangemap.integrate`).
    robust : bool, default False
        Robust photometric stereo (shadow and highlight rejection).
    mask : bool (H, W), optional
        Pixels to solve and integrate.
    spacing : float, default 1.0
        Pixel pitch in height units.
    fc_kernel : {"spectral", "central"}, default "spectral"
        Derivative model of the ``fc`` method (see :func:`~btfstudio.core.rangemap.integrate.fc_project`).
    progress : Progress, optional
    **ps_options
        Passed to :func:`~btfstudio.core.rangemap.photometric.photometric_stereo`.
    """
    if method not in _int.METHODS:
        raise InputError("integration method", f"one of {_int.METHODS}", repr(method))
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always", NumericalWarning)
        ps = photometric_stereo(images, lights, robust=robust, mask=mask,
                                progress=progress.sub(0.0, 0.9) if progress is not None else None, **ps_options)
        height = _int.integrate(ps.normals, method=method, mask=mask, spacing=spacing, fc_kernel=fc_kernel)
    msgs = []
    for w in rec:
        msgs.append(str(w.message))
        warnings.warn(w.message, w.category, stacklevel=2)
    if progress is not None:
        progress.update(1.0, 1.0, "integrated")
    la = np.asarray(lights.angles_deg if hasattr(lights, "angles_deg") else lights, dtype=np.float64)
    if la.ndim == 2 and la.shape[1] == 3:                 # vectors: store (θ, φ) in degrees
        from ..geometry import vec_to_sph_deg
        la = np.stack(vec_to_sph_deg(la), axis=1)
    return RangeMapResult(ps.normals, ps.albedo, height.astype(np.float32), ps.valid, method, bool(robust),
                          la, ps=ps, spacing=float(spacing), warnings=msgs)


def compare_with_truth(normals, height, truth: dict, *, valid=None, albedo=None, mask=None) -> dict:
    """Errors against ground truth inside ``mask`` (see the module docstring for how each is computed)."""
    out = {}
    inside = np.ones(np.shape(normals)[:2], bool) if mask is None else np.asarray(mask, bool)
    if "normals" in truth:
        tn = np.asarray(truth["normals"], np.float64)
        known = inside & np.isfinite(tn).all(axis=-1) & (np.linalg.norm(np.nan_to_num(tn), axis=-1) > 1e-6)
        e = angular_error_deg(normals, tn)[known]
        if e.size:
            out["normal_error_deg"] = {"mean": float(np.nanmean(e)), "median": float(np.nanmedian(e)),
                                       "pixels": int(e.size)}
            out["mean_angular_error_deg"] = out["normal_error_deg"]["mean"]
            out["median_angular_error_deg"] = out["normal_error_deg"]["median"]
            if valid is not None:
                ev = angular_error_deg(normals, tn)[known & np.asarray(valid, bool)]
                if ev.size:
                    out["mean_angular_error_valid_deg"] = float(np.nanmean(ev))
    if "height" in truth and height is not None:
        t = np.asarray(truth["height"], np.float64)
        m = inside & np.isfinite(t) & np.isfinite(np.asarray(height, np.float64))
        if m.any():
            out["height_rmse"] = _int.height_rmse(height, t, m)
            sd = float(np.std(t[m]))
            out["height_rmse_relative"] = out["height_rmse"] / sd if sd > 0 else float("nan")
    if "albedo" in truth and albedo is not None:
        a = np.asarray(albedo, np.float64)
        t = np.asarray(truth["albedo"], np.float64)
        if a.shape == t.shape:
            out["albedo_mae"] = float(np.mean(np.abs(a - t)[inside]))
    return out


def load_ground_truth(ds: BTFDataset) -> dict | None:
    """The arrays ``height``/``normals``/``albedo`` of the dataset's ground truth, or None."""
    if not ds.has_derived("ground_truth"):
        return None
    d = ds.load_derived("ground_truth")
    return {k: d.array(k) for k in ("height", "normals", "albedo") if k in d.array_names}


def height_spacing(ds: BTFDataset) -> tuple[float, str]:
    """Pixel pitch and height units of a dataset: sample widths when it says its sample width."""
    sw = ds.attrs.get("sample_width")
    if sw:
        return float(sw) / ds.width, str(ds.attrs.get("height_units", "sample widths"))
    return 1.0, "pixels"


def select_lights(ds: BTFDataset, view: int, lights=None, *, max_theta: float | None = None) -> list[int]:
    """Light indices for a view: ``lights`` (indices), else all written ones up to ``max_theta``."""
    written = ds.written[view]
    if lights is not None:
        idx = [int(i) for i in lights]
        for i in idx:
            if not 0 <= i < ds.n_lights:
                raise DatasetError(ds.path, f"light indices in [0, {ds.n_lights})", str(i))
            if not written[i]:
                raise DatasetError(ds.path, f"image [view {view}, light {i}] to be written", "it missing")
    else:
        idx = [i for i in range(ds.n_lights) if written[i]]
    if max_theta is not None:
        idx = [i for i in idx if ds.lights.theta_deg[i] <= max_theta + 1e-9]
    if len(idx) < 3:
        raise DatasetError(ds.path, f"at least 3 written images of view {view} for photometric stereo",
                           f"{len(idx)}")
    return idx


def range_map_from_dataset(dataset, *, options: RangeMapOptions | None = None, save: bool = True,
                           progress=None, **overrides) -> RangeMapResult:
    """Range map of one view of a dataset, stored as derived products (see the module docstring).

    Parameters
    ----------
    dataset : BTFDataset or path
        Opened for appending when ``save`` (a path is opened and closed here).
    options : RangeMapOptions, optional
        The step's settings (default ``RangeMapOptions()``): ``view`` ((θ, φ) in degrees, the nearest
        sampled direction, or an index), ``method`` ("dct", "fc", "local"), ``robust``, ``lights`` (light
        indices; default every written image of the view), ``max_theta`` (leave out lights beyond this polar
        angle), ``fc_kernel``, the photometric-stereo ``saturation`` and ``iterations``, and ``mask``: the
        pixels solved, integrated and compared, 'dataset' (the dataset's stored mask, if any), 'none', a file
        or bool (H, W) (see :func:`btfstudio.core.masks.resolve_mask`).
    save : bool, default True
        Store ``normal_map``, ``albedo`` and ``range_map`` (new versions) with provenance; their folders
        are in ``RangeMapResult.saved_paths``.
    progress : Progress, optional
    **overrides
        Single options by name, over ``options``; any other keyword goes to
        :func:`~btfstudio.core.rangemap.photometric.photometric_stereo`.
    """
    o = resolve(RangeMapOptions, options, **{k: v for k, v in overrides.items() if k in _OPTION_NAMES})
    ps_options = {k: v for k, v in overrides.items() if k not in _OPTION_NAMES}
    ps_options.setdefault("saturation", o.saturation)
    ps_options.setdefault("iterations", o.iterations)
    view, method, robust, lights, max_theta, fc_kernel = o.view, o.method, o.robust, o.lights, o.max_theta, o.fc_kernel
    mask = o.mask
    own = not isinstance(dataset, BTFDataset)
    ds = open_dataset(dataset, "a" if save else "r") if own else dataset
    try:
        if isinstance(view, (int, np.integer)):
            v = int(view)
            ds._check_index(v)
        else:
            v = int(ds.views.nearest(float(view[0]), float(view[1])))
        vdeg = (float(ds.views.theta_deg[v]), float(ds.views.phi_deg[v]))
        idx = select_lights(ds, v, lights, max_theta=max_theta)
        from ..masks import resolve_mask
        mask, mask_source = resolve_mask(ds, mask)
        rf = ds.read_reflectance_field(v, allow_missing=True)[idx]
        spacing, units = height_spacing(ds)
        ps_options.setdefault("view", vdeg)               # enables the specular fallback of robust PS
        res = estimate_range_map(rf, ds.lights.angles_deg[idx], method=method, robust=robust, mask=mask,
                                 spacing=spacing, fc_kernel=fc_kernel, progress=progress,
                                 source=f"{ds.path} view {v}", **ps_options)
        res.view_deg, res.view_index, res.light_indices, res.units = vdeg, v, idx, units
        res.mask = mask
        res.mask_source = mask_source
        truth = load_ground_truth(ds)
        if truth is not None:
            res.errors = compare_with_truth(res.normals, res.height, truth, valid=res.valid, albedo=res.albedo,
                                            mask=mask)
            res.errors["pixels"] = ("all (cast shadows and masking included)" if mask is None else
                                    f"inside the mask ({int(mask.sum())} pixels; cast shadows included)")
        if save:
            params = {"view_deg": list(vdeg), "view_index": v, "lights": idx, "method": method,
                      "robust": bool(robust), "max_theta": max_theta, "spacing": spacing,
                      "fc_kernel": fc_kernel, "mask": mask_source,
                      "photometric_stereo": res.ps.params if res.ps else {}}
            step = provenance_step("rangemap", params, inputs=[f"{ds.path}#view{v}"])
            attrs = {"view_deg": list(vdeg), "view_index": v, "method": method, "robust": bool(robust),
                     "n_lights": len(idx), "errors": res.errors, "mask": mask_source,
                     "mask_pixels": None if mask is None else int(mask.sum())}
            d1 = ds.save_derived("normal_map", {"normals": res.normals, "valid": res.valid}, attrs,
                                 [step])
            d2 = ds.save_derived("albedo", {"albedo": res.albedo}, attrs, [step])
            relief = relief_stats(res.height, spacing)
            if relief["flat"]:
                res.warnings.append(f"{ds.path}: flat range map (heights span {relief['height_ptp_px']:.3g} px)")
            d3 = ds.save_derived("range_map", {"height": res.height},
                                 dict(attrs, units=units, spacing=spacing, **relief), [step])
            res.saved = {"normal_map": d1.version, "albedo": d2.version, "range_map": d3.version}
            res.saved_paths = {"normal_map": str(d1.path), "albedo": str(d2.path), "range_map": str(d3.path)}
        return res
    finally:
        if own:
            ds.close()


def sfs_from_dataset(dataset, *, view=_D.view, light=(45.0, 0.0), lam: float = _D.lam, max_iter: int = _D.sfs_max_iter,
                     albedo: float | None = None, init: str | None = None, save: bool = True,
                     progress=None) -> RangeMapResult:
    """Range map of one image by shape from shading (thesis Alg. 2), stored as ``range_map``.

    Parameters
    ----------
    dataset : BTFDataset or path
    view : (θ, φ) in degrees or int
    light : (θ, φ) in degrees (the nearest written light is used) or int
    lam, max_iter, albedo, init
        See :func:`btfstudio.core.rangemap.sfs.shape_from_shading`.
    save : bool, default True
        Store a new ``range_map`` version (method ``sfs``) with provenance.
    """
    from .sfs import shape_from_shading
    own = not isinstance(dataset, BTFDataset)
    ds = open_dataset(dataset, "a" if save else "r") if own else dataset
    try:
        v = int(view) if isinstance(view, (int, np.integer)) else int(ds.views.nearest(float(view[0]),
                                                                                       float(view[1])))
        ds._check_index(v)
        l = int(light) if isinstance(light, (int, np.integer)) else int(ds.lights.nearest(float(light[0]),
                                                                                         float(light[1])))
        img = ds.read_image(v, l)
        ldeg = (float(ds.lights.theta_deg[l]), float(ds.lights.phi_deg[l]))
        vdeg = (float(ds.views.theta_deg[v]), float(ds.views.phi_deg[v]))
        spacing, units = height_spacing(ds)
        with warnings.catch_warnings(record=True) as rec:
            warnings.simplefilter("always", NumericalWarning)
            r = shape_from_shading(img, ldeg, lam=lam, max_iter=max_iter, albedo=albedo, spacing=spacing,
                                   init=init, progress=progress)
        msgs = [str(w.message) for w in rec]
        problem = sfs_light_problem(ldeg[0])
        if problem:
            msgs.append(f"{ds.path} view {v}, light {l}: {problem}")
        res = RangeMapResult(r.normals.astype(np.float32), np.full(img.shape, r.albedo, np.float32),
                             r.height.astype(np.float32), np.ones(img.shape[:2], bool), "sfs", False,
                             np.array([ldeg]), view_deg=vdeg, view_index=v, light_indices=[l], units=units,
                             spacing=spacing, warnings=msgs)
        truth = load_ground_truth(ds)
        if truth is not None:
            res.errors = compare_with_truth(res.normals, res.height, truth)
            res.errors["pixels"] = "all"
        res.errors["sfs_iterations"] = r.iterations
        res.errors["sfs_converged"] = r.converged
        if save:
            params = {"view_deg": list(vdeg), "view_index": v, "light": l, "light_deg": list(ldeg),
                      "method": "sfs", "sfs": r.params, "spacing": spacing}
            step = provenance_step("rangemap.sfs", params, inputs=[f"{ds.path}#view{v}/light{l}"])
            relief = relief_stats(res.height, spacing)
            if relief["flat"]:
                res.warnings.append(f"{ds.path}: flat range map (heights span {relief['height_ptp_px']:.3g} px)")
            d = ds.save_derived("range_map", {"height": res.height},
                                {"view_deg": list(vdeg), "view_index": v, "method": "sfs", "robust": False,
                                 "n_lights": 1, "light_index": l, "light_deg": list(ldeg), "errors": res.errors,
                                 "units": units, "spacing": spacing, **relief},
                                [step])
            res.saved = {"range_map": d.version}
            res.saved_paths = {"range_map": str(d.path)}
        return res
    finally:
        if own:
            ds.close()


def compare_methods(normals, *, methods=_int.METHODS, mask=None, spacing: float = 1.0,
                    true_height=None, fc_kernel: str = _D.fc_kernel) -> dict:
    """Heights by every integration method from one normal map, with RMSE vs ``true_height``.

    Returns ``{method: {"height": array, "rmse": float or None, "seconds": float}}``.
    """
    import time
    out = {}
    for m in methods:
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", NumericalWarning)
            z = _int.integrate(normals, method=m, mask=mask, spacing=spacing, fc_kernel=fc_kernel)
        dt = time.perf_counter() - t0
        rmse = _int.height_rmse(z, true_height, mask) if true_height is not None else None
        out[m] = {"height": z, "rmse": rmse, "seconds": dt}
    return out

