"""``btfstudio bench reflectance --json``: LM fitter speed vs scipy, and LM / PLM / PLM-C / PCA on the presets.

For every virtual-material preset a dataset is rendered (``--size``² pixels, ``--view-directions`` view
sampling × bonn81 lights; the presets exactly as :mod:`btfstudio.core.materials` defines them),
then LM+PLM and PLM-C are fitted and stored as derived products, and measured:

* ``mae_lm``, ``mae_plm``, ``mae_plmc``: eq. 8.15 on 8-bit sRGB images averaged over the views
  (:mod:`btfstudio.core.models.reflectance.evaluate`);
* ``mae_plm_bound``, ``mae_plmc_bound``: the lowest MAE any per-image, per-channel mapping of the
  8-bit levels of the LM (PLM) or clustered LM (PLM-C) images could reach
  (:func:`~btfstudio.core.models.reflectance.evaluate.mapping_bound_images`); ``mean_ratio_bound`` is the
  mean over presets of mae_plm_bound / mae_lm, the level-wise floor of ``mean_ratio_plm_lm``;
* ``lm_exact_presets``: presets whose LM MAE is under half an 8-bit level (LM is exact there);
  ``mean_ratio_plm_lm_lm_inexact`` / ``mean_ratio_bound_lm_inexact``: the means without them;
* ``mae_vq_floor`` (``--vq-floor``): each pixel's whole 8-bit ABRDF replaced by the per-dimension
  median of its K-means cluster (K = ``--plmc-clusters`` per view): no model that stores one such
  index per pixel and view and anything per cluster does much better;
* ``mae_pca_equal_size``: the per-view PCA baseline (2.5.3) with as many components as fit in the
  PLM model's storage (``pca_components`` says how many);
* ``compression_plm``, ``compression_plmc``: raw 8-bit size (views × lights × H × W × 3) over the
  model's size on disk, at the same resolution.

Speed: ``fits_per_s`` is the number of (pixel, channel) fits of the LM stage of all presets divided
by its wall time (stage-1 fits included in the time, not in the count). ``scipy_fits_per_s`` fits
``--scipy-fits`` of the same ABRDFs (drawn with the seed) with ``scipy.optimize.least_squares``
(Levenberg–Marquardt, the same analytic Jacobian, the same start) in the same run; our fitter refits
exactly those ABRDFs and ``residual_ours`` / ``residual_scipy`` give the summed squared residuals;
``speedup`` is ``speedup_vs_scipy``.
"""
from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from ..core.models.reflectance.choices import DOMAINS, MAPPINGS

SCIPY_BASELINE = ("scipy.optimize.least_squares (Levenberg-Marquardt) on --scipy-fits of the same ABRDFs, the same "
                  "start and analytic Jacobian (scipy_fits_per_s)")

STAGE = "reflectance"
HELP = "LM fitter speed vs scipy; LM/PLM/PLM-C/PCA MAE and compression on the virtual presets"


def add_arguments(p):
    p.add_argument("--presets", default=None, help="comma-separated presets (default: all)")
    p.add_argument("--size", type=int, default=256, help="pixels per side of each preset dataset (256)")
    p.add_argument("--view-directions", default="rings:0/1,30/1,60/1,75/1",
                   help="view sampling (default 4 views, one per elevation 0/30/60/75)")
    p.add_argument("--plmc-features", default="pca", choices=["subset", "pca"],
                   help="PLM-C clustering features (default pca; 'subset' is Alg. 5)")
    p.add_argument("--plmc-clusters", type=int, default=256, help="PLM-C clusters per view (256)")
    p.add_argument("--mapping", default=None, choices=MAPPINGS,
                   help="PLM/PLM-C mapping fit (default: the fit default, best of Alg. 4 and regression per image)")
    p.add_argument("--degree", type=int, default=5, help="degree n_p of the PLM/PLM-C mapping polynomials (5)")
    p.add_argument("--vq-floor", action="store_true",
                   help="also measure the VQ floor: each pixel's whole ABRDF replaced by its cluster's (K-means "
                        "with --plmc-clusters per view), the least error of any model with one such index per pixel")
    p.add_argument("--refine", type=int, default=None,
                   help="rounds of joint lobe/mapping refinement of PLM and PLM-C (default: the fit default, 3; "
                        "0 = the thesis's two-step estimate)")
    p.add_argument("--refine-domain", default=None, choices=DOMAINS,
                   help="how the refinement refits lobes (default: the fit default, both; linear = plain least "
                        "squares as in the LM stage)")
    p.add_argument("--light-directions", default="bonn81", help="light sampling (bonn81)")
    p.add_argument("--scipy-fits", type=int, default=300, help="ABRDFs fitted by scipy for the baseline")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--work", default=None, help="folder for the datasets (default: a temporary folder)")
    p.add_argument("--keep", action="store_true", help="keep the rendered datasets")
    p.add_argument("--speed-only", action="store_true",
                   help="only the fitter speed: LM on the reflectance fields of the first preset vs scipy")
    p.add_argument("--repeat", type=int, default=3, help="timing repeats in --speed-only (best is kept)")


def _scipy_fit(Y, U, starts):
    from scipy.optimize import least_squares

    def model(p, U):
        s = U @ p[1:4]
        sp = np.where(s > 1e-9, s, 1.0)
        g = np.where(s > 1e-9, np.exp(np.minimum(p[4] * np.log(sp), 80.0)), 0.0)
        return s, sp, g

    def fun(p, y):
        _, _, g = model(p, U)
        return p[0] * g - y

    def jac(p, y):
        s, sp, g = model(p, U)
        J = np.empty((len(y), 5))
        J[:, 0] = g
        c = p[0] * p[4] * g / np.maximum(sp, 1e-6)
        J[:, 1:4] = (c * (s > 1e-9))[:, None] * U
        J[:, 4] = p[0] * g * np.log(sp)
        return J

    P = np.empty_like(starts)
    cost = np.empty(len(Y))
    for k in range(len(Y)):
        lb = [0.0, -np.inf, -np.inf, -np.inf, 1e-3]
        x0 = starts[k].copy()
        r = least_squares(fun, x0, jac=jac, args=(Y[k],), method="trf", bounds=(lb, [np.inf] * 4 + [1e4]),
                          x_scale="jac", max_nfev=200)
        P[k] = r.x
        cost[k] = 2 * r.cost
    return P, cost


def _speed_only(args, preset, views, lights, root):
    from ..core.materials import simulate_dataset
    from ..core.models.reflectance.fitting import settings_for
    from ..core.models.reflectance.lafortune import _peak_start_py, fit_lafortune, fit_reflectance_field, light_vectors
    path = root / f"{preset}_{args.size}_speed.btfd"
    ds = simulate_dataset(preset, args.size, views, lights, path, seed=args.seed)
    fields = [ds.read_reflectance_field(v) for v in range(ds.n_views)]
    ds.close()
    s = settings_for("lm")
    lmo = {k: s[k] for k in ("start_mode", "init_sample", "max_iter", "tol", "retry_rel", "n_max", "n_peak")}
    fit_reflectance_field(fields[0][:, :4, :4], lights.angles_deg, **lmo)  # compile / load the cache
    best = np.inf
    for _ in range(max(1, args.repeat)):
        t0 = time.perf_counter()
        for v, f in enumerate(fields):
            fit_reflectance_field(f, lights.angles_deg, seed=args.seed + v, **lmo)
        best = min(best, time.perf_counter() - t0)
    fits = sum(f.shape[1] * f.shape[2] * f.shape[3] for f in fields)
    rng = np.random.default_rng(args.seed)
    f = fields[-1]
    L, H, W, C = f.shape
    m = args.scipy_fits
    Y = f[:, rng.integers(0, H, m), rng.integers(0, W, m), rng.integers(0, C, m)].T.astype(np.float64)
    U = light_vectors(lights)
    starts = np.stack([_peak_start_py(y, U, 0.0) for y in Y])
    _, cost_ours, _ = fit_lafortune(Y, U, start=starts, max_iter=s["max_iter"], tol=s["tol"])
    t0 = time.perf_counter()
    _, cost_sp = _scipy_fit(Y, U, starts)
    t_sp = time.perf_counter() - t0
    out = {"preset": preset, "size": args.size, "views": len(fields), "lights": L, "fits_measured": fits,
           "fits_per_s": fits / best, "scipy_fits_per_s": m / t_sp}
    out["speedup_vs_scipy"] = out["fits_per_s"] / out["scipy_fits_per_s"]
    out["residual_ours"] = float(cost_ours.sum())
    out["residual_scipy"] = float(cost_sp.sum())
    out["residual_ours_le_scipy_fraction"] = float(np.mean(cost_ours <= cost_sp * (1 + 1e-6) + 1e-12))
    out.update(baseline=SCIPY_BASELINE, speedup=out["speedup_vs_scipy"])
    return out


def run(args):
    from ..core.geometry import sampling
    from ..core.materials import PRESETS, simulate_dataset
    from ..core.models.reflectance.evaluate import mae_images, vq_floor_field
    from ..core.models.reflectance.fitting import fit_model, settings_for
    from ..core.models.reflectance.lafortune import fit_lafortune, light_vectors, _peak_start_py
    from ..core.models.reflectance.pca import components_for_bytes, pca_field
    from ..core.store import open_dataset

    presets = [p for p in (args.presets.split(",") if args.presets else PRESETS) if p]
    views = sampling(args.view_directions)
    lights = sampling(args.light_directions)
    root = Path(args.work) if args.work else Path(tempfile.mkdtemp(prefix="bench-reflectance-"))
    root.mkdir(parents=True, exist_ok=True)
    if args.speed_only:
        try:
            return _speed_only(args, presets[0], views, lights, root)
        finally:
            if not args.work and not args.keep:
                shutil.rmtree(root, ignore_errors=True)
    eff = settings_for("plm", mapping=args.mapping, refine=args.refine, refine_domain=args.refine_domain)
    out = {"size": args.size, "views": len(views), "plmc_features": args.plmc_features,
           "plmc_clusters": args.plmc_clusters, "mapping": eff["mapping"], "degree": args.degree,
           "refine": eff["refine"], "refine_domain": eff["refine_domain"], "lights": len(lights), "presets": presets}
    mae_lm, mae_plm, mae_plmc, mae_pca, comp_plm, comp_plmc, pca_k = {}, {}, {}, {}, {}, {}, {}
    bound_plm, bound_plmc, vq_floor, sec_plm, sec_plmc = {}, {}, {}, {}, {}
    fit_seconds = 0.0
    fits = 0
    scipy_pool = []
    rng = np.random.default_rng(args.seed)
    t_all = time.perf_counter()
    for pi, preset in enumerate(presets):
        path = root / f"{preset}_{args.size}.btfd"
        ds = simulate_dataset(preset, args.size, views, lights, path, seed=args.seed)
        ds.close()
        ds = open_dataset(path, "a")
        # LM + PLM (LM time measured alone for fits_per_s)
        t0 = time.perf_counter()
        r = fit_model(ds, "plm", seed=args.seed, mapping=args.mapping, degree=args.degree, refine=args.refine,
                      refine_domain=args.refine_domain)
        elapsed = time.perf_counter() - t0
        fit_seconds += r.get("lm_seconds", elapsed)
        sec_plm[preset] = elapsed
        fits += r["fits"]
        mae_lm[preset] = r["mae_lm"]
        mae_plm[preset] = r["mae"]
        bound_plm[preset] = r["mae_bound"]
        comp_plm[preset] = r["compression"]
        t0 = time.perf_counter()
        rc = fit_model(ds, "plmc", seed=args.seed, features=args.plmc_features, clusters=args.plmc_clusters,
                       mapping=args.mapping, degree=args.degree, refine=args.refine,
                      refine_domain=args.refine_domain)
        mae_plmc[preset] = rc["mae"]
        sec_plmc[preset] = time.perf_counter() - t0
        bound_plmc[preset] = rc["mae_bound"]
        comp_plmc[preset] = rc["compression"]
        # PCA at the PLM's storage per view
        budget = r["bytes"] / len(views)
        k = components_for_bytes(budget, ds.height, ds.width, len(lights))
        pca_k[preset] = k
        errs, vq = [], []
        for v in range(len(views)):
            fld = ds.read_reflectance_field(v)
            errs.append(float(np.mean(mae_images(fld, pca_field(fld, k)))))
            if args.vq_floor:
                vq.append(vq_floor_field(fld, args.plmc_clusters, seed=args.seed + v))
            if v == len(views) - 1:
                # ABRDFs for the scipy comparison: random pixels/channels of this view
                L, H, W, C = fld.shape
                m = max(1, args.scipy_fits // len(presets) + (1 if pi < args.scipy_fits % len(presets) else 0))
                yy = rng.integers(0, H, m)
                xx = rng.integers(0, W, m)
                cc = rng.integers(0, C, m)
                scipy_pool.append(fld[:, yy, xx, cc].T.astype(np.float64))
        mae_pca[preset] = float(np.mean(errs))
        if vq:
            vq_floor[preset] = float(np.mean(vq))
        ds.close()
        if not args.keep:
            shutil.rmtree(path, ignore_errors=True)
    out["seconds_total"] = time.perf_counter() - t_all
    # speed vs scipy on the same ABRDFs, same start (the data-driven start), same model and Jacobian
    Y = np.concatenate(scipy_pool)[: args.scipy_fits]
    U = light_vectors(lights)
    starts = np.stack([_peak_start_py(y, U, 0.0) for y in Y])
    s = settings_for("lm")
    P_ours, cost_ours, _ = fit_lafortune(Y, U, start=starts, max_iter=s["max_iter"], tol=s["tol"])
    t0 = time.perf_counter()
    P_sp, cost_sp = _scipy_fit(Y, U, starts)
    t_sp = time.perf_counter() - t0
    out["fits_per_s"] = fits / max(fit_seconds, 1e-9)
    out["fits_measured"] = fits
    out["scipy_fits_per_s"] = len(Y) / t_sp
    out["speedup_vs_scipy"] = out["fits_per_s"] / out["scipy_fits_per_s"]
    out["residual_ours"] = float(cost_ours.sum())
    out["residual_scipy"] = float(cost_sp.sum())
    out["residual_ours_le_scipy_fraction"] = float(np.mean(cost_ours <= cost_sp * (1 + 1e-6) + 1e-12))
    out["mae_lm"] = mae_lm
    out["mae_plm"] = mae_plm
    out["mae_plmc"] = mae_plmc
    out["seconds_plm_fit"] = sec_plm
    out["seconds_plmc_fit"] = sec_plmc
    out["mae_plm_bound"] = bound_plm
    out["mae_plmc_bound"] = bound_plmc
    if vq_floor:
        out["mae_vq_floor"] = vq_floor
        out["ratio_vq_floor_plm"] = {p: vq_floor[p] / max(mae_plm[p], 1e-12) for p in presets}
    out["mae_pca_equal_size"] = mae_pca
    out["pca_components"] = pca_k
    out["compression_plm"] = comp_plm
    out["compression_plmc"] = comp_plmc
    ratios = [mae_plm[p] / mae_lm[p] for p in presets if mae_lm[p] > 0]
    out["mean_ratio_plm_lm"] = float(np.mean(ratios)) if ratios else None
    # presets where LM is already exact to 8-bit precision (MAE under half a level): no mapping can improve
    # on it and the ratio of two near-zero figures says nothing, so the mean is also given without them
    exact = [p for p in presets if mae_lm[p] < 0.5 / 255]
    inexact = [p for p in presets if p not in exact]
    out["lm_exact_presets"] = exact
    out["mean_ratio_plm_lm_lm_inexact"] = float(np.mean([mae_plm[p] / mae_lm[p] for p in inexact])) if inexact else None
    out["mean_ratio_bound_lm_inexact"] = float(np.mean([bound_plm[p] / mae_lm[p] for p in inexact])) if inexact else None
    rb = [bound_plm[p] / mae_lm[p] for p in presets if mae_lm[p] > 0]
    out["mean_ratio_bound"] = float(np.mean(rb)) if rb else None
    out["ratio_plm_lm"] = {p: mae_plm[p] / mae_lm[p] for p in presets if mae_lm[p] > 0}
    out["ratio_plmc_plm"] = {p: mae_plmc[p] / max(mae_plm[p], 1e-12) for p in presets}
    out["max_ratio_plmc_plm"] = float(max(mae_plmc[p] / max(mae_plm[p], 1e-12) for p in presets))
    out["min_compression_plmc"] = float(min(comp_plmc.values()))
    out.update(baseline=SCIPY_BASELINE, speedup=out["speedup_vs_scipy"])
    if not args.work and not args.keep:
        shutil.rmtree(root, ignore_errors=True)
    return out
