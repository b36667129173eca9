"""``btfstudio rangemap DATASET``: normal map, albedo and range map of one view (photometric stereo).

Stores the derived products ``normal_map``, ``albedo`` and ``range_map`` in the dataset (a new version
each run, with provenance) and prints the errors against ground truth when the dataset has one. The flags
are the fields of :class:`btfstudio.core.rangemap.options.RangeMapOptions`; ``--sfs θ,φ`` runs shape from
shading on the single image lit from the nearest light instead.
"""
from __future__ import annotations

import json

from . import _options as O
from ..core.rangemap.options import METHODS  # noqa: F401  (the integrators, without importing numba)


def register(sub):
    from ..core.rangemap.options import RangeMapOptions
    p = sub.add_parser("rangemap", help="normal, albedo and range map of one view by photometric stereo",
                       description="Photometric stereo on one view's reflectance field, then normal "
                                   "integration; results are stored in the dataset as derived products.")
    p.add_argument("dataset", help="dataset folder")
    O.add_options(p, RangeMapOptions)
    p.add_argument("--sfs", metavar="θ,φ", default=None,
                   help="shape from shading from the single image lit from the nearest light to θ,φ "
                        "(thesis Alg. 2) instead of photometric stereo")
    p.add_argument("--no-save", action="store_true", help="compute and report only, store nothing")
    from ._quality import add_quality
    add_quality(p, "rangemap")
    O.add_quiet(p)
    O.add_json(p)
    p.set_defaults(func=run)


def run(args):
    import warnings

    from ..core.errors import NumericalWarning
    from ..core.rangemap import range_map_from_dataset, sfs_from_dataset
    from ..core.rangemap.options import RangeMapOptions
    from ._quality import apply_quality
    quality = apply_quality(args, "rangemap")
    o = O.options_from_args(RangeMapOptions, args, **(quality or {}).get("not_flags", {}))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumericalWarning)   # reported in the result instead
        if args.sfs:
            res = sfs_from_dataset(args.dataset, view=o.view, light=O.angles(args.sfs, "--sfs"), lam=o.lam,
                                   max_iter=o.sfs_max_iter, save=not args.no_save, progress=O.progress_for(args, "sfs"))
        else:
            res = range_map_from_dataset(args.dataset, options=o, save=not args.no_save,
                                         progress=O.progress_for(args, "rangemap"))
    out = res.summary()
    out["dataset"] = str(args.dataset)
    if quality:
        out["quality"] = quality
    if not args.json:
        for k, v in out.items():
            print(f"{k}: {json.dumps(v, default=str) if isinstance(v, (list, dict)) else v}")
    return out
