"""Fitting LM, PLM and PLM-C to a whole dataset, view by view, resumable.

:func:`fit_model` reads one reflectance field at a time (constant memory), fits it, evaluates the
MAE of every image (eq. 8.14) and keeps the per-view result in a checkpoint folder
``derived/.partial-model-<kind>/`` (one ``view_NNN.npz`` per finished view, written atomically,
plus the settings). An interrupted run started again with the same settings resumes after the
last finished view; when all views are done the model is saved as a new version of the derived
product ``model-<kind>`` and the checkpoint is removed.
"""
from __future__ import annotations

import hashlib
import json
import shutil
import time

import numpy as np

from ... import atomic
from ...errors import InputError
from ...progress import report
from ...store import provenance_step
from .evaluate import compression_ratio, disk_bytes, mae_images, mapping_bound_images, raw_bytes
from .lafortune import fit_reflectance_field, lafortune_eval
from .plm import apply_mappings_field, fit_mappings_field
from .plmc import fit_plmc_field
from .choices import DOMAINS
from .options import OPTIONS, LMOptions, PLMCOptions, PLMOptions, ReflectanceRunOptions
from .refine import refine_plm, refine_plmc
from ...options import as_dict

__all__ = ["KINDS", "DEFAULTS", "fit_view", "fit_dataset_view", "assemble_model", "fit_model", "fit_model_path", "stored_curves", "settings_for"]

KINDS = ("lm", "plm", "plmc")


def _own(cls, base=None) -> dict:
    """The defaults ``cls`` adds to ``base`` (white and seed are the fit's, not a kind's)."""
    skip = set() if base is None else set(base.__dataclass_fields__)
    return {k: v for k, v in as_dict(cls()).items() if k not in skip | {"white", "seed"}}


#: The settings each kind adds, from :mod:`.options` (kept for callers of the dict).
DEFAULTS = {"lm": _own(LMOptions), "plm": _own(PLMOptions, LMOptions), "plmc": _own(PLMCOptions, PLMOptions)}


def _lm_options(opts):
    keys = ("start_mode", "init_sample", "max_iter", "tol", "saturation", "n_max", "n_min", "retry_rel", "n_peak")
    return {k: opts[k] for k in keys if k in opts}


def _refine_options(settings):
    """The LM options of the refinement's lobe refits: the LM stage's, with ``refine_max_iter`` (when set) as
    their iteration budget (the refits start from the current lobes, so they need fewer iterations)."""
    o = _lm_options(settings)
    if settings.get("refine_max_iter"):
        o["max_iter"] = int(settings["refine_max_iter"])
    return o


def settings_for(kind: str, options=None, **overrides) -> dict:
    """The complete settings of a fit of ``kind``: ``options`` (an instance of the kind's options class,
    :data:`.options.OPTIONS`; default its defaults) updated by ``overrides`` (a None override is ignored,
    except ``saturation``)."""
    if kind not in KINDS:
        raise InputError("model kind", f"one of {KINDS}", repr(kind))
    cls = OPTIONS[kind]
    if options is not None and not isinstance(options, cls):
        raise InputError("fit options", f"{cls.__name__} for a {kind} fit", type(options).__name__)
    s = as_dict(cls() if options is None else options)
    for k, v in overrides.items():
        if v is not None or k == "saturation":
            if k not in s:
                raise InputError("fit option", f"one of {sorted(s)}", repr(k))
            s[k] = v
    if "refine_domain" in s:
        if s["refine_domain"] not in DOMAINS:
            raise InputError("refine_domain", f"one of {', '.join(DOMAINS)}", repr(s["refine_domain"]))
    return s


def _first_mapping(settings) -> str:
    """The mapping estimator of the first pass: with refinement, ``best`` starts from Alg. 4 (whose
    monotone, full-range mappings invert well) and chooses per image only at the end (see :mod:`.refine`)."""
    m = settings["mapping"]
    return "histogram" if m == "best" and int(settings.get("refine", 0)) > 0 else m


def fit_view(field, lights_deg, kind: str, settings: dict, seed: int = 0) -> dict:
    """Fit one reflectance field (L, H, W, 3); returns the arrays of that view and its MAE curves."""
    lights_deg = np.asarray(lights_deg, float)
    white = float(settings.get("white", 1.0))
    F = np.asarray(field, np.float32)
    out = {}
    lmo = _lm_options(settings)
    if kind in ("lm", "plm"):
        t0 = time.perf_counter()
        params, cost, iters = fit_reflectance_field(F, lights_deg, seed=seed, **lmo)
        out["lm_seconds"] = time.perf_counter() - t0
        lm = lafortune_eval(params, lights_deg)
        out["params"] = params
        out["mae_lm"] = mae_images(F, lm, white)
        out["iterations"] = float(iters.mean())
        if kind == "plm":
            coef = fit_mappings_field(lm, F, degree=int(settings["degree"]), white=white,
                                      mapping=_first_mapping(settings), keep_identity=bool(settings["keep_identity"]))
            if int(settings.get("refine", 0)) > 0:
                params, coef, hist = refine_plm(F, lights_deg, params, coef, iterations=int(settings["refine"]),
                                                degree=int(settings["degree"]), white=white,
                                                mapping=settings["mapping"],
                                                keep_identity=bool(settings["keep_identity"]),
                                                domain=settings.get("refine_domain", "linear"),
                                                **_refine_options(settings))
                out["params"] = params
                out["refine_history"] = np.asarray(hist)
                lm = lafortune_eval(params, lights_deg)
            out["coef"] = coef
            out["mae"] = mae_images(F, apply_mappings_field(lm, coef, white=white), white)
            out["mae_bound"] = mapping_bound_images(F, lm, white)
        else:
            out["mae"] = out["mae_lm"]
    else:
        idx, table, coef, sub = fit_plmc_field(
            F, lights_deg, clusters=int(settings["clusters"]), n_subset=int(settings["n_subset"]),
            index_mode=settings["index_mode"], features=settings["features"], pca_dims=int(settings["pca_dims"]),
            degree=int(settings["degree"]), seed=seed, white=white,
            table_dtype=settings["table_dtype"], kmeans_sample=settings["kmeans_sample"],
            mapping=_first_mapping(settings), keep_identity=bool(settings["keep_identity"]), **lmo)
        if int(settings.get("refine", 0)) > 0:
            idx, table, coef, hist = refine_plmc(
                F, lights_deg, idx, table, coef, iterations=int(settings["refine"]),
                reassign=bool(settings.get("reassign", True)), degree=int(settings["degree"]), white=white,
                mapping=settings["mapping"], keep_identity=bool(settings["keep_identity"]),
                table_dtype=settings["table_dtype"], domain=settings.get("refine_domain", "linear"),
                **_refine_options(settings))
            out["refine_history"] = np.asarray(hist)
        out.update(index=idx, table=table, coef=coef, subset=sub)
        t32 = table.astype(np.float32)
        params = t32[idx.astype(np.int64)] if idx.ndim == 2 else \
            np.stack([t32[idx[..., c].astype(np.int64), c] for c in range(t32.shape[1])], axis=2)
        lm = lafortune_eval(params, lights_deg)
        out["mae_lm"] = mae_images(F, lm, white)
        out["mae"] = mae_images(F, apply_mappings_field(lm, coef.astype(np.float32), white=white), white)
        out["mae_bound"] = mapping_bound_images(F, lm, white)
    return out


def _settings_key(kind, settings, views, ds) -> str:
    blob = json.dumps({"kind": kind, "settings": settings, "views": list(map(int, views)),
                       "dataset": ds.meta.get("id")}, sort_keys=True, default=str)
    return hashlib.sha1(blob.encode()).hexdigest()[:16]


def _masked_field(field, mask):
    """The masked pixels of a reflectance field (L, H, W, 3) as a one-row field (L, 1, P, 3)."""
    return np.ascontiguousarray(field[:, mask][:, None])


def _unmask(res: dict, mask) -> dict:
    """Put the per-pixel arrays of a fit of :func:`_masked_field` back in place (zero outside the mask)."""
    P = int(mask.sum())
    out = {}
    for k, a in res.items():
        a = np.asarray(a)
        if a.ndim >= 2 and a.shape[:2] == (1, P) and k not in ("mae", "mae_lm", "mae_bound"):
            full = np.zeros(mask.shape + a.shape[2:], a.dtype)
            full[mask] = a[0]
            out[k] = full
        else:
            out[k] = a
    return out


def fit_model(ds, kind: str = "plm", *, options=None, views=None, progress=None, save: bool = True,
              resume: bool = True, mask=ReflectanceRunOptions.mask, **overrides):
    """Fit a reflectance model of ``kind`` ('lm', 'plm', 'plmc') to dataset ``ds``.

    Parameters
    ----------
    ds : BTFDataset opened with mode 'a' (for the checkpoint and the saved model).
    kind : model kind.
    views : indices of the reflectance fields to model (default all). The model then holds those views.
    progress : optional Progress (cancellable; a cancelled run resumes from its checkpoint).
    save : store the model as derived product ``model-<kind>`` (else only return it).
    resume : reuse a matching checkpoint.
    mask : 'dataset' (default: the dataset's stored mask, if any), 'none', a file or a bool (H, W) array:
        only the pixels inside are fitted (the model is zero outside) and the MAE is computed inside.
    options : the kind's options (:class:`~.options.LMOptions`, :class:`~.options.PLMOptions` or
        :class:`~.options.PLMCOptions`; default its defaults).
    **overrides : single settings by name over ``options`` (see :func:`settings_for`).

    Returns
    -------
    dict with ``model`` (a :class:`~.model.ReflectanceModel`), ``mae`` (dataset MAE, eq. 8.15
    averaged over views), ``mae_curve`` (per view), ``mae_lm`` / ``mae_lm_curve``, ``fits``, ``seconds``,
    and when saved ``path``, ``bytes``, ``raw_bytes``, ``compression``.
    """
    settings = settings_for(kind, options, **overrides)
    V = ds.n_views
    views = list(range(V)) if views is None else [int(v) for v in np.atleast_1d(views)]
    for v in views:
        if not 0 <= v < V:
            raise InputError(ds.path, f"view indices in [0, {V})", str(v))
    from ...masks import resolve_mask
    mask, mask_source = resolve_mask(ds, mask)
    key = _settings_key(kind, dict(settings, mask=None if mask is None else
                                   hashlib.sha1(np.packbits(mask).tobytes()).hexdigest()[:16]), views, ds)
    work = ds.path / "derived" / f".partial-model-{kind}"
    if work.exists():
        try:
            old = json.loads((work / "settings.json").read_text()).get("key")
        except (OSError, ValueError):
            old = None
        if old != key or not resume:
            shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True, exist_ok=True)
    atomic.write_json(work / "settings.json", {"key": key, "kind": kind, "settings": settings, "views": views})
    t0 = time.perf_counter()
    per_view = {}
    for n, v in enumerate(views):
        f = work / f"view_{v:03d}.npz"
        if f.exists():
            with np.load(f, allow_pickle=False) as z:
                per_view[v] = {k: z[k] for k in z.files}
            continue
        report(progress, n, len(views), f"{kind}: view {n + 1}/{len(views)}")
        res = fit_dataset_view(ds, v, kind, settings, mask)
        atomic.write_npz(f, res)
        per_view[v] = res
    report(progress, len(views), len(views), f"{kind}: saving")
    result = assemble_model(ds, kind, views, per_view, settings, save=save, t0=t0, mask=mask,
                            mask_source=mask_source)
    if save:
        shutil.rmtree(work, ignore_errors=True)
    return result


def fit_dataset_view(ds, view: int, kind: str, settings: dict, mask=None) -> dict:
    """Fit reflectance field ``view`` of ``ds`` with the complete ``settings`` (:func:`settings_for`).

    The unit of work of :func:`fit_model` and of a batch task (one view): reads one reflectance field
    (L·H·W·3 float32), seeds the fit with ``settings['seed'] + view``; with ``mask`` (bool (H, W), see
    :func:`btfstudio.core.masks.resolve_mask`) only the pixels inside are fitted. ``lm_seconds`` is the
    only entry that depends on the machine.
    """
    field = ds.read_reflectance_field(int(view), allow_missing=True)
    lights_deg, seed = ds.lights.angles_deg, int(settings["seed"]) + int(view)
    if mask is None:
        return fit_view(field, lights_deg, kind, settings, seed=seed)
    return _unmask(fit_view(_masked_field(field, mask), lights_deg, kind, settings, seed=seed), mask)


def assemble_model(ds, kind: str, views, per_view: dict, settings: dict, *, save: bool = True,
                   t0: float | None = None, mask=None, mask_source: str = "none") -> dict:
    """Stack the per-view results (``{view: fit_view(...)}``) into the model, store it as a new version of
    ``model-<kind>`` when ``save``; returns :func:`fit_model`'s dict."""
    from .model import ReflectanceModel
    t0 = time.perf_counter() if t0 is None else t0
    lights_deg = ds.lights.angles_deg
    arrays = {}
    names = {"lm": ("params",), "plm": ("params", "coef"), "plmc": ("index", "table", "coef")}[kind]
    for name in names:
        arrays[name] = np.stack([np.asarray(per_view[v][name]) for v in views])
    mae_curve = [float(np.mean(per_view[v]["mae"])) for v in views]
    mae_lm_curve = [float(np.mean(per_view[v]["mae_lm"])) for v in views]
    H, W = ds.height, ds.width
    fits = len(views) * (H * W if mask is None else int(mask.sum())) * 3 if kind != "plmc" else 0
    attrs = {"kind": kind, "views": ds.views.angles_deg[views].tolist(), "lights": lights_deg.tolist(),
             "view_indices": views, "white": settings["white"], "degree": settings.get("degree"),
             "settings": settings, "mae": float(np.mean(mae_curve)), "mae_curve": mae_curve,
             "mae_lm": float(np.mean(mae_lm_curve)), "mae_lm_curve": mae_lm_curve,
             "raw_bytes": raw_bytes(len(views), ds.n_lights, H, W), "mask": mask_source,
             "mask_pixels": None if mask is None else int(mask.sum())}
    if all("refine_history" in per_view[v] for v in views):
        attrs["refine_history"] = [[float(x) for x in per_view[v]["refine_history"]] for v in views]
    if kind != "lm" and all("mae_bound" in per_view[v] for v in views):  # (checkpoints of older runs lack it)
        # the best any per-image mapping of this model's LM images could reach (evaluate.mapping_bound_images)
        attrs["mae_bound_curve"] = [float(np.mean(per_view[v]["mae_bound"])) for v in views]
        attrs["mae_bound"] = float(np.mean(attrs["mae_bound_curve"]))
    seconds = time.perf_counter() - t0
    lm_seconds = float(sum(float(per_view[v].get("lm_seconds", 0.0)) for v in views))
    result = {"lm_seconds": lm_seconds, "kind": kind, "mae": attrs["mae"], "mae_curve": mae_curve, "mae_lm": attrs["mae_lm"],
              "mae_lm_curve": mae_lm_curve, "mae_bound": attrs.get("mae_bound"), "fits": fits,
              "mae_images": np.stack([np.asarray(per_view[v]["mae"]) for v in views]), "seconds": seconds, "raw_bytes": attrs["raw_bytes"],
              "mask": mask_source, "mask_pixels": attrs["mask_pixels"]}
    model = ReflectanceModel(kind, np.asarray(attrs["views"]), lights_deg.copy(), arrays, attrs)
    if save:
        prov = provenance_step(f"fit {kind}", settings, inputs=[str(ds.path)])
        d = ds.save_derived(f"model-{kind}", arrays, attrs, prov)
        nbytes = disk_bytes(d.path)
        result.update(path=str(d.path), bytes=nbytes,
                      compression=compression_ratio(nbytes, len(views), ds.n_lights, H, W))
        model.path = d.path
    result["model"] = model
    return result


def fit_model_path(path, kind: str = "plm", *, progress=None, **kw) -> dict:
    """Open the dataset at ``path`` for writing and :func:`fit_model` it (for background jobs)."""
    from ...store import open_dataset
    with open_dataset(path, "a") as ds:
        return fit_model(ds, kind, progress=progress, **kw)


def stored_curves(ds) -> dict:
    """MAE curves over the reflectance fields of the stored models of a dataset (thesis fig. 8.5).

    Returns ``{"LM": [...], "PLM": [...], "PLM-C": [...]}`` for the kinds present (the LM curve from
    model-lm, else the LM stage of model-plm), each with the view indices under ``"<name>_views"``.
    """
    out = {}
    for kind, name in (("lm", "LM"), ("plm", "PLM"), ("plmc", "PLM-C")):
        if ds.has_derived(f"model-{kind}"):
            a = ds.load_derived(f"model-{kind}").attrs
            out[name] = list(a.get("mae_curve", []))
            out[name + "_views"] = list(a.get("view_indices", range(len(out[name]))))
            if kind == "plm" and "LM" not in out:
                out["LM"] = list(a.get("mae_lm_curve", []))
                out["LM_views"] = out[name + "_views"]
    return out
