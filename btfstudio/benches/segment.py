"""``btfstudio bench segment``: segment 81 × 81 images of 256² (thesis ch. 6) against the 30 s target.

The images come from :class:`btfstudio.core.segment.synth.GroupBTF` (procedural appearance groups by
light-elevation ring with elevation shading, a specular lobe and sensor noise), generated one
reflectance field at a time in memory. ``seconds`` times the segmentation itself: the Lab cumulative
histogram features of every image, the PCA estimate (eq. 6.6), the splitting estimate (6.2) and the
final K-means; the image generation is timed apart and excluded (``seconds_generation_excluded``),
as are the one-off Numba cache load and scikit-learn import (``seconds_warmup_excluded``). With
``--dataset PATH`` a dataset on disk is segmented instead and ``seconds`` includes reading it.

The baseline, measured in the same run, is the plain numpy feature definition
(:func:`~btfstudio.core.segment.lab_cumulative_histograms_reference`) on a subset of the images,
extrapolated to all of them, plus the same clustering (``baseline_seconds``; ``speedup`` = baseline_seconds /
seconds); the agreement of the fast kernel with it is reported too.

``cpu_seconds`` is the process CPU time (all threads) of the timed part: on the shared 2-core
machine the wall time follows the load average, the CPU time much less.
"""
from __future__ import annotations

import time

import numpy as np

STAGE = "segment"
HELP = "segment 6561 images of 256² (features + dimensionality + K-means) against the 30 s target"


def add_arguments(p):
    p.add_argument("--directions", default="bonn81", help="view and light sampling (default bonn81: 6561 images)")
    p.add_argument("--size", type=int, default=256, help="image side (default 256)")
    p.add_argument("--groups", type=int, default=6, help="appearance groups of the generated BTF")
    p.add_argument("--clusters", default="auto", help="'auto' or a number of clusters")
    p.add_argument("--bins", type=int, default=256)
    p.add_argument("--step", type=int, default=1, help="pixel stride of the histograms")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--baseline-images", type=int, default=81,
                   help="images the numpy baseline is timed on (extrapolated to all)")
    p.add_argument("--dataset", default=None, help="segment this dataset instead of generated images")


def run(args) -> dict:
    from sklearn.metrics import adjusted_rand_score
    from ..core import segment as S
    from ..core.geometry import sampling
    from ..core.segment.synth import GroupBTF

    from ._common import speedup
    clusters = args.clusters if args.clusters == "auto" else int(args.clusters)
    # one-off costs outside the timing (reported): Numba cache load, scikit-learn import
    tw = time.perf_counter()
    S.lab_cumulative_histograms(np.zeros((1, 8, 8, 3), np.float32))
    S.kmeans(np.random.default_rng(0).random((16, 4)), 2)
    t_warm = time.perf_counter() - tw
    truth = None
    gen_s = gen_cpu = 0.0
    if args.dataset:
        from ..core.store import open_dataset
        ds = open_dataset(args.dataset)
        t0, c0 = time.perf_counter(), time.process_time()
        df = S.dataset_features(ds, bins=args.bins, step=args.step)
        t_feat = time.perf_counter() - t0
        cpu_feat = time.process_time() - c0
        shape, size = df.shape, (ds.height, ds.width)
        sample = np.stack([ds.read_image(0, l) for l in range(min(args.baseline_images, ds.n_lights))])
        source = f"dataset {args.dataset}"
    else:
        samp = sampling(args.directions)
        gen = GroupBTF(samp, samp, args.size, n_groups=args.groups, assignment="light-rings",
                       shading=0.35, specular=0.4, noise=0.01, seed=args.seed)
        truth = gen.groups.ravel()
        shape, size = gen.shape, (args.size, args.size)

        class Timed:
            def __iter__(self):
                nonlocal gen_s
                nonlocal gen_cpu
                for v in range(shape[0]):
                    t, c = time.perf_counter(), time.process_time()
                    f = gen.field(v)
                    gen_s += time.perf_counter() - t
                    gen_cpu += time.process_time() - c
                    yield f
        t0, c0 = time.perf_counter(), time.process_time()
        df = S.features_from_fields(Timed(), shape, bins=args.bins, step=args.step, pca_window=20)
        t_feat = time.perf_counter() - t0 - gen_s
        cpu_feat = time.process_time() - c0 - gen_cpu
        sample = gen.field(0)[:args.baseline_images]
        source = (f"generated in memory: GroupBTF({args.directions} x {args.directions}, {args.size}², "
                  f"{args.groups} groups by light-elevation ring, shading, specular, noise)")
    t1, c1 = time.perf_counter(), time.process_time()
    seg = S.segment(df.features, shape, clusters, patches=df.patches, mean_lab=df.mean_lab, seed=args.seed)
    t_clu = time.perf_counter() - t1
    cpu_clu = time.process_time() - c1
    n_img = shape[0] * shape[1]

    # baseline: the plain numpy definition, timed on a subset and extrapolated
    tb = time.perf_counter()
    ref = S.lab_cumulative_histograms_reference(sample, args.bins, step=args.step, scale=df.spec.scale)
    t_ref = time.perf_counter() - tb
    fast = S.lab_cumulative_histograms(sample, args.bins, step=args.step, scale=df.spec.scale)
    base_feat = t_ref / len(sample) * n_img
    out = {
        "images": int(n_img),
        "image_size": [int(size[0]), int(size[1])],
        "seconds": round(t_feat + t_clu, 3),
        "clusters_pca": int(seg.clusters_pca),
        "clusters_split": int(seg.clusters_split),
        "clusters": int(seg.n_clusters),
        "seconds_features": round(t_feat, 3),
        "seconds_clustering": round(t_clu, 3),
        "cpu_seconds": round(cpu_feat + cpu_clu, 3),
        "seconds_generation_excluded": round(gen_s, 3),
        "seconds_warmup_excluded": round(t_warm, 3),
        "target_seconds": 30.0,
        "meets_target": bool(t_feat + t_clu <= 30.0),
        "baseline": "numpy reference features (colour.linear_rgb_to_lab + bincount), "
                    f"timed on {len(sample)} images and extrapolated, + the same clustering",
        "baseline_seconds": round(base_feat + t_clu, 3),
        "speedup_features": round(base_feat / max(t_feat, 1e-9), 2),
        "speedup": speedup(base_feat + t_clu, t_feat + t_clu),
        "kernel_vs_reference_max_abs": float(np.abs(fast - ref).max()),
        "source": source,
    }
    if truth is not None:
        out["ari_vs_truth"] = round(float(adjusted_rand_score(truth, seg.labels)), 4)
        out["true_groups"] = int(len(np.unique(truth)))
    return out
