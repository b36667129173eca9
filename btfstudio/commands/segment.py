"""``btfstudio segment DATASET``: cluster the images into BTF subspaces (thesis ch. 6).

Stores a new version of the derived product ``segmentation`` in the dataset and prints the chosen
number of clusters, both dimensionality estimates (PCA energy, splitting), the cluster sizes and the
representatives. The flags are the fields of :class:`btfstudio.core.segment.options.SegmentOptions`.
"""
from __future__ import annotations

import json
import sys

from . import _options as O


def register(sub):
    from ..core.segment.options import SegmentOptions
    p = sub.add_parser("segment", help="segment a dataset's images into subspaces (Lab histograms, K-means)")
    p.add_argument("dataset", help="dataset folder")
    O.add_options(p, SegmentOptions)
    p.add_argument("--dry-run", action="store_true", help="do not store the result")
    from ._quality import add_quality
    add_quality(p, "segment")
    from .batch import add_scheduler_flag
    add_scheduler_flag(p)
    O.add_quiet(p)
    O.add_json(p)
    p.set_defaults(func=run)


def run(args):
    from ..core.segment import segment_dataset
    from ..core.segment.options import SegmentOptions
    from ..core.store import open_dataset
    from ._quality import apply_quality
    quality = apply_quality(args, "segment")
    options = O.options_from_args(SegmentOptions, args, **(quality or {}).get("not_flags", {}))
    if getattr(args, "scheduler", None):
        out = _segment_on_cluster(args, options)
    else:
        with open_dataset(args.dataset, "r" if args.dry_run else "a") as ds:
            seg, derived = segment_dataset(ds, options=options, save=not args.dry_run,
                                           progress=O.progress_for(args, "segment"))
        out = _summary(args, seg, derived)
    if quality:
        out["quality"] = quality
    return out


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


#: the SegmentOptions fields a batch segment stage takes (the features cache is the batch's own parts)
_BATCH_FIELDS = ("clusters", "bins", "ranges", "window", "step", "scale", "pca_window", "energy", "eigen_power",
                 "auto_method", "k_min", "k_max", "max_size", "variance_fraction", "seed", "n_init", "max_iter",
                 "mask")


def _segment_on_cluster(args, options):
    """``--scheduler``: features as batch tasks (one per view's reflectance field), then the clustering
    task; stores the same segmentation as without the flag."""
    from ..core.errors import InputError
    from ..core.options import as_dict
    from ..core.segment import load_segmentation
    from ..core.store import open_dataset
    from .batch import run_single_stage
    if args.dry_run:
        raise InputError("--dry-run", "no --dry-run with --scheduler (batch tasks store their result)", "both")
    opts = {k: v for k, v in as_dict(options).items() if k in _BATCH_FIELDS}
    opts["ranges"] = [list(r) for r in opts["ranges"]]
    if opts["window"] is not None:
        opts["window"] = list(opts["window"])
    ds = open_dataset(args.dataset)
    work = ds.path / "derived" / ".batch-segment"
    report, part = run_single_stage({"name": "dataset", "dataset": str(ds.path)}, "segment", opts, args.scheduler,
                                    work, result="cluster", quiet=args.json or args.quiet)
    with open_dataset(args.dataset) as ds:
        seg, derived = load_segmentation(ds, part["version"])
    out = _summary(args, seg, derived)
    out.update(scheduler=report["scheduler"], workers=report["workers"], tasks=report["tasks"])
    return out
