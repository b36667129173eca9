"""``btfstudio truth attach DATASET --normals FILE [--depth FILE] [--mask FILE]``: ground truth from files.

Stores the files as the dataset's ``ground_truth`` product (and ``mask``), which ``btfstudio rangemap``
compares its normals and heights with (inside the mask). See :mod:`btfstudio.core.truth`.
"""
from __future__ import annotations


def register(sub):
    from ..cli import add_json_flag
    p = sub.add_parser("truth", help="attach ground-truth normals, heights or a mask from files to a dataset")
    verbs = p.add_subparsers(dest="verb", metavar="VERB", required=True)
    a = verbs.add_parser("attach", help="store normals/depth/mask files as the dataset's ground truth",
                         description="Store ground-truth files in a dataset: normals (npy, mat such as DiLiGenT's "
                                     "Normal_gt.mat, DiLiGenT's normal.txt, or a normal-map image), depth/height "
                                     "(npy, mat, txt, 16-bit/float image) and an object mask. Normals are in the "
                                     "sample frame: x right, y up, z towards the viewer.")
    a.add_argument("dataset", help="dataset folder")
    a.add_argument("--normals", help="ground-truth normal map file")
    a.add_argument("--depth", help="ground-truth height map file (pixel units along +z)")
    a.add_argument("--depth-scale", type=float, default=1.0,
                   help="multiply the depth file by this (-1 for camera distances; default 1)")
    a.add_argument("--mask", help="object mask file (image, non-zero inside, or .npy)")
    a.add_argument("--replace", action="store_true",
                   help="drop the arrays of the previous ground truth instead of keeping those not given")
    add_json_flag(a)
    a.set_defaults(func=run)


def run(args):
    from ..core.truth import attach_truth
    res = attach_truth(args.dataset, normals=args.normals, depth=args.depth, mask=args.mask,
                       depth_scale=args.depth_scale, replace=args.replace)
    if not args.json:
        for k in ("ground_truth", "mask"):
            if k in res:
                print(f"{k} v{res[k]['version']}: {res[k]['path']}")
    return res
