"""``btfstudio export DATASET --format {utia,ubo2003,ubo2014} --out DST``: write a dataset in an exchange format."""
from __future__ import annotations

from . import _options as O


def register(sub):
    p = sub.add_parser("export", help="export a dataset as a UTIA folder, UBO2003 zip, UBO2014 .btf file or "
                                      "DiLiGenT photometric-stereo folder",
                       description="Write a dataset (or some of its views and lights) in an exchange format. "
                                   "The output is built under a temporary name and renamed at the end.")
    p.add_argument("dataset", help="dataset folder")
    p.add_argument("--format", required=True, choices=("utia", "ubo2003", "ubo2014", "diligent"))
    p.add_argument("--out", required=True, help="folder (utia, diligent), .zip (ubo2003) or .btf (ubo2014) to write")
    p.add_argument("--views", help="view indices to export, e.g. 0,2,5-9 (default: all)")
    p.add_argument("--lights", help="light indices to export (default: all)")
    p.add_argument("--exposure", type=float, default=1.0, help="scale before 8-bit encoding (utia png, ubo2003)")
    p.add_argument("--encoding", choices=("png", "exr"), help="utia: 8-bit sRGB PNG or half-float EXR "
                   "(default: what the dataset was imported from, else png)")
    p.add_argument("--overwrite", action="store_true", help="utia: replace an existing folder")
    p.add_argument("--jpeg-quality", type=int, default=95, help="ubo2003: JPEG quality 1..100")
    p.add_argument("--folder", default="", help="ubo2003: folder inside the zip for the entries")
    p.add_argument("--layout", choices=("dfmf", "bdi"), default="dfmf", help="ubo2014: factorised or raw ABRDFs")
    p.add_argument("--components", type=int, help="ubo2014 dfmf: components per channel (default: full rank, at most 128)")
    p.add_argument("--colour-model", type=int, choices=(0, 1), default=0, help="ubo2014 dfmf: 0 RGB, 1 YUV")
    p.add_argument("--scalar-bytes", type=int, choices=(2, 4), default=2, help="ubo2014 dfmf: half or float32")
    p.add_argument("--seed", type=int, default=0, help="ubo2014 dfmf: seed of the randomised SVD; diligent: seed "
                   "of --intensities random")
    p.add_argument("--view", default="0,0", metavar="θ,φ",
                   help="diligent: the view exported, the dataset's nearest to θ,φ in degrees (default 0,0)")
    p.add_argument("--intensities", choices=("unit", "random"), default="unit",
                   help="diligent: light intensities multiplied into the images and written to "
                        "light_intensities.txt (random: 0.5..1.5 per light and channel)")
    O.add_quiet(p)
    O.add_json(p)
    p.set_defaults(func=run)


def run(args):
    from ..core.formats import export_dataset
    prog = O.progress_for(args, f"export {args.format}")
    kw = {"views": O.indices(args.views, "--views"), "lights": O.indices(args.lights, "--lights"), "progress": prog}
    if args.format == "diligent":
        from ..core.store import open_dataset
        with open_dataset(args.dataset) as ds:
            view = int(ds.views.nearest(*O.angles(args.view, "--view")))
        kw = {"progress": prog, "view": view, "seed": args.seed, "overwrite": args.overwrite,
              "intensities": "random" if args.intensities == "random" else None}
    elif args.format == "utia":
        kw.update(encoding=args.encoding, exposure=args.exposure, overwrite=args.overwrite)
    elif args.format == "ubo2003":
        kw.update(quality=args.jpeg_quality, exposure=args.exposure, folder=args.folder)
    else:
        kw.update(layout=args.layout, components=args.components, colour_model=args.colour_model,
                  scalar_size=args.scalar_bytes, seed=args.seed)
    res = export_dataset(args.dataset, args.format, args.out, **kw)
    if not args.json:
        print(f"exported {res['views']} views x {res['lights']} lights to {res['out']}")
    return res
