"""Simulated BTF datasets of the virtual materials, with their ground truth, and contact sheets."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import DatasetError, InputError
from ..geometry import Sampling, sampling as named_sampling
from ..store import BTFDataset, create_dataset, is_dataset, open_dataset, provenance_step
from .material import Material
from .presets import make_material
from .render import _shade_view, prepare_view, render_image

__all__ = ["ground_truth", "simulate_dataset", "open_simulation", "render_view", "material_from_dataset", "contact_sheet", "tone_map",
           "write_sheet_png",
           "DEFAULT_SHEET_PAIRS"]

_RENDER_KEYS = ("shadows", "masking", "subsurface", "interreflection", "step_px", "shadow_softness_px")


def ground_truth(material: Material) -> dict:
    """The material's true maps: ``height`` (H, W) in sample widths, ``normals`` (H, W, 3),
    ``albedo`` (H, W, 3) and every reflectance parameter map of :data:`PARAM_NAMES` (H, W)."""
    gt = {"height": material.height.astype(np.float32), "normals": material.normals.astype(np.float32),
          "albedo": material.albedo.astype(np.float32)}
    for k, v in material.params.items():
        gt[k] = np.asarray(v, np.float32)
    return gt


def material_from_dataset(dataset) -> Material:
    """Rebuild the :class:`Material` of a simulated dataset from its ``ground_truth`` product.

    ``dataset`` is a :class:`~btfstudio.core.store.BTFDataset` or a path. Rendering the result
    reproduces the dataset's images (the maps are stored exactly, the normals are re-derived
    from the height in the same way).
    """
    ds = dataset if isinstance(dataset, BTFDataset) else open_dataset(dataset)
    gt = ds.load_derived("ground_truth")
    a = gt.attrs
    missing = [k for k in ("height", "albedo", "specular", "roughness_x", "roughness_y", "tangent_deg",
                           "metallic") if k not in gt.array_names]
    if missing:
        raise DatasetError(gt.path, "ground-truth maps of a simulated material", f"no {', '.join(missing)}")
    return Material.from_maps(gt["height"], gt["albedo"], specular=gt["specular"], roughness=gt["roughness_x"],
                              roughness_y=gt["roughness_y"], tangent_deg=gt["tangent_deg"],
                              metallic=gt["metallic"], preset=a.get("preset", "custom"),
                              seed=int(a.get("seed", 0)), translucent=bool(a.get("translucent", False)),
                              subsurface_radius=tuple(a.get("subsurface_radius", (0.0, 0.0, 0.0))),
                              translucency=float(a.get("translucency", 0.0)),
                              interreflection=float(a.get("interreflection", 1.0)),
                              description=a.get("description", ""))


def _as_sampling(s, what: str) -> Sampling:
    if isinstance(s, Sampling):
        return s
    if isinstance(s, str):
        return named_sampling(s)
    a = np.asarray(s, np.float64)
    if a.ndim != 2 or a.shape[1] != 2:
        raise InputError(f"{what} directions", "a Sampling, a sampling name or an (N, 2) array of (θ, φ)°",
                         f"shape {a.shape}")
    return Sampling.from_angles(what, a)


def simulate_dataset(preset, size: int, views, lights, out, seed: int = 0, progress=None, *,
                     dtype: str = "float32", overwrite: bool = False, **render_options) -> BTFDataset:
    """Render a complete BTF dataset of a virtual material, streaming image by image.

    Parameters
    ----------
    preset : a preset name (see :data:`PRESETS`) or a :class:`Material` (then ``size``/``seed``
        are taken from it).
    size : pixels per sample width.
    views, lights : :class:`~btfstudio.core.geometry.Sampling` (or a sampling name, or (N, 2)
        arrays of (θ, φ) in degrees).
    out : dataset folder to create.
    seed : material seed.
    progress : optional :class:`~btfstudio.core.progress.Progress` (cancellable).
    dtype : 'float32' or 'float16' storage.
    overwrite : replace an existing dataset at ``out`` instead of resuming it.
    **render_options : passed to the renderer (``shadows``, ``masking``, ``subsurface``,
        ``interreflection``, ``step_px``, ``shadow_softness_px``).

    Returns
    -------
    The dataset, reopened read-only. Its ``ground_truth`` derived product (marked as ground truth)
    holds :func:`ground_truth`.

    Notes
    -----
    Resumable: if ``out`` already holds an unfinished dataset of the same material, sampling and
    options, only the missing images are rendered (the dataset's write mask says which).
    """
    ds, mat, vs, ls = open_simulation(preset, size, views, lights, out, seed, dtype=dtype, overwrite=overwrite,
                                      **render_options)
    try:
        mask = ds.written
        total = mask.size
        done = int(mask.sum())
        view_opts, shade_opts = _render_opts(render_options)
        if progress is not None:
            progress.update(done, total, f"{mat.preset}: {done}/{total} images")
        for v in range(len(vs)):
            if mask[v].all():
                continue
            vc = prepare_view(mat, vs.theta_deg[v], vs.phi_deg[v], **view_opts)
            for l in range(len(ls)):
                if mask[v, l]:
                    continue
                img = _shade_view(mat, vc, ls.theta_deg[l], ls.phi_deg[l], **shade_opts)
                ds.write_image(v, l, img)
                done += 1
                if progress is not None:
                    progress.update(done, total, f"{mat.preset}: view {v + 1}/{len(vs)}")
    finally:
        ds.close()
    return open_dataset(out, "r")


def _render_opts(render_options):
    view_opts = {k: render_options[k] for k in ("masking", "step_px") if k in render_options}
    shade_opts = dict(shadows=render_options.get("shadows", True),
                      subsurface=render_options.get("subsurface"),
                      interreflection=render_options.get("interreflection"),
                      step_px=render_options.get("step_px", 0.5),
                      shadow_softness_px=render_options.get("shadow_softness_px", 0.35))
    return view_opts, shade_opts


def render_view(material: Material, views, lights, view: int, **render_options) -> np.ndarray:
    """All lights of one view of a simulation, float32 (L, H, W, 3): the unit of work of a batch task.

    The same images, bit for bit, as :func:`simulate_dataset` writes for that view (the view's
    ray-march cache is prepared once and shared by its lights).
    """
    vs, ls = _as_sampling(views, "view"), _as_sampling(lights, "light")
    view_opts, shade_opts = _render_opts(render_options)
    vc = prepare_view(material, vs.theta_deg[view], vs.phi_deg[view], **view_opts)
    out = np.empty((len(ls), material.size, material.size, 3), np.float32)
    for l in range(len(ls)):
        out[l] = _shade_view(material, vc, ls.theta_deg[l], ls.phi_deg[l], **shade_opts)
    return out


def open_simulation(preset, size: int, views, lights, out, seed: int = 0, *, dtype: str = "float32",
                    overwrite: bool = False, **render_options):
    """Create the dataset of a simulation with its ground truth, or reopen an unfinished one made with the
    same parameters (else :class:`DatasetError`). Returns ``(ds opened 'a', material, views, lights)``."""
    bad = sorted(set(render_options) - set(_RENDER_KEYS))
    if bad:
        raise InputError("simulate_dataset", f"render options among {', '.join(_RENDER_KEYS)}", ", ".join(bad))
    mat = preset if isinstance(preset, Material) else make_material(preset, size, seed)
    vs, ls = _as_sampling(views, "view"), _as_sampling(lights, "light")
    out = Path(out)
    import hashlib
    digest = hashlib.sha1()
    for a in (mat.height, mat.albedo, *(mat.params[k] for k in sorted(mat.params))):
        digest.update(np.ascontiguousarray(a).tobytes())
    params = {"preset": mat.preset, "size": int(mat.size), "seed": int(mat.seed),
              "material_sha1": digest.hexdigest()[:16],
              "views": vs.name, "lights": ls.name, "dtype": dtype,
              "render": {k: render_options[k] for k in sorted(render_options)}}
    ds = None
    if is_dataset(out) and not overwrite:
        ds = open_dataset(out, "a")
        sim = ds.attrs.get("simulation")
        same = (sim == params and np.allclose(ds.views.angles_deg, vs.angles_deg)
                and np.allclose(ds.lights.angles_deg, ls.angles_deg))
        if not same:
            ds.close()
            raise DatasetError(out, "an empty folder or an unfinished simulation with the same parameters "
                               "(use overwrite=True / --overwrite to replace it)",
                               f"a dataset made with {sim}")
    if ds is None:
        ds = create_dataset(out, vs, ls, mat.size, mat.size, dtype=dtype, material=mat.preset,
                            attrs={"simulation": params, "description": mat.description,
                                   "sample_width": 1.0, "height_units": "sample widths"},
                            provenance=provenance_step("simulate", params), overwrite=overwrite)
    try:
        if not ds.has_derived("ground_truth"):
            ds.save_derived("ground_truth", ground_truth(mat),
                            attrs={"preset": mat.preset, "seed": mat.seed, "size": mat.size,
                                   "units": {"height": "sample widths", "tangent_deg": "degrees"},
                                   "translucent": mat.translucent, "description": mat.description,
                                   "subsurface_radius": list(mat.subsurface_radius),
                                   "translucency": mat.translucency, "interreflection": mat.interreflection,
                                   "brdf": "Lambertian + anisotropic GGX (height-correlated Smith); "
                                           "see btfstudio.core.materials.brdf"},
                            provenance=provenance_step("simulate.ground_truth", params), ground_truth=True)
    except BaseException:
        ds.close()
        raise
    return ds, mat, vs, ls


#: (θv, φv, θl, φl) pairs of the contact sheets: head-on; oblique and grazing light; a mirror pair;
#: off-specular oblique; a grazing view (parallax, masking); forward and back scattering at grazing
DEFAULT_SHEET_PAIRS = ((0, 0, 0, 0), (0, 0, 45, 135), (0, 0, 75, 0), (45, 270, 45, 90),
                       (60, 0, 45, 90), (75, 90, 45, 0), (60, 180, 60, 0), (75, 0, 60, 0))


def tone_map(image, exposure: float = 1.0, knee: float = 0.7) -> np.ndarray:
    """Display tone curve for linear radiance: identity below ``knee``, soft roll-off to 1 above.

    Highlights of glossy presets (foil, lacquer) exceed 1 by far under a collimated light; the
    roll-off keeps their shape visible instead of clipping. Returns float32 in [0, 1].
    """
    x = np.asarray(image, np.float64) * float(exposure)
    k = float(knee)
    y = np.where(x < k, x, k + (1 - k) * (1 - np.exp(-(x - k) / (1 - k))))
    return np.clip(y, 0, 1).astype(np.float32)


def contact_sheet(material: Material, pairs=DEFAULT_SHEET_PAIRS, *, columns: int = 4, gap: int = 2,
                  exposure: float = 1.0, knee: float = 0.7, labels: bool = True, **render_options) -> np.ndarray:
    """A grid of rendered (view, light) pairs as uint8 sRGB (H, W, 3).

    Parameters
    ----------
    pairs : sequence of (θv, φv, θl, φl) in degrees.
    columns : tiles per row; gap : pixels between tiles.
    exposure : linear scale before the sRGB encoding; knee : start of the highlight roll-off
        (:func:`tone_map`; 1 disables it).
    labels : print "view θ/φ" and "light θ/φ" (degrees), one per line, under each tile, as large as the
        tile's width allows (two short lines stay readable under 64-pixel tiles, where one long line did not).
    """
    from ..colour import to_srgb8
    H, W = material.shape
    line = int(np.clip(round(W * 0.16), 12, 18))   # text line height for the font scale below
    lab = 2 * line + 4 if labels else 0
    rows = int(np.ceil(len(pairs) / columns))
    sheet = np.full((rows * (H + lab) + (rows + 1) * gap, columns * W + (columns + 1) * gap, 3), 24, np.uint8)
    # one font scale for the sheet, fitting its longest caption line into a tile
    # (FONT_HERSHEY_SIMPLEX: about 19 px per character and 22 px of height at scale 1)
    longest = max([len(f"light {tl:g}/{pl:g}") for _, _, tl, pl in pairs]
                  + [len(f"view {tv:g}/{pv:g}") for tv, pv, _, _ in pairs] + [1])
    scale = min(0.5, 0.95 * W / (longest * 19.0), (line - 3) / 22.0) if labels else 0.0
    for k, (tv, pv, tl, pl) in enumerate(pairs):
        img = render_image(material, tl, pl, tv, pv, **render_options)
        tile = to_srgb8(tone_map(img, exposure, knee) if knee < 1 else img * exposure)
        r, c = divmod(k, columns)
        y0, x0 = gap + r * (H + lab + gap), gap + c * (W + gap)
        sheet[y0:y0 + H, x0:x0 + W] = tile
        if labels:
            import cv2
            texts = (f"view {tv:g}/{pv:g}", f"light {tl:g}/{pl:g}")
            for i, txt in enumerate(texts):
                cv2.putText(sheet, txt, (x0 + 1, y0 + H + (i + 1) * line), cv2.FONT_HERSHEY_SIMPLEX, scale,
                            (235, 235, 235), 1, cv2.LINE_AA)
    return sheet


def write_sheet_png(path, sheet: np.ndarray) -> Path:
    """Write a uint8 RGB sheet as a maximally compressed PNG, atomically."""
    import cv2

    from .. import atomic
    ok, buf = cv2.imencode(".png", cv2.cvtColor(np.ascontiguousarray(sheet), cv2.COLOR_RGB2BGR),
                           [cv2.IMWRITE_PNG_COMPRESSION, 9])
    if not ok:
        raise InputError(path, "an image OpenCV can encode as PNG", f"shape {sheet.shape}")
    atomic.write_bytes(path, buf.tobytes(), durable=False)
    return Path(path)
