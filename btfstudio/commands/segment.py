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
    with open_dataset(args.dataset, "r" if args.dry_run else "a") as ds:
        seg, derived = segment_dataset(ds, options=options, save=not args.dry_run,
                                       progress=O.progress_for(args, "segment"))
    out = {"dataset": str(args.dataset), "version": None if derived is None else derived.version,
           "path": None if derived is None else str(derived.path)}
    out.update(seg.summary())
    if quality:
        out["quality"] = quality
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
