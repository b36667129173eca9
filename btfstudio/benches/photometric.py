"""``btfstudio bench photometric --json``: photometric stereo and normal integration (issue 6).

Figures
-------
``lambertian_mean_angular_error_deg``
    Plain least-squares photometric stereo on the virtual material preset ``lambertian`` (size
    ``--size``, seed ``--seed``), rendered by :mod:`btfstudio.core.materials` at the head-on view under
    all 81 bonn81 lights *with* cast shadows and masking, plus Gaussian noise of ``--noise`` (default 1%)
    of each reading. The error is the mean angle to the material's true normals over **all** pixels
    (shadowed ones included). ``lambertian_robust_mean_angular_error_deg`` is the robust variant and
    ``lambertian_additive_noise_mean_angular_error_deg`` the plain one with additive noise of
    ``--noise`` × the brightest reading instead.
``preset_mean_angular_error_deg``
    The same for every preset: ``{"ls": …, "robust": …, "robust_better": …}`` (robust is given the
    view direction, which enables its specular half-vector fallback for mirror-like pixels).
``fc_rmse_nonperiodic``, ``dct_rmse_nonperiodic``, ``local_rmse_nonperiodic``
    RMS height error (pixel units, both means removed) of each integrator from the exact analytic
    normals of a non-periodic surface (a tilted plane, a quadratic bowl and Gaussian bumps, std of the
    heights in ``analytic_height_std``), ``--analytic-size`` square.
``dct_ms_512``
    Median wall time of one 512² DCT Poisson integration (slopes to heights, default float32
    transforms; ``dct_ms_512_best`` the best run; ``dct_cpu_ms_512`` the median CPU time of the calling
    thread, which other processes on a loaded machine do not inflate), with ``dct_float64_ms_512`` and
    the Frankot-Chellappa baseline ``fc_ms_512`` timed interleaved in the same run (``speedup`` =
    ``fc_ms_512`` / ``dct_ms_512``).
``lambertian_height_rmse_relative``
    Range maps of the Lambertian preset from the robust normals, per method, RMS error relative to the
    true heights' standard deviation (``fc_central`` uses the central-difference kernel, which is how
    the materials derive their normals from the height).
"""
from __future__ import annotations

import time
import warnings

import numpy as np

STAGE = "photometric"
HELP = "photometric stereo accuracy (virtual materials) and normal integration accuracy and speed"


def add_arguments(p):
    p.add_argument("--size", type=int, default=64, help="material size in pixels (default 64)")
    p.add_argument("--seed", type=int, default=0, help="material and noise seed (default 0)")
    p.add_argument("--noise", type=float, default=0.01, help="relative Gaussian noise per reading (default 0.01)")
    p.add_argument("--presets", default=None, help="comma-separated presets (default: all)")
    p.add_argument("--analytic-size", type=int, default=256, help="size of the analytic surface (default 256)")
    p.add_argument("--repeats", type=int, default=31, help="timing repeats (default 31)")


def nonperiodic_surface(n: int = 256):
    """A non-periodic analytic height field (pixel units) and its exact slopes (p = ∂z/∂x, q = ∂z/∂y up)."""
    y, x = np.mgrid[0:n, 0:n].astype(np.float64)
    yu = (n - 1) - y
    s = n / 64.0
    g1 = np.exp(-((x - 40 * s) ** 2 + (y - 22 * s) ** 2) / (60 * s * s))
    g2 = np.exp(-((x - 18 * s) ** 2 + (y - 45 * s) ** 2) / (30 * s * s))
    z = 0.3 * x + 0.2 * yu + 0.003 / s * (x - 20 * s) ** 2 + 4 * s * g1 - 2 * s * g2
    p = 0.3 + 0.006 / s * (x - 20 * s) + 4 * s * g1 * (-2 * (x - 40 * s) / (60 * s * s)) \
        - 2 * s * g2 * (-2 * (x - 18 * s) / (30 * s * s))
    q = 0.2 + 4 * s * g1 * (2 * (y - 22 * s) / (60 * s * s)) - 2 * s * g2 * (2 * (y - 45 * s) / (30 * s * s))
    return z, p, q


def _timeit(fns: dict, repeats: int) -> dict:
    """Median and best wall time (ms) of each function, interleaved so that load spikes hit all alike."""
    for fn in fns.values():
        fn()
    ts = {k: [] for k in fns}
    cpu = {k: [] for k in fns}
    for _ in range(max(1, repeats)):
        for k, fn in fns.items():
            c0 = time.thread_time()
            t0 = time.perf_counter()
            fn()
            ts[k].append(time.perf_counter() - t0)
            cpu[k].append(time.thread_time() - c0)
    return {k: (float(np.median(v) * 1000.0), float(np.min(v) * 1000.0), float(np.median(cpu[k]) * 1000.0))
            for k, v in ts.items()}


def run(args) -> dict:
    from ..core.rangemap import integrate as I
    from ..core.errors import NumericalWarning
    from ..core.geometry import bonn81
    from ..core.materials import PRESETS, make_material, render_images
    from ..core.rangemap.photometric import angular_error_deg, photometric_stereo
    from ..core.rangemap import compare_methods

    out: dict = {}
    # ---------------------------------------------------------------- integration, analytic surface
    z, p, q = nonperiodic_surface(args.analytic_size)
    normals = I.gradients_to_normals(p, q)
    for m in I.METHODS:
        out[f"{m}_rmse_nonperiodic"] = I.height_rmse(I.integrate(normals, method=m), z)
    out["dct_over_fc_rmse"] = out["dct_rmse_nonperiodic"] / out["fc_rmse_nonperiodic"]
    out["analytic_height_std"] = float(z.std())
    rng = np.random.default_rng(args.seed)
    a, b = rng.standard_normal((2, 512, 512))
    tm = _timeit({"dct": lambda: I.dct_poisson(a, b),
                  "dct_float64": lambda: I.dct_poisson(a, b, precision="float64"),
                  "fc": lambda: I.frankot_chellappa(a, b)}, args.repeats)
    out["dct_ms_512"] = tm["dct"][0]
    out["dct_ms_512_best"] = tm["dct"][1]
    out["dct_cpu_ms_512"] = tm["dct"][2]
    out["dct_float64_ms_512"] = tm["dct_float64"][0]
    out["fc_ms_512"] = tm["fc"][0]
    from ._common import speedup
    out["baseline"] = "Frankot-Chellappa integration of the same 512² slopes, timed interleaved (fc_ms_512)"
    out["speedup"] = speedup(out["fc_ms_512"], out["dct_ms_512"])

    # ---------------------------------------------------------------- photometric stereo, materials
    S = bonn81()
    presets = [s.strip() for s in args.presets.split(",")] if args.presets else list(PRESETS)
    per = {}
    t_ps = {}
    for k, name in enumerate(presets):
        mat = make_material(name, args.size, args.seed)
        clean = render_images(mat, S.angles_deg, np.array([[0.0, 0.0]]))
        nrng = np.random.default_rng([args.seed, k])
        imgs = clean * (1.0 + args.noise * nrng.standard_normal(clean.shape)).astype(np.float32)
        row = {}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", NumericalWarning)
            for label, robust in (("ls", False), ("robust", True)):
                t0 = time.perf_counter()
                r = photometric_stereo(imgs, S, robust=robust, view=(0.0, 0.0) if robust else None)
                t_ps[label] = time.perf_counter() - t0
                row[label] = float(np.mean(angular_error_deg(r.normals, mat.normals)))
                if name == "lambertian" and robust:
                    cm = compare_methods(r.normals, spacing=1.0 / args.size, true_height=mat.height)
                    cm_c = compare_methods(r.normals, methods=("fc",), spacing=1.0 / args.size,
                                           true_height=mat.height, fc_kernel="central")
                    sd = float(mat.height.std())
                    out["lambertian_height_rmse_relative"] = dict(
                        {m_: v["rmse"] / sd for m_, v in cm.items()}, fc_central=cm_c["fc"]["rmse"] / sd)
            if name == "lambertian":
                add = clean + (args.noise * float(clean.max())
                               * nrng.standard_normal(clean.shape)).astype(np.float32)
                r = photometric_stereo(add, S, robust=False)
                out["lambertian_additive_noise_mean_angular_error_deg"] = float(
                    np.mean(angular_error_deg(r.normals, mat.normals)))
        row["robust_better"] = bool(row["robust"] < row["ls"])
        per[name] = row
    if "lambertian" in per:
        out["lambertian_mean_angular_error_deg"] = per["lambertian"]["ls"]
        out["lambertian_robust_mean_angular_error_deg"] = per["lambertian"]["robust"]
    out["preset_mean_angular_error_deg"] = per
    out["ps_seconds"] = {k: round(v, 3) for k, v in t_ps.items()}
    out["setup"] = {"size": args.size, "seed": args.seed, "noise": args.noise, "lights": "bonn81 (81)",
                    "view": [0.0, 0.0], "shadows": True, "masking": True,
                    "error_pixels": "all pixels, cast-shadowed included",
                    "analytic_size": args.analytic_size}
    out["targets"] = {"lambertian_mean_angular_error_deg": "<= 1",
                      "dct_rmse_nonperiodic": f"<= 0.25 x fc = {0.25 * out['fc_rmse_nonperiodic']:.4g}",
                      "dct_ms_512": "<= 20", "glossy": "robust < ls per preset"}
    return out
