"""``btfstudio segment DATASET``: cluster the images into BTF subspaces (thesis ch. 6).

Stores a new version of the derived product ``segmentation`` in the dataset and prints the chosen
number of clusters, both dimensionality estimates (PCA energy, splitting), the cluster sizes and the
representatives.
"""
from __future__ import annotations

import json
import sys

from ..core.errors import InputError


def _clusters(s: str):
    if s == "auto":
        return "auto"
    try:
        k = int(s)
    except ValueError:
        raise InputError("--clusters", "'auto' or a positive integer", repr(s)) from None
    if k < 1:
        raise InputError("--clusters", "'auto' or a positive integer", repr(s))
    return k


def _window(s: str | None):
    if s is None:
        return None
    try:
        w = tuple(int(x) for x in s.split(","))
    except ValueError:
        raise InputError("--window", "Y0,Y1,X0,X1 (integers)", repr(s)) from None
    if len(w) != 4:
        raise InputError("--window", "Y0,Y1,X0,X1 (four integers)", repr(s))
    return w


def register(sub):
    from ..cli import add_json_flag
    p = sub.add_parser("segment", help="segment a dataset's images into subspaces (Lab histograms, K-means)")
    p.add_argument("dataset", help="dataset folder")
    p.add_argument("--clusters", default="auto",
                   help="'auto' (D from --auto-method) or a number of clusters (default auto)")
    p.add_argument("--auto-method", choices=("split", "pca"), default="split",
                   help="which dimensionality estimate 'auto' uses (both are reported; default split)")
    p.add_argument("--bins", type=int, default=256, help="histogram bins per Lab channel (default 256 -> 768 values)")
    p.add_argument("--window", default=None, help="histogram window Y0,Y1,X0,X1 (default: whole image)")
    p.add_argument("--step", type=int, default=1, help="pixel stride of the histograms (default 1)")
    p.add_argument("--scale", default="auto", help="exposure factor before Lab, or 'auto' (default)")
    p.add_argument("--energy", type=float, default=0.9, help="PCA energy fraction F of eq. 6.6 (default 0.9)")
    p.add_argument("--eigen-power", type=float, default=1.0,
                   help="power of the eigenvalues summed in eq. 6.6 (1 = variance, 2 = squared; default 1)")
    p.add_argument("--pca-window", type=int, default=20, help="side of the raw-pixel PCA window (default 20)")
    p.add_argument("--k-min", type=int, default=1, help="clusters the splitting starts from (default 1)")
    p.add_argument("--k-max", type=int, default=20, help="most clusters (default 20, as the thesis)")
    p.add_argument("--max-size", type=int, default=None, help="splitting stops when every cluster has ≤ this many images")
    p.add_argument("--variance-fraction", type=float, default=0.05,
                   help="splitting stops when every J_k ≤ this × J of all data (default 0.05)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--n-init", type=int, default=4, help="K-means restarts (default 4)")
    p.add_argument("--no-cache", action="store_true",
                   help="recompute the features even when an earlier pass with the same settings is cached")
    p.add_argument("--mask", default="dataset",
                   help="pixels counted in the histograms: 'dataset' (default: the dataset's stored mask, if any), "
                        "'none' or a mask file (image, non-zero inside, or .npy)")
    p.add_argument("--dry-run", action="store_true", help="do not store the result")
    from .batch import add_scheduler_flag
    add_scheduler_flag(p)
    add_json_flag(p)
    p.set_defaults(func=run)


def run(args):
    from ..core.progress import terminal_progress
    from ..core.segment import segment_dataset
    from ..core.store import open_dataset
    clusters = _clusters(args.clusters)
    window = _window(args.window)
    if args.scale == "auto":
        scale = "auto"
    else:
        try:
            scale = float(args.scale)
        except ValueError:
            raise InputError("--scale", "'auto' or a number", repr(args.scale)) from None
    if args.scheduler:
        return _segment_on_cluster(args, clusters, window, scale)
    with open_dataset(args.dataset, "r" if args.dry_run else "a") as ds:
        seg, derived = segment_dataset(
            ds, clusters, bins=args.bins, window=window, step=args.step, scale=scale, pca_window=args.pca_window,
            save=not args.dry_run, cache=not args.no_cache, progress=terminal_progress("segment", quiet=args.json),
            energy=args.energy, eigen_power=args.eigen_power, auto_method=args.auto_method, k_min=args.k_min,
            k_max=args.k_max, max_size=args.max_size, variance_fraction=args.variance_fraction, seed=args.seed,
            n_init=args.n_init, mask=args.mask)
    return _summary(args, seg, derived)


def _summary(args, seg, derived):
    out = {"dataset": str(args.dataset), "version": None if derived is None else derived.version,
           "path": None if derived is None else str(derived.path)}
    out.update(seg.summary())
    out["seconds_features"] = seg.attrs.get("seconds_features")
    out["seconds_clustering"] = seg.attrs.get("seconds_clustering")
    out["features_cached"] = seg.attrs.get("features_cached")
    out["features_resumed_from_view"] = seg.attrs.get("features_resumed_from_view")
    if not args.json:
        print(f"segmentation v{out['version']}: {out['clusters']} clusters "
              f"(PCA estimate {out['clusters_pca']}, splitting estimate {out['clusters_split']})")
        print("sizes: " + json.dumps(out["sizes"]))
        print("representatives (view, light): " + json.dumps(out["representatives"]))
        if derived is not None:
            print(f"stored in {derived.path}", file=sys.stderr)
    return out


def _segment_on_cluster(args, clusters, window, scale):
    """``--scheduler``: features as batch tasks (one per view's reflectance field), then the clustering
    task; stores the same segmentation as without the flag."""
    from ..core.segment import load_segmentation
    from ..core.store import open_dataset
    from .batch import run_single_stage
    if args.dry_run:
        raise InputError("--dry-run", "no --dry-run with --scheduler (batch tasks store their result)", "both")
    opts = {"clusters": clusters, "bins": args.bins, "window": list(window) if window else None, "step": args.step,
            "scale": scale, "pca_window": args.pca_window, "energy": args.energy, "eigen_power": args.eigen_power,
            "auto_method": args.auto_method, "k_min": args.k_min, "k_max": args.k_max, "max_size": args.max_size,
            "variance_fraction": args.variance_fraction, "seed": args.seed, "n_init": args.n_init, "mask": args.mask}
    ds = open_dataset(args.dataset)
    work = ds.path / "derived" / ".batch-segment"
    report, part = run_single_stage({"name": "dataset", "dataset": str(ds.path)}, "segment", opts, args.scheduler,
                                    work, result="cluster", quiet=args.json)
    with open_dataset(args.dataset) as ds:
        seg, derived = load_segmentation(ds, part["version"])
    out = _summary(args, seg, derived)
    out.update(scheduler=report["scheduler"], workers=report["workers"], tasks=report["tasks"])
    return out
