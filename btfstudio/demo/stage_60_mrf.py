"""Demo stage: the probabilistic BTF model (issues 9 and 19, thesis ch. 7) on the demo dataset.

Fits the multiscale 2D CAR model (K-L colour decorrelation, Gaussian–Laplacian pyramid, one 2D CAR
per plane and level, support set chosen by D_j) to every subspace of the demo dataset through
:func:`btfstudio.core.models.mrf.model.fit_btf_model`, which segments the dataset and estimates its range map
first when the earlier stages did not. The report shows, for a few (view, light) pairs, the measured
image beside the synthesis without and with range-map relighting (bump filter) and an enlarged
synthesis; the model size and compression against the 8-bit raw data; the subspaces with their
chosen neighbourhoods; and the texture similarity of each synthesis to its measured image (statistics,
no pixel correspondence), beside the similarity of the same measured image to another material's
synthesis (a wrong texture) as the baseline, with the per-term scores of the measure (second-order and
Portilla–Simoncelli-style higher-order statistics). Issue 19's checks are shown too: the negative pixels of
every synthesis (none: the marginals are matched), the histogram distance to the measured image, and per
subspace whether the MRF keeps the spectral peaks and orientation or the subspace is tiled, and why.
"""
from __future__ import annotations

TITLE = "Probabilistic BTF model: multiscale 2D CAR synthesis with range-map relighting"
REQUIRES = ("dataset",)

#: (view index, light index) candidates shown; pairs beyond the dataset's sampling are skipped
PAIRS_DEG = [((0.0, 0.0), (45.0, 0.0)), ((30.0, 90.0), (60.0, 180.0)), ((60.0, 0.0), (30.0, 270.0))]


def _tiles_text(model) -> str:
    """'T seamless range-map tiles of t²' (the model keeps only tiles of its range map)."""
    tiles = getattr(model, "range_tiles", None)
    if tiles is None:
        return "no range map (no relighting)"
    tiles = tiles if tiles.ndim == 3 else tiles[None]
    return f"{len(tiles)} seamless range-map tile(s) of {tiles.shape[1]}²"


def _nearest(sampling, theta, phi):
    import numpy as np
    from ..core.geometry import sph_to_vec_deg
    return int(np.argmax(sampling.vectors @ sph_to_vec_deg(theta, phi)))


def run(ctx, section):
    import time
    import warnings

    import numpy as np

    from ..core import materials
    from ..core.errors import NumericalWarning
    from ..core.models.mrf.model import fit_btf_model
    from ..core.models.mrf.subspace import fit_subspace
    from ..core.store import open_dataset
    from ..core.models.mrf.marginals import histogram_distance
    from ..core.models.texsim import HIGHER_ORDER_GROUPS, SECOND_ORDER_GROUPS, texture_scores, texture_similarity

    n_levels = 2 if ctx.quick else "auto"
    orders = (1, 2, 3) if ctx.quick else tuple(range(1, 9))
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", NumericalWarning)
        model = fit_btf_model(ctx.state["dataset"], "car2d", n_levels=n_levels, orders=orders, seed=ctx.seed)
    t_fit = time.perf_counter() - t0
    a = model.attrs
    section.text(f"2D CAR model fitted to {model.n_subspaces} subspaces (segmentation v{a['segmentation_version']}, "
                 f"range map v{a.get('range_map_version')}): K-L colour decorrelation, Gaussian–Laplacian pyramid "
                 f"({n_levels} levels; per subspace {a.get('levels')}), one 2D CAR per decorrelated plane and "
                 f"level with the causal neighbourhood chosen among orders {list(orders)} by the posterior "
                 f"statistic D_j among the stable candidates, every plane matched to the original's marginal. "
                 f"Stored as {model.path.parent.name} v{int(model.path.name)}: only parameters, the cluster "
                 f"index and {_tiles_text(model)}.")
    notes = [str(w.message) for w in caught]
    if notes:
        section.text("Numerical notes (reported by the fit, never silent): " + "; ".join(sorted(set(notes))))

    with open_dataset(ctx.state["dataset"]) as ds:
        H, W = ds.height, ds.width
        # texture statistics over as many pyramid levels as keep a 7×7 autocorrelation window inside
        # the coarsest band (4 from 64² up)
        sim_levels = int(np.clip(np.log2(min(H, W)) - 3, 1, 4))

        def similarity(x, y):
            return texture_similarity(x, y, n_levels=sim_levels)
        rows, sims, shown = [], [], []
        negatives, hdists, scores = 0, [], []
        pairs = []
        for vdeg, ldeg in PAIRS_DEG:
            v, l = _nearest(ds.views, *vdeg), _nearest(ds.lights, *ldeg)
            if (v, l) not in pairs:
                pairs.append((v, l))
        # the wrong-texture baseline: a 2D CAR synthesis of another preset at the same size
        other = "wood" if ctx.state.get("preset") != "wood" else "fabric"
        oimg = materials.render_image(materials.make_material(other, max(H, 32), ctx.seed), 45.0, 0.0, 0.0, 0.0)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", NumericalWarning)
            osyn = np.maximum(fit_subspace(oimg, "car2d", n_levels, orders=orders, seed=ctx.seed)
                              .synthesize((H, W), seed=ctx.seed + 1), 0)
        for v, l in pairs:
            tv, pv = (float(x) for x in ds.views.angles_deg[v])
            tl, pl = (float(x) for x in ds.lights.angles_deg[l])
            orig = ds.read_image(v, l)
            plain = model.render(tl, pl, tv, pv, (H, W), seed=ctx.seed + 1, relight="none")
            bump = model.render(tl, pl, tv, pv, (H, W), seed=ctx.seed + 1, relight="bump")
            big = model.render(tl, pl, tv, pv, (2 * H, 2 * W), seed=ctx.seed + 2, relight="bump")
            s_plain, s_bump = similarity(orig, plain), similarity(orig, bump)
            s_wrong = similarity(orig, osyn)
            negatives += int((plain < 0).sum() + (bump < 0).sum() + (big < 0).sum())
            hdists.append(histogram_distance(orig, plain))
            scores.append(texture_scores(orig, bump, n_levels=sim_levels))
            sims.append((s_plain, s_bump, s_wrong))
            subs = model.subspace_weights((tv, pv), (tl, pl))
            rows.append([f"v{v} (θ {tv:.0f}°, φ {pv:.0f}°)", f"l{l} (θ {tl:.0f}°, φ {pl:.0f}°)",
                         ", ".join(f"{k}:{w:.2f}" for k, w in sorted(subs.items())),
                         f"{s_plain:.3f}", f"{s_bump:.3f}", f"{s_wrong:.3f}"])
            gap = np.ones((H, 2, 3)) * float(np.mean(orig))
            strip = np.concatenate([orig, gap, plain, gap, bump], axis=1)
            exposure = 0.5 / max(float(np.percentile(orig, 99)), 1e-6)
            section.image(f"pair v{v} l{l}", strip, exposure=exposure, width=3 * 160,
                          caption=f"view θ {tv:.0f}° φ {pv:.0f}°, light θ {tl:.0f}° φ {pl:.0f}°: measured | "
                                  f"synthesis without relighting | with the bump filter of the range map")
            shown.append((v, l, big, exposure))
        v, l, big, exposure = shown[0]
        section.image("enlarged", big, exposure=exposure, width=320,
                      caption=f"synthesis at {2 * H}×{2 * W} (twice the measured size; any size works), "
                              f"v{v} l{l}, bump relighting")
    section.table(rows, ["view", "light", "subspace weights", "similarity (no relight)", "similarity (bump)",
                         f"similarity to a {other} synthesis (wrong texture)"])
    sub_rows = []
    for k, s in enumerate(model.subspaces):
        etas = "/".join(str(getattr(m, "eta", len(getattr(m, "a", [])))) for m in s.levels[0]) if s.levels else "tiled"
        sub_rows.append([k, s.kind, f"{s.n_levels}", etas, s.n_parameters(), "yes" if s.regularised else "no"])
    section.table(sub_rows, ["subspace", "model", "levels", "η per plane (finest level)", "parameters",
                             "regularised"])
    section.text("What represents each subspace (issue 19: the structure check of the fit; a subspace whose "
                 "spectral peaks or orientation no MRF keeps is tiled instead): " + "; ".join(model.describe()))
    groups = list(SECOND_ORDER_GROUPS) + list(HIGHER_ORDER_GROUPS)
    section.table([[g, "higher order" if g in HIGHER_ORDER_GROUPS else "second order"]
                   + [f"{sc.get(g, float('nan')):.3f}" for sc in scores] for g in groups],
                  ["term", "kind"] + [f"distance, pair {k + 1} (bump)" for k in range(len(scores))])
    sims = np.array(sims)
    section.figure("subspaces", model.n_subspaces)
    section.figure("model_bytes", int(a["model_bytes"]))
    section.figure("raw_bytes_8bit", int(a["raw_bytes_8bit"]))
    section.figure("compression", round(float(a["compression"]), 1))
    section.figure("parameters", int(sum(s.n_parameters() for s in model.subspaces)))
    section.figure("fit_seconds", round(t_fit, 3))
    section.figure("similarity_no_relight", round(float(sims[:, 0].mean()), 4))
    section.figure("similarity_bump", round(float(sims[:, 1].mean()), 4))
    section.figure("similarity_wrong_texture", round(float(sims[:, 2].mean()), 4))
    section.figure("ranked_right", bool(np.all(sims[:, :2].max(axis=1) > sims[:, 2])))
    section.figure("regularised_subspaces", int(sum(s.regularised for s in model.subspaces)))
    section.figure("tiled_subspaces", list(a.get("tiled", [])))
    section.figure("negative_pixels", int(negatives))
    section.figure("histogram_distance", round(float(np.mean(hdists)), 4))
    ctx.state["mrf_model"] = str(model.path)
