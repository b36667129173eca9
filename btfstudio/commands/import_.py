"""``btfstudio import {utia,ubo2003,ubo2014,photometric} SRC --out DATASET``: bring a measured BTF or a
photometric-stereo set into a dataset; ``btfstudio import image PHOTO [PHOTO ...] --light θ,φ [--light θ,φ ...]
--out DATASET``: a single photograph (or a sparse set) with its light direction(s) (thesis 7.4.2)."""
from __future__ import annotations

from . import _options as O


def register(sub):
    p = sub.add_parser("import", help="import a UTIA folder, UBO2003 zip, UBO2014 .btf file, photometric-stereo "
                                      "set (DiLiGenT, Seitz, CSV) or photograph(s) into a dataset",
                       description="Import a BTF in an exchange format into a new BTF Studio dataset, one image at "
                                   "a time. The dataset is built in a hidden folder beside --out and renamed at the "
                                   "end: a failed import (bad input) leaves nothing behind; an interrupted one "
                                   "(Ctrl-C) is resumed by running the same command again.")
    p.add_argument("format", choices=("utia", "ubo2003", "ubo2014", "photometric", "image"), help="source format")
    p.add_argument("src", nargs="+", help="UTIA folder, UBO2003 .zip, UBO2014 .btf or photometric-stereo folder; "
                                          "for 'image' one or more photographs")
    p.add_argument("--out", required=True, help="dataset folder to create")
    p.add_argument("--size", help="bring images to N or HxW pixels (default: keep the source size)")
    p.add_argument("--resize", choices=("area", "crop"), default="area",
                   help="how --size is reached: area resampling (default) or the centre window")
    p.add_argument("--dtype", choices=("float32", "float16"), default="float32", help="storage precision")
    p.add_argument("--material", help="material name (default: the source's name)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing dataset once the new one is done")
    p.add_argument("--encoding", choices=("auto", "srgb", "linear"), default="auto",
                   help="how code values become linear radiance. auto (default), per file: 8-bit files (PNG, JPEG, "
                        "TGA) are sRGB, 16-bit files (PNG, TIFF) and float files (EXR, UBO2014) linear; srgb: every "
                        "file sRGB-encoded; linear: every file linear (8-bit data declared linear warns). The "
                        "encoding applied is reported per file (source_encodings)")
    g = p.add_argument_group("photometric options")
    g.add_argument("--layout", choices=("diligent", "seitz", "csv"), default=None,
                   help="photometric layout (default: detected from the folder's files)")
    g.add_argument("--light-y", choices=("up", "down"), default="up",
                   help="direction of the light vectors' y axis in the image (default up: x right, y up, z "
                        "towards the viewer, as DiLiGenT)")
    g.add_argument("--keep-intensities", action="store_true",
                   help="do not divide the images by the light intensities (they are recorded either way)")
    gi = p.add_argument_group("image options")
    gi.add_argument("--light", action="append", default=None,
                    help="light direction θ,φ (degrees) of the photograph; once per photograph (default 0,0)")
    gi.add_argument("--view", default="0,0", help="view direction θ,φ of the photographs (default 0,0)")
    g = p.add_argument_group("UBO2014 options")
    g.add_argument("--quality", type=float, default=1.0,
                   help="fraction of the stored components to use (1 = all; lower is faster and coarser)")
    g.add_argument("--keep-cosine", action="store_true",
                   help="do not divide by cos θ_light when the file says it was multiplied in")
    g.add_argument("--apply-rgb-scale", action="store_true", help="multiply by the header's RGB scale factor")
    g.add_argument("--light-batch", type=int, default=16, help="lights reconstructed per matrix product")
    O.add_quiet(p)
    O.add_json(p)
    p.set_defaults(func=run)


def run(args):
    from ..core.errors import InputError
    from ..core.formats import import_dataset
    if args.format != "image" and len(args.src) != 1:
        raise InputError("import SRC", f"one {args.format} source", f"{len(args.src)}: {args.src}")
    kw = {"size": args.size, "resize": args.resize, "dtype": args.dtype, "material": args.material,
          "overwrite": args.overwrite, "encoding": args.encoding,
          "progress": O.progress_for(args, f"import {args.format}")}
    if args.format == "ubo2014":
        kw.update(quality=args.quality, remove_cosine=not args.keep_cosine, apply_rgb_scale=args.apply_rgb_scale,
                  light_batch=args.light_batch)
    if args.format == "photometric":
        kw.update(layout=args.layout, y_axis=args.light_y, divide_intensities=not args.keep_intensities)
    if args.format == "image":
        lights = args.light or ["0,0"]
        if len(lights) != len(args.src):
            raise InputError("--light", f"one light direction per photograph ({len(args.src)})", f"{len(lights)}")
        kw.update(light=lights if len(args.src) > 1 else lights[0], view=args.view)
        src = args.src if len(args.src) > 1 else args.src[0]
    else:
        src = args.src[0]
        if args.light:
            raise InputError("--light", "only for 'import image'", f"given for {args.format}")
    res = import_dataset(args.format, src, args.out, **kw)
    if not args.json:
        print(f"imported {res['views']} views x {res['lights']} lights of {res['height']}x{res['width']} "
              f"into {res['dataset']} (encoding {res.get('source_encoding')})")
        for k, v in (res.get("saved_paths") or {}).items():
            print(f"{k}: {v}")
    return res
