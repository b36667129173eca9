"""``btfstudio simulate``: render a virtual material into a BTF dataset (with its ground truth)."""
from __future__ import annotations

import sys

from . import _options as O


def register(sub):
    p = sub.add_parser("simulate", help="render a procedural material into a BTF dataset with ground truth",
                       description="Render a virtual material (a procedural preset) for every (view, light) "
                                   "pair of a direction sampling into a dataset, storing the true height, "
                                   "normal, albedo and reflectance maps as the 'ground_truth' product. "
                                   "Resumes an unfinished dataset of the same parameters.")
    p.add_argument("--list", action="store_true", help="list the presets and exit")
    p.add_argument("--preset", help="material preset (see --list)")
    p.add_argument("--size", type=int, default=128, help="pixels per sample width (default 128)")
    p.add_argument("--directions", default="sparse",
                   help="sampling for views and lights: bonn81, sparse, medium or rings:θ/n,... (default sparse)")
    p.add_argument("--view-directions", help="sampling of the views (overrides --directions)")
    p.add_argument("--light-directions", help="sampling of the lights (overrides --directions)")
    p.add_argument("--seed", type=int, default=0, help="material seed (default 0)")
    p.add_argument("--out", help="dataset folder to write")
    p.add_argument("--overwrite", action="store_true", help="replace an existing dataset instead of resuming")
    p.add_argument("--dtype", choices=("float32", "float16"), default="float32")
    p.add_argument("--no-shadows", action="store_true", help="disable cast shadows")
    p.add_argument("--no-masking", action="store_true", help="disable masking and parallax")
    p.add_argument("--subsurface", choices=("auto", "on", "off"), default="auto",
                   help="subsurface blur (auto: on for translucent presets)")
    p.add_argument("--interreflection", type=float, default=None,
                   help="cavity inter-reflection strength (default: the preset's)")
    p.add_argument("--step-px", type=float, default=0.5, help="ray-march step in pixels (accuracy vs speed)")
    p.add_argument("--contact-sheet", metavar="PNG", help="also write a contact sheet of the material to PNG")
    O.add_quiet(p)
    O.add_json(p)
    p.set_defaults(func=run)


def run(args):
    from ..core.errors import InputError
    from ..core.materials import DESCRIPTIONS, PRESETS, contact_sheet, make_material, simulate_dataset
    if args.list:
        if not args.json:
            for k in PRESETS:
                print(f"{k:12s} {DESCRIPTIONS[k]}")
        return {"presets": list(PRESETS)}
    if not args.preset:
        raise InputError("simulate --preset", f"a preset among {', '.join(PRESETS)}", "none given")
    if not args.out and not args.contact_sheet:
        raise InputError("simulate --out", "a dataset folder (or --contact-sheet PNG)", "none given")
    from ..core.geometry import sampling
    from ..core.materials.simulate import write_sheet_png
    opts = {"shadows": not args.no_shadows, "masking": not args.no_masking, "step_px": args.step_px}
    if args.subsurface != "auto":
        opts["subsurface"] = args.subsurface == "on"
    if args.interreflection is not None:
        opts["interreflection"] = args.interreflection
    mat = make_material(args.preset, args.size, args.seed)
    result = {"preset": args.preset, "size": args.size, "seed": args.seed}
    if args.contact_sheet:
        write_sheet_png(args.contact_sheet, contact_sheet(mat, **opts))
        result["contact_sheet"] = args.contact_sheet
    if args.out:
        views = sampling(args.view_directions or args.directions)
        lights = sampling(args.light_directions or args.directions)
        prog = O.progress_for(args, f"simulate {args.preset}")
        ds = simulate_dataset(mat, args.size, views, lights, args.out, seed=args.seed, progress=prog,
                              dtype=args.dtype, overwrite=args.overwrite, **opts)
        result.update({"dataset": str(ds.path), "views": ds.n_views, "lights": ds.n_lights,
                       "images": int(ds.written.sum()), "derived": ds.derived_names(),
                       "paths": {n: str(ds.load_derived(n).path) for n in ds.derived_names()}})
        if not args.json:
            print(f"wrote {ds!r}", file=sys.stderr)
    return result
