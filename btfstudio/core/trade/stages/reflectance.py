"""Trade stage ``reflectance``: LM, PLM and PLM-C settings beside the other codecs of the same data.

Codecs (``settings["codec"]``): the fitted models ``lm``, ``plm``, ``plmc`` (through
:func:`~btfstudio.core.models.reflectance.fitting.fit_model`, exactly what ``btfstudio fit KIND`` runs; the
other settings are its options) and the baselines of :mod:`btfstudio.core.models.reflectance.baselines`:
``pca`` (per-view PCA, ``k``), ``labpca`` (whole-BTF PCA per CIE L*a*b* channel, ``components``), ``vq``
(per-view vector quantisation, ``clusters``), ``tile`` (the tiled original, ``tile``).

Each point: ``mae`` (eq. 8.15 on 8-bit sRGB codes, the thesis's figure), ``delta_e`` (mean CIE76 ΔE*ab over
every pixel of every image, values clipped to [0, white] as the 8-bit codes are), ``bytes`` (what the codec
stores: the model's files as ``fit`` writes them, or the baseline's factors), ``compression`` (raw 8-bit
size over ``bytes``), wall and CPU time of the fit or encoding (including the reconstruction a baseline
needs to be measured, excluding the error evaluation).
"""
from __future__ import annotations

import json
import os
import shutil
import tempfile

import numpy as np

from ..sweep import PointOutput, Stage, register

FITTED = ("lm", "plm", "plmc")


def grid(quick: bool) -> list[dict]:
    if quick:
        return [
            {"codec": "lm", "start_mode": "peak+median", "max_iter": 40},
            {"codec": "lm", "start_mode": "peak", "max_iter": 15},
            {"codec": "plm", "refine": 0, "mapping": "histogram"},
            {"codec": "plm", "refine": 1, "refine_domain": "encoded-l1"},
            {"codec": "plm", "refine": 3, "refine_domain": "both"},
            {"codec": "plmc", "clusters": 64, "index_mode": "rgb", "refine": 0},
            {"codec": "plmc", "clusters": 256, "index_mode": "rgb", "refine": 1},
            {"codec": "pca", "k": 1}, {"codec": "pca", "k": 4},
            {"codec": "labpca", "components": [4, 1, 1]}, {"codec": "labpca", "components": [16, 4, 4]},
            {"codec": "vq", "clusters": 16}, {"codec": "vq", "clusters": 64},
            {"codec": "tile", "tile": 8},
        ]
    g = [{"codec": "lm", "start_mode": "peak+median", "max_iter": 40},
         {"codec": "lm", "start_mode": "peak+median", "max_iter": 20},
         {"codec": "lm", "start_mode": "peak", "max_iter": 20},
         {"codec": "lm", "start_mode": "peak", "max_iter": 10}]
    g += [{"codec": "plm", "refine": 0, "mapping": "histogram"},
          {"codec": "plm", "refine": 0, "mapping": "best"},
          {"codec": "plm", "refine": 1, "refine_domain": "linear"},
          {"codec": "plm", "refine": 1, "refine_domain": "encoded-l1"},
          {"codec": "plm", "refine": 1, "refine_domain": "both"},
          {"codec": "plm", "refine": 2, "refine_domain": "encoded-l1"},
          {"codec": "plm", "refine": 2, "refine_domain": "both"},
          {"codec": "plm", "refine": 3, "refine_domain": "both"},
          {"codec": "plm", "refine": 3, "refine_domain": "both", "degree": 3},
          {"codec": "plm", "refine": 1, "refine_domain": "both", "mapping": "histogram"},
          {"codec": "plm", "refine": 2, "refine_domain": "encoded-l1", "mapping": "histogram"},
          {"codec": "plm", "refine": 2, "refine_domain": "both", "refine_max_iter": 8}]
    g += [{"codec": "plmc", "clusters": k, "index_mode": "rgb", "refine": 3} for k in (64, 128, 256, 512, 1024)]
    g += [{"codec": "plmc", "clusters": 256, "index_mode": "rgb", "refine": 0},
          {"codec": "plmc", "clusters": 256, "index_mode": "rgb", "refine": 1, "refine_domain": "encoded-l1"},
          {"codec": "plmc", "clusters": 256, "index_mode": "rgb", "refine": 3, "features": "pca"},
          {"codec": "plmc", "clusters": 64, "index_mode": "channel", "refine": 3},
          {"codec": "plmc", "clusters": 256, "index_mode": "channel", "refine": 3}]
    g += [{"codec": "pca", "k": k} for k in (1, 2, 4, 8)]
    g += [{"codec": "labpca", "components": list(c)} for c in
          ((1, 1, 1), (2, 1, 1), (4, 1, 1), (8, 2, 2), (16, 4, 4), (32, 8, 8))]
    g += [{"codec": "vq", "clusters": k} for k in (8, 16, 32, 64, 256)]
    g += [{"codec": "tile", "tile": t} for t in (8, 12, 16)]
    return g


def label(s: dict) -> str:
    c = s["codec"]
    rest = ", ".join(f"{k}={'/'.join(map(str, v)) if isinstance(v, list) else v}" for k, v in s.items()
                     if k != "codec")
    return f"{c} {rest}".strip()


def group(s: dict) -> str:
    return s["codec"]


class Inputs:
    def __init__(self, ds, seed):
        self.ds = ds
        self.seed = seed
        self.fields = [ds.read_reflectance_field(v) for v in range(ds.n_views)]
        self.lights_deg = ds.lights.angles_deg
        V, L, H, W = ds.n_views, ds.n_lights, ds.height, ds.width
        from ...models.reflectance.evaluate import raw_bytes
        self.raw_bytes = raw_bytes(V, L, H, W)


def prepare(ds, quick, seed):
    return Inputs(ds, seed)


def stored_bytes(arrays: dict, attrs: dict) -> int:
    """The bytes a derived-product version holding ``arrays`` and ``attrs`` takes on disk (as
    :meth:`~btfstudio.core.store.BTFDataset.save_derived` writes it: one .npy per array and meta.json)."""
    from ...models.reflectance.evaluate import disk_bytes
    d = tempfile.mkdtemp(prefix="trade-bytes-")
    try:
        for k, a in arrays.items():
            with open(os.path.join(d, f"{k}.npy"), "wb") as fh:
                np.save(fh, np.asarray(a), allow_pickle=False)
        with open(os.path.join(d, "meta.json"), "w") as fh:
            json.dump({"attrs": attrs, "arrays": sorted(arrays)}, fh, indent=1, default=str)
        return disk_bytes(d)
    finally:
        shutil.rmtree(d, ignore_errors=True)


def errors(fields, models, white: float = 1.0) -> dict:
    """``mae`` (eq. 8.15 averaged over the views) and ``delta_e`` of model fields against the originals."""
    from ...colour import delta_e76, linear_rgb_to_lab
    from ...models.reflectance.evaluate import mae_images
    mae, de = [], []
    for f, m in zip(fields, models):
        mae.append(float(np.mean(mae_images(f, m, white))))
        a = linear_rgb_to_lab(np.clip(np.nan_to_num(f, nan=0.0) / white, 0.0, 1.0))
        b = linear_rgb_to_lab(np.clip(np.nan_to_num(m, nan=0.0) / white, 0.0, 1.0))
        de.append(float(np.mean(delta_e76(a, b))))
    return {"mae": float(np.mean(mae)), "delta_e": float(np.mean(de))}


def _encode(fields, lights_deg, s: dict, seed: int, ds=None):
    """Run codec ``s`` on ``fields``: returns (model fields, bytes, extra metrics, outputs, flags)."""
    from ...models.reflectance import baselines as B
    c = s["codec"]
    opts = {k: v for k, v in s.items() if k != "codec"}
    if c in FITTED:
        if ds is not None:       # the dataset: exactly what `btfstudio fit KIND DATASET` runs (unsaved)
            from ...models.reflectance.fitting import fit_model
            r = fit_model(ds, c, save=False, resume=False, seed=seed, **opts)
            shutil.rmtree(ds.path / "derived" / f".partial-model-{c}", ignore_errors=True)
            model = r["model"]
            out = [model.field(k) for k in range(model.n_views)]
            return out, stored_bytes(model.arrays, model.attrs), {"fit_mae": r["mae"]}, [r["mae_curve"]], []
        from ...models.reflectance.fitting import fit_view, settings_for
        from ...models.reflectance.lafortune import lafortune_eval
        from ...models.reflectance.plm import apply_mappings_field
        st = settings_for(c, seed=seed, **opts)
        out, arrays = [], []
        for f in fields:
            r = fit_view(f, lights_deg, c, st, seed=seed)
            if c == "plmc":
                t32 = np.asarray(r["table"], np.float32)
                idx = np.asarray(r["index"]).astype(np.int64)
                params = t32[idx] if idx.ndim == 2 else np.stack([t32[idx[..., k], k] for k in range(3)], axis=2)
            else:
                params = r["params"]
            lm = lafortune_eval(params, lights_deg)
            out.append(lm if c == "lm" else apply_mappings_field(lm, np.asarray(r["coef"], np.float32)))
            arrays.append(r)
        return out, 0, {}, arrays, []
    if c == "pca":
        out, nbytes = B.pca_views(fields, int(opts["k"]))
    elif c == "labpca":
        out, nbytes = B.lab_pca_btf(fields, tuple(int(x) for x in opts["components"]))
    elif c == "vq":
        out, nbytes = B.vq_views(fields, int(opts["clusters"]), seed=seed)
    elif c == "tile":
        out, nbytes = B.tiled_original(fields, int(opts["tile"]))
    else:
        from ...errors import InputError
        raise InputError("reflectance codec", "lm, plm, plmc, pca, labpca, vq or tile", repr(c))
    return out, nbytes, {}, [], []


def point(inp: Inputs, s: dict) -> PointOutput:
    from ..measure import metered
    (out, nbytes, extra, outputs, flags), meter, msgs = metered(_encode, inp.fields, inp.lights_deg, s, inp.seed,
                                                                inp.ds)
    m = errors(inp.fields, out)
    m.update(extra)
    m.update(bytes=int(nbytes), compression=inp.raw_bytes / max(int(nbytes), 1), wall_s=meter["wall_s"],
             cpu_s=meter["cpu_s"], peak_mb=meter["peak_mb"])
    return PointOutput(m, outputs + out, flags + msgs)


def extremes(quick: bool, seed: int) -> dict:
    """Tiny reflectance fields (one view, 8 × 8 pixels) at the numerical extremes."""
    from ...geometry import Sampling, bonn81
    rng = np.random.default_rng(seed)
    b81 = bonn81().angles_deg
    n = 8
    L = len(b81)
    graz = Sampling.from_rings("grazing", ((80, 8), (85, 8), (89, 8))).angles_deg
    cosg = np.cos(np.radians(graz[:, 0]))[:, None, None, None]
    tex = rng.uniform(0.2, 0.8, (1, n, n, 3)).astype(np.float32)
    return {
        "black": (np.zeros((L, n, n, 3), np.float32), b81),
        "saturated": (np.full((L, n, n, 3), 4.0, np.float32), b81),
        "constant": (np.full((L, n, n, 3), 0.5, np.float32), b81),
        "near_singular": ((0.3 + 1e-7 * rng.standard_normal((L, n, n, 3))).astype(np.float32), b81),
        "grazing": ((tex * cosg).astype(np.float32), graz),
    }


def extreme_point(x, s: dict) -> PointOutput:
    field, lights = x
    out, nbytes, extra, outputs, flags = _encode([field], lights, s, 0)
    m = errors([field], out)
    return PointOutput(m, outputs + out, flags)


STAGE = register(Stage(
    name="reflectance", title="Reflectance codecs: LM, PLM, PLM-C and the baselines at equal bytes",
    errors=("mae", "delta_e"), error_labels={"mae": "MAE (8-bit codes, eq. 8.15)", "delta_e": "mean ΔE*ab"},
    presets=("leather", "fabric", "wool", "wood", "plaster", "foil", "lambertian"),
    quick_presets=("leather", "plaster"),
    grid=grid, prepare=prepare, point=point, extremes=extremes, extreme_point=extreme_point, label=label,
    group=group, targets={"lm": "fit lm", "plm": "fit plm", "plmc": "fit plmc"}, fast_slack=0.0, version=1))
