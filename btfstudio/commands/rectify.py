"""``btfstudio rectify SESSION --size N --out DATASET``: raw capture frames -> rectified BTF dataset."""
from __future__ import annotations

import sys
from pathlib import Path

from . import _options as O


def register(sub):
    p = sub.add_parser("rectify", help="rectify a capture session's raw frames into a BTF dataset")
    p.add_argument("session", help="capture session folder (journal.jsonl + frames/)")
    p.add_argument("--out", required=True, help="dataset folder to create or continue")
    from ..core.rectify.options import RectifyParams
    O.add_options(p, RectifyParams)
    p.add_argument("--demosaic", choices=("bilinear", "half"), default="bilinear")
    p.add_argument("--colour", choices=("raw", "wb"), default="wb",
                   help="white-balanced camera RGB (default) or camera raw RGB (the dataset's colour space says which)")
    p.add_argument("--flat", help="flat-field frame (uniform target) to divide by")
    p.add_argument("--dark", help="dark frame to subtract")
    p.add_argument("--no-exposure-normalise", action="store_true",
                   help="keep raw fractions of the white level (do not divide by exposure x gain)")
    p.add_argument("--view-directions", help="view sampling: bonn81, sparse, medium or rings:θ/n,... "
                                             "(default: from the session)")
    p.add_argument("--light-directions", help="light sampling (default: from the session)")
    p.add_argument("--dtype", choices=("float32", "float16"), default="float32")
    p.add_argument("--material", default="")
    p.add_argument("--follow", type=float, default=0.0,
                   help="keep rectifying new frames of a running capture until none came for this many s")
    p.add_argument("--lens", default="session",
                   help="lens distortion undone before the homography: a rig TOML with a [lens] table "
                        "(btfstudio calibrate lens), 'session' (default: the session's rig.toml [lens], if any) "
                        "or 'none'")
    from ._quality import add_quality
    add_quality(p, "rectify")
    from .batch import add_scheduler_flag
    add_scheduler_flag(p)
    O.add_quiet(p)
    O.add_json(p)
    p.set_defaults(func=run)


def open_session_any(path):
    """The capture session at ``path``, else the folder itself
    (:func:`btfstudio.core.rectify.session.open_session_or_folder`; kept under this name for callers)."""
    from ..core.rectify.session import open_session_or_folder
    return open_session_or_folder(path)


def run(args):
    from ..core.geometry import sampling
    from ..core.rectify.batch import rectify_session
    from ..core.rectify.options import RectifyParams

    from ._quality import apply_quality
    quality = apply_quality(args, "rectify")
    params = O.options_from_args(RectifyParams, args, **(quality or {}).get("not_flags", {})).check()
    kw = {}
    if args.view_directions:
        kw["views"] = sampling(args.view_directions)
    if args.light_directions:
        kw["lights"] = sampling(args.light_directions)
    if getattr(args, "scheduler", None):
        res = _rectify_on_cluster(args, params)
        if quality:
            res["quality"] = quality
        return res
    from ..core.rectify.session import open_session_or_folder
    session = open_session_or_folder(args.session)
    res = rectify_session(session, args.out, params=params, flat=args.flat, dark=args.dark,
                          normalise_exposure=not args.no_exposure_normalise, demosaic=args.demosaic,
                          colour=args.colour, dtype=args.dtype, material=args.material, follow=args.follow,
                          progress=O.progress_for(args, "rectify"),
                          lens=None if args.lens == "none" else args.lens, **kw)
    if quality:
        res["quality"] = quality
    if not args.json:
        print(f"rectified {res['written']}/{res['planned_slots']} slots into {res['dataset']} "
              f"({res['processed']} processed, {res['skipped']} unchanged, {len(res['flagged'])} flagged)",
              file=sys.stderr)
        for f in res["flagged"][:50]:
            print(f"  flagged frame {f.get('index')} {f.get('file')}: {', '.join(f.get('flags') or [])}",
                  file=sys.stderr)
    return res


def _rectify_on_cluster(args, params):
    """``--scheduler``: rectification as batch tasks (a plan task, one task per --frames-per-task frames,
    a finishing task); the same dataset as without the flag."""
    from ..core.errors import InputError
    from .batch import run_single_stage
    if args.follow:
        raise InputError("--follow", "no --follow with --scheduler (a batch rectifies the frames there are)",
                         repr(args.follow))
    out = Path(args.out).resolve()
    opts = dict(params.to_dict())
    opts.update(flat=args.flat, dark=args.dark, normalise_exposure=not args.no_exposure_normalise,
                demosaic=args.demosaic, colour=args.colour, dtype=args.dtype, material=args.material,
                views=args.view_directions, lights=args.light_directions, lens=args.lens)
    opts = {k: v for k, v in opts.items() if v is not None}
    work = out.parent / f".{out.name}.batch"
    source = {"name": out.stem, "session": str(Path(args.session).resolve()), "out": str(out)}
    report, part = run_single_stage(source, "source", {}, args.scheduler, work, result="finish",
                                    source_options={"rectify": opts}, quiet=args.quiet or args.json)
    res = dict(part, dataset=str(out), scheduler=report["scheduler"], workers=report["workers"],
               tasks=report["tasks"], seconds=report["seconds"])
    if not args.json:
        print(f"rectified {res['written']}/{res['planned_slots']} slots into {out} ({res['processed']} processed, "
              f"{res['flagged']} flagged) on {res['scheduler']}", file=sys.stderr)
    return res
