"""Demo stage: segment the demo dataset into subspaces (thesis ch. 6) and show the cluster index."""
from __future__ import annotations

TITLE = "Segmentation into subspaces (cluster index, representatives)"
REQUIRES = ("dataset",)


def run(ctx, section):
    import numpy as np
    from ..core import segment as S
    from ..core.store import open_dataset

    path = ctx.state["dataset"]
    with open_dataset(path, "a") as ds:
        pca_window = min(20, ds.height, ds.width)
        seg, derived = S.segment_dataset(ds, "auto", pca_window=pca_window, seed=ctx.seed,
                                         n_init=2 if ctx.quick else 4)
        st = seg.statistics()
        section.text(f"{ds.n_views} views × {ds.n_lights} lights of {ds.height}² were described by CIE Lab "
                     f"cumulative histograms ({seg.features.shape[1]} values each) and clustered by K-means. "
                     f"Dimensionality: PCA energy (F = {seg.params['energy']}) gives D = {seg.clusters_pca}, "
                     f"splitting the cluster of largest inner variance gives D = {seg.clusters_split}; "
                     f"the segmentation uses {seg.n_clusters} clusters (stored as segmentation "
                     f"v{derived.version}).")
        cell = max(2, 240 // max(ds.n_views, ds.n_lights))
        section.image("cluster-index", S.index_image(seg.index, cell, grid=cell >= 6),
                      f"cluster index: lights down, views across ({seg.n_clusters} clusters; thesis fig. 6.2)")
        section.image("representatives", S.representative_montage(ds, seg, columns=8),
                      "representative of each cluster (nearest its centre), framed in its cluster colour")
        rows = []
        for c in range(seg.n_clusters):
            v, l = (int(x) for x in seg.representatives[c])
            tv, pv = ds.views.angles_deg[v]
            tl, pl = ds.lights.angles_deg[l]
            rows.append([c, int(st["size"][c]), f"{st['inner_variance'][c]:.2f}",
                         f"v{v} (θ {tv:.0f}°, φ {pv:.0f}°) / l{l} (θ {tl:.0f}°, φ {pl:.0f}°)",
                         " ".join(f"{x:.1f}" for x in st["mean_lab"][c])])
        section.table(rows, ["cluster", "images", "inner variance J_k", "representative", "mean L*a*b*"])
        truth = None
        if "segmentation_truth" in ds.derived_names():
            from sklearn.metrics import adjusted_rand_score
            truth = ds.load_derived("segmentation_truth")["groups"]
            section.figure("ari_vs_truth", round(float(adjusted_rand_score(truth.ravel(), seg.labels)), 4))
    section.figure("clusters", seg.n_clusters)
    section.figure("clusters_pca", seg.clusters_pca)
    section.figure("clusters_split", seg.clusters_split)
    section.figure("seconds_features", seg.attrs["seconds_features"])
    section.figure("seconds_clustering", seg.attrs["seconds_clustering"])
    section.figure("largest_cluster_fraction", round(float(np.max(st["size"]) / st["size"].sum()), 3))
    ctx.state["segmentation"] = {"dataset": str(path), "version": int(derived.version)}
