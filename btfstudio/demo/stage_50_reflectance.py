"""Demo stage: reflectance models of the demo dataset (thesis ch. 8): LM, PLM and PLM-C."""
from __future__ import annotations

import numpy as np

TITLE = "Reflectance models: one-lobe Lafortune (LM), polynomial extension (PLM), clustered (PLM-C)"
REQUIRES = ("dataset",)

_COLOURS = {"LM": (40, 90, 220), "PLM": (220, 40, 40), "PLM-C": (230, 150, 20)}
_DOMAIN_WORDS = {"linear": "least squares", "encoded": "least squares on the 8-bit codes",
                 "encoded-l1": "reweighted L1 on the 8-bit codes",
                 "both": "least squares and reweighted L1 on the 8-bit codes, the better per pixel"}


def curve_plot(curves: dict, width: int = 360, height: int = 160, margin: int = 12) -> np.ndarray:
    """A tiny line plot (uint8 RGB) of MAE curves over the reflectance fields (thesis fig. 8.5)."""
    img = np.full((height, width, 3), 255, np.uint8)
    vals = np.concatenate([np.asarray(v, float) for v in curves.values()])
    top = max(float(vals.max()) * 1.1, 1e-6)
    img[height - margin, margin:width - margin] = 0
    img[margin:height - margin, margin] = 0
    for name, v in curves.items():
        v = np.asarray(v, float)
        n = len(v)
        xs = margin + (np.arange(n) * (width - 2 * margin - 1) / max(n - 1, 1))
        ys = height - margin - v / top * (height - 2 * margin)
        col = _COLOURS.get(name, (0, 0, 0))
        for k in range(max(n - 1, 1)):
            x0, y0 = xs[k], ys[k]
            x1, y1 = (xs[k + 1], ys[k + 1]) if n > 1 else (xs[k], ys[k])
            for t in np.linspace(0, 1, int(np.hypot(x1 - x0, y1 - y0)) + 2):
                x = int(round(x0 + t * (x1 - x0)))
                y = int(round(y0 + t * (y1 - y0)))
                img[max(0, y - 1):y + 1, max(0, x - 1):x + 1] = col
    return img


def run(ctx, section):
    from ..core.colour import to_srgb8
    from ..core.models.reflectance.fitting import fit_model
    from ..core.store import open_dataset

    path = ctx.state["dataset"]
    with open_dataset(path, "a") as ds:
        V = ds.n_views
        views = list(range(V)) if not ctx.quick else sorted({0, V // 2, V - 1})
        opts = {"seed": ctx.seed}
        if ctx.quick:
            opts.update(max_iter=20, init_sample=1024)
        r = fit_model(ds, "plm", views=views, **opts)
        r_lm = fit_model(ds, "lm", views=views, **opts)  # the plain LM, for the image comparison
        rc = fit_model(ds, "plmc", views=views, clusters=64 if ctx.quick else 256, **opts)
        st = r["model"].attrs["settings"]
        section.text(
            f"For each of {len(views)} reflectance fields ({ds.n_lights} lights, {ds.height}² pixels, 3 channels) "
            f"a one-lobe Lafortune model (eq. 8.11) was fitted to every pixel and channel ({r['fits']} fits in "
            f"{r['lm_seconds']:.1f} s by the batched Levenberg–Marquardt solver), the per-image histogram-"
            f"matching polynomials of PLM (Alg. 4, degree {st['degree']}) were fitted, and PLM-C clustered the pixels "
            f"(Jeffrey-divergence image subset, Alg. 5; K-means) into one index image per view with a lobe per "
            f"cluster. Both were then refined jointly ({st['refine']} rounds: lobes refitted through the "
            f"inverted mappings ({_DOMAIN_WORDS.get(st.get('refine_domain', 'linear'), st.get('refine_domain'))}), "
            f"PLM-C pixels moved to the nearest modelled cluster, mappings refitted"
            f"{'; at the end each image keeps the better of Alg. 4 and the regression mapping' if st['mapping'] == 'best' else ''}"
            f"). The best any per-image mapping of PLM's lobes could reach is "
            f"MAE {r['mae_bound']:.4f} (per-level medians), beside PLM's {r['mae']:.4f}. MAE is eq. 8.15 on 8-bit sRGB images (as Table 8.1); compression is the raw 8-bit size "
            f"over the model's size on disk at the same resolution.")
        section.table([["LM", f"{r['mae_lm']:.4f}", "-"],
                       ["PLM", f"{r['mae']:.4f}", f"{r['compression']:.1f}"],
                       ["PLM-C", f"{rc['mae']:.4f}", f"{rc['compression']:.1f}"]],
                      ["model", "MAE (eq. 8.15)", "compression"])
        section.image("mae-curves", curve_plot({"LM": r["mae_lm_curve"], "PLM": r["mae_curve"],
                                                "PLM-C": rc["mae_curve"]}),
                      "MAE per reflectance field (fig. 8.5): LM blue, PLM red, PLM-C orange")
        m_plm, m_plmc = r["model"], rc["model"]
        rows = []
        lights = ds.lights.angles_deg
        for k, vi in enumerate([0, len(views) - 1]):
            v = views[vi]
            li = int(np.argmax(lights[:, 0])) if k else int(np.argmin(np.abs(lights[:, 0] - 30)))
            orig = ds.read_image(v, li)
            lm = r_lm["model"].image(vi, li)
            rows.append(np.concatenate([to_srgb8(x) for x in (orig, lm, m_plm.image(vi, li), m_plmc.image(vi, li))],
                                       axis=1))
        strip = np.concatenate(rows, axis=0)
        scale = max(1, 256 // ds.height)
        strip = np.repeat(np.repeat(strip, scale, 0), scale, 1)
        section.image("original-vs-models", strip, "original | LM | PLM | PLM-C, for two (view, light) pairs")
    section.figure("mae_lm", round(r["mae_lm"], 5))
    section.figure("mae_plm", round(r["mae"], 5))
    section.figure("mae_plmc", round(rc["mae"], 5))
    section.figure("mae_plm_bound", round(r["mae_bound"], 5))
    section.figure("compression_plm", round(r["compression"], 2))
    section.figure("compression_plmc", round(rc["compression"], 2))
    section.figure("lm_fits_per_s", round(r["fits"] / max(r["lm_seconds"], 1e-9)))
    ctx.state["reflectance_models"] = {"plm": r["path"], "plmc": rc["path"]}
