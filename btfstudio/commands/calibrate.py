"""``btfstudio calibrate lens VIEWS... --rig RIG.toml``: lens distortion from ChArUco views.

Finds the camera's intrinsics and radial/tangential distortion (:mod:`btfstudio.core.rectify.lens`) and
writes them, with the reprojection RMS, as the ``[lens]`` table of the rig file, where
``btfstudio rectify`` (and capture sessions, which copy the rig file) pick them up. ``--simulate`` makes
the views with the simulated camera through a lens of the given distortion instead (for trials).
"""
from __future__ import annotations


def register(sub):
    from ..cli import add_json_flag
    p = sub.add_parser("calibrate", help="calibrate the camera lens from ChArUco board views")
    verbs = p.add_subparsers(dest="verb", metavar="WHAT", required=True)
    a = verbs.add_parser("lens", help="intrinsics and distortion from ChArUco views, stored in the rig file",
                         description="Detect a ChArUco board in each view (cv2.aruco), calibrate the camera "
                                     "(Brown-Conrady: k1, k2, p1, p2[, k3]) and store the model with its RMS as "
                                     "the [lens] table of --rig.")
    a.add_argument("views", nargs="*", help="board images (PNG/TIFF/JPEG, or DNG raw frames)")
    a.add_argument("--rig", help="rig TOML file to write the [lens] table into (kept otherwise)")
    a.add_argument("--board", default="11x8", help="squares across x down (default 11x8)")
    a.add_argument("--square-mm", type=float, default=20.0, help="chessboard square side (default 20 mm)")
    a.add_argument("--marker-mm", type=float, default=15.0, help="ArUco marker side (default 15 mm)")
    a.add_argument("--dictionary", default="DICT_5X5_100", help="cv2.aruco dictionary (default DICT_5X5_100)")
    a.add_argument("--free-k3", action="store_true", help="also fit k3 (default: k3 = 0, steadier)")
    a.add_argument("--simulate", metavar="K1,K2,P1,P2", default=None,
                   help="make the views with the simulated 2000x1500 camera through this distortion")
    a.add_argument("--simulate-views", type=int, default=12, help="how many simulated views (default 12)")
    a.add_argument("--seed", type=int, default=0, help="seed of the simulated poses and noise")
    add_json_flag(a)
    a.set_defaults(func=run)


def _read_view(path):
    from pathlib import Path
    p = Path(path)
    if p.suffix.lower() == ".dng":
        from ..core.rectify.raw import decode_frame
        return decode_frame(p).image
    from ..core.imageio import read_image
    return read_image(p)[0]


def run(args):
    import numpy as np

    from ..core.errors import InputError
    from ..core.rectify.lens import (CharucoBoardSpec, LensModel, calibrate_charuco, charuco_view_homographies,
                                     parse_distortion, save_lens)
    try:
        sx, sy = (int(v) for v in args.board.lower().split("x"))
    except ValueError:
        raise InputError("--board", "squares as NxM (e.g. 11x8)", repr(args.board)) from None
    spec = CharucoBoardSpec(sx, sy, args.square_mm, args.marker_mm, args.dictionary)
    truth = None
    if args.simulate:
        from ..core.rectify.sim import camera_matrix, render_frame
        K = camera_matrix()
        truth = LensModel.from_matrix(K, parse_distortion(args.simulate), 2000, 1500, source="simulated lens")
        tex, T = spec.texture(8.0)
        views = [render_frame(tex, T, H, psf_px=0.7, full_well=2000.0, read_noise=0.004, illumination=0.9,
                              seed=args.seed * 7919 + k, lens=truth)
                 for k, H in enumerate(charuco_view_homographies(args.simulate_views, K, 2000, 1500, spec,
                                                                  seed=args.seed))]
        source = f"{len(views)} simulated ChArUco views"
    else:
        if not args.views:
            raise InputError("calibrate lens", "board images (or --simulate)", "none")
        views = [_read_view(v) for v in args.views]
        source = f"{len(views)} ChArUco views ({args.views[0]} ...)"
    lens = calibrate_charuco(views, spec, fix_k3=not args.free_k3, source=source)
    out = {"lens": lens.to_dict(), "rms_px": lens.rms_px, "views": lens.views, "board": spec.to_dict(),
           "max_displacement_px": lens.max_displacement_px()}
    if truth is not None:
        g = np.stack(np.meshgrid(np.linspace(0, 1999, 41), np.linspace(0, 1499, 31)), -1).reshape(-1, 2)
        out["model_error_px_max"] = float(np.max(np.linalg.norm(lens.undistort_points(truth.distort_points(g)) - g,
                                                                axis=1)))
    if args.rig:
        out["rig"] = str(save_lens(args.rig, lens))
    if not args.json:
        print(f"lens from {lens.views} views: RMS {lens.rms_px:.3f} px; fx {lens.fx:.1f} fy {lens.fy:.1f} "
              f"k1 {lens.k1:.4f} k2 {lens.k2:.4f} p1 {lens.p1:.5f} p2 {lens.p2:.5f}"
              + (f"; written to {out['rig']} [lens]" if args.rig else ""))
    return out
