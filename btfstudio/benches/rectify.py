"""``btfstudio bench rectify``: rectification accuracy and speed on a simulated capture with known homographies.

Frames come from :mod:`btfstudio.core.rectify.sim`: a pinhole camera (2000x1500 px by default, about 6 raw
px/mm head-on) looks at the holder from every view direction of the chosen sampling (bonn81: θv up to
75°), with a random pose error per view (so the truth differs from the nominal model), lens blur, an RGGB
mosaic with shot and read noise, bilinear demosaicing. Each view is rendered twice: with the printed
markers and without them (plain holder, the thesis' Hough method).

Figures
-------
* ``corner_rmse_px``: detected marker corners vs the true projections (raw px, all corners found).
* ``registration_rmse_px``: a 21x21 grid of sample points; the distance between where each lands in the
  rectified image (estimated homography) and where it should (rectified px at ``--size``), RMS over all
  views, markers.
* ``hough_registration_rmse_px``: the same with the Hough method on marker-less frames.
* ``ms_per_megapixel``: median CPU time of :func:`rectify_frame` (detection, refinement, homography, error
  estimate, flags, warp) per raw megapixel, on one core (OpenCV limited to one thread; process CPU time,
  so other load on a shared machine does not count; ``ms_per_megapixel_wall`` is the wall-clock figure).
* ``decode_ms_per_megapixel``: for reference, decoding a DNG of the same size (not part of the figure above).
* Baselines in the same run (under ``baseline``, an accuracy comparison: ``speedup`` is None): the plain
  thesis method (corners straight from the Hough accumulator, no least-squares refinement) and ArUco corners
  without refinement.
* Lens distortion (``--distortion k1,k2,p1,p2``, default −0.25, 0.1, 0.001, 0.001; ``none`` skips it):
  the lens is first calibrated from ``--calibration-views`` simulated ChArUco views taken through it
  (:func:`btfstudio.core.rectify.lens.calibrate_charuco`; ``lens_calibration`` gives its RMS and the
  largest error of the calibrated model over the frame), then every view's marker frame is rendered
  through the distorting lens and rectified twice: undistorted with the calibrated model before the
  homography (``registration_rmse_px_distorted``) and as it is (``baseline.registration_rmse_px_distorted_
  no_undistortion``). The error is measured against the true lens: a sample point's true raw position
  is the distorted projection of the true homography.
"""
from __future__ import annotations

import time

import numpy as np

STAGE = "rectify"
HELP = "rectification accuracy (corner/registration RMSE) and speed on simulated frames with known truth"


def add_arguments(p):
    p.add_argument("--view-directions", default="bonn81", help="view sampling (default bonn81: θv up to 75°)")
    p.add_argument("--width", type=int, default=2000)
    p.add_argument("--height", type=int, default=1500)
    p.add_argument("--focal", type=float, default=4200.0, help="focal length in px (distance 700 mm)")
    p.add_argument("--size", type=int, default=512, help="rectified size (px for the 100 mm sample)")
    p.add_argument("--texture-ppm", type=float, default=14.0, help="holder texture resolution (px/mm)")
    p.add_argument("--psf", type=float, default=0.7, help="lens blur sigma (raw px)")
    p.add_argument("--full-well", type=float, default=2000.0, help="electrons at white (shot noise)")
    p.add_argument("--read-noise", type=float, default=0.004)
    p.add_argument("--no-cfa", action="store_true", help="skip the Bayer mosaic")
    p.add_argument("--limit", type=int, default=0, help="use only the first N views (0 = all)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--distortion", default="-0.25,0.1,0.001,0.001",
                   help="simulated lens k1,k2,p1,p2[,k3] for the distorted runs ('none' to skip)")
    p.add_argument("--calibration-views", type=int, default=12, help="simulated ChArUco views for the calibration")


def _reg_err(H_est, H_true, R, pts):
    from btfstudio.core.rectify.frame import apply_h
    q = apply_h(H_true, pts)
    est = apply_h(R @ np.linalg.inv(H_est), q)
    return np.linalg.norm(est - apply_h(R, pts), axis=1)


def _decode_ms_per_mp(width: int, height: int, repeats: int = 3) -> float:
    """CPU ms per megapixel of decoding a 12-bit RGGB DNG (rawpy + bilinear demosaic), for reference."""
    import tempfile
    from pathlib import Path

    import tifffile
    from btfstudio.core.rectify.raw import decode_frame
    rng = np.random.default_rng(0)
    mosaic = rng.integers(256, 4095, size=(height // 2 * 2, width // 2 * 2)).astype(np.uint16)
    tags = [(254, 4, 1, 0, True), (33421, 3, 2, (2, 2), True), (33422, 1, 4, (0, 1, 1, 2), True),
            (50706, 1, 4, (1, 4, 0, 0), True), (50708, 2, 0, "bench", True), (50710, 1, 3, (0, 1, 2), True),
            (50711, 3, 1, 1, True), (50714, 4, 1, 256, True), (50717, 4, 1, 4095, True),
            (50721, 10, 9, (1, 1, 0, 1, 0, 1, 0, 1, 1, 1, 0, 1, 0, 1, 0, 1, 1, 1), True),
            (50728, 5, 3, (1, 1, 1, 1, 1, 1), True)]
    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / "bench.dng"
        tifffile.imwrite(str(f), mosaic, photometric=32803, compression=None, extratags=tags, metadata=None)
        ts = []
        for _ in range(repeats):
            c = time.process_time()
            decode_frame(f)
            ts.append(time.process_time() - c)
    return float(np.median(ts) * 1000 / (mosaic.size / 1e6))


def run(args) -> dict:
    import cv2
    from btfstudio.core.geometry import sampling
    from btfstudio.core.rectify.holder import HolderSpec, render_holder
    from btfstudio.core.rectify.frame import RectifyParams, apply_h, rectify_frame, sample_to_output
    from btfstudio.core.rectify.sim import camera_homography, render_frame

    cv2.setNumThreads(1)
    spec = HolderSpec()
    views = sampling(args.view_directions).angles_deg
    if args.limit:
        views = views[: args.limit]
    tex_m, T = render_holder(spec, None, args.texture_ppm, markers=True)
    tex_h, _ = render_holder(spec, None, args.texture_ppm, markers=False)
    tex_m, tex_h = tex_m.mean(axis=2), tex_h.mean(axis=2)
    R = sample_to_output(spec, args.size)
    g = np.linspace(-spec.sample_mm / 2, spec.sample_mm / 2, 21)
    X, Y = np.meshgrid(g, g)
    grid = np.c_[X.ravel(), Y.ravel()]
    P = RectifyParams(size=args.size, method="markers")
    Pn = RectifyParams(size=args.size, method="markers", refine="none")
    Ph = RectifyParams(size=args.size, method="hough")
    Phb = RectifyParams(size=args.size, method="hough", hough_refine=False)
    corner_err, corner_err_none, reg, reg_none, hreg, hreg_base, est, times, walls = [], [], [], [], [], [], [], [], []
    failures = {"markers": 0, "hough": 0, "hough_baseline": 0}
    flagged = 0
    mp = args.width * args.height / 1e6
    worst = {"markers": 0.0, "hough": 0.0}
    t0 = time.perf_counter()
    from btfstudio.core.rectify.lens import (CharucoBoardSpec, LensModel, calibrate_charuco,
                                              charuco_view_homographies, parse_distortion)
    from btfstudio.core.rectify.sim import camera_matrix
    dist = parse_distortion(args.distortion)
    lens_true = lens_est = None
    lens_info = None
    reg_dist, reg_dist_none, dist_fail = [], [], {"undistorted": 0, "as_is": 0}
    if any(dist):
        Kc = camera_matrix(args.width, args.height, args.focal)
        lens_true = LensModel.from_matrix(Kc, dist, args.width, args.height, source="simulated lens")
        board = CharucoBoardSpec()
        btex, bT = board.texture(8.0)
        cal = [render_frame(btex, bT, Hc, width=args.width, height=args.height, psf_px=args.psf,
                            full_well=args.full_well, read_noise=args.read_noise, illumination=0.9,
                            seed=args.seed * 104729 + k, cfa=not args.no_cfa, lens=lens_true)
               for k, Hc in enumerate(charuco_view_homographies(args.calibration_views, Kc, args.width, args.height,
                                                                board, seed=args.seed))]
        lens_est = calibrate_charuco(cal, board, source="simulated ChArUco views")
        from btfstudio.core.rectify.lens import model_error_px
        me = model_error_px(lens_est, lens_true)
        lens_info = {"true": lens_true.to_dict(), "calibrated": lens_est.to_dict(), "views": lens_est.views,
                     "rms_px": lens_est.rms_px, "max_displacement_px": lens_true.max_displacement_px(),
                     "model_error_px_max": me["max"], "model_error_px_rms": me["rms"]}
    for i, (tv, pv) in enumerate(views):
        Hn = camera_homography(tv, pv, width=args.width, height=args.height, focal_px=args.focal)
        Ht = camera_homography(tv, pv, width=args.width, height=args.height, focal_px=args.focal,
                               jitter_mm=1.0, jitter_deg=0.3, seed=args.seed * 1000 + i)
        kw = dict(width=args.width, height=args.height, psf_px=args.psf, full_well=args.full_well,
                  read_noise=args.read_noise, illumination=0.9, cfa=not args.no_cfa)
        img = render_frame(tex_m, T, Ht, seed=args.seed * 7919 + 2 * i, **kw)
        t, c = time.perf_counter(), time.process_time()
        r = rectify_frame(img, spec=spec, params=P)
        times.append(time.process_time() - c)
        walls.append(time.perf_counter() - t)
        if r.H is None:
            failures["markers"] += 1
        else:
            flagged += int(not r.ok)
            d = r.detection
            corner_err.append(np.linalg.norm(apply_h(Ht, d.model_points) - d.image_points, axis=1))
            e = _reg_err(r.H, Ht, R, grid)
            reg.append(e)
            worst["markers"] = max(worst["markers"], float(np.sqrt(np.mean(e ** 2))))
            est.append((r.stats.get("registration_estimate_px", np.nan), float(np.sqrt(np.mean(e ** 2)))))
        rn = rectify_frame(img, spec=spec, params=Pn, warp=False)
        if rn.H is not None:
            d = rn.detection
            corner_err_none.append(np.linalg.norm(apply_h(Ht, d.model_points) - d.image_points, axis=1))
            reg_none.append(_reg_err(rn.H, Ht, R, grid))
        img_h = render_frame(tex_h, T, Ht, seed=args.seed * 7919 + 2 * i + 1, **kw)
        rh = rectify_frame(img_h, spec=spec, params=Ph, hint_H=Hn, warp=False)
        if rh.H is None:
            failures["hough"] += 1
        else:
            e = _reg_err(rh.H, Ht, R, grid)
            hreg.append(e)
            worst["hough"] = max(worst["hough"], float(np.sqrt(np.mean(e ** 2))))
        rb = rectify_frame(img_h, spec=spec, params=Phb, hint_H=Hn, warp=False)
        if rb.H is None:
            failures["hough_baseline"] += 1
        else:
            hreg_base.append(_reg_err(rb.H, Ht, R, grid))
        if lens_true is not None:
            img_d = render_frame(tex_m, T, Ht, seed=args.seed * 7919 + 2 * i, lens=lens_true, **kw)
            true_raw = lens_true.distort_points(apply_h(Ht, grid))          # where the lens puts each point
            ru = rectify_frame(img_d, spec=spec, params=P, warp=False, lens=lens_est)
            if ru.H is None:
                dist_fail["undistorted"] += 1
            else:
                est_pts = apply_h(R @ np.linalg.inv(ru.H), lens_est.undistort_points(true_raw))
                reg_dist.append(np.linalg.norm(est_pts - apply_h(R, grid), axis=1))
            ra = rectify_frame(img_d, spec=spec, params=P, warp=False)
            if ra.H is None:
                dist_fail["as_is"] += 1
            else:
                est_pts = apply_h(R @ np.linalg.inv(ra.H), true_raw)
                reg_dist_none.append(np.linalg.norm(est_pts - apply_h(R, grid), axis=1))

    decode_ms = _decode_ms_per_mp(args.width, args.height)

    def rms(lst):
        return float(np.sqrt(np.mean(np.concatenate(lst) ** 2))) if lst else float("nan")

    est = np.array(est) if est else np.zeros((0, 2))
    return {
        "frames": int(2 * len(views)),
        "views": int(len(views)),
        "max_theta_v": float(np.max(views[:, 0])),
        "raw_size": f"{args.width}x{args.height}",
        "rectified_size": args.size,
        "corner_rmse_px": rms(corner_err),
        "registration_rmse_px": rms(reg),
        "hough_registration_rmse_px": rms(hreg),
        "ms_per_megapixel": float(np.median(times) * 1000 / mp) if times else float("nan"),
        "ms_per_megapixel_p90": float(np.percentile(times, 90) * 1000 / mp) if times else float("nan"),
        "ms_per_megapixel_wall": float(np.median(walls) * 1000 / mp) if walls else float("nan"),
        "decode_ms_per_megapixel": decode_ms,
        "worst_view_registration_rmse_px": worst,
        "registration_estimate_rmse_px": float(np.sqrt(np.nanmean(est[:, 0] ** 2))) if len(est) else float("nan"),
        "registration_rmse_px_distorted": rms(reg_dist) if lens_true is not None else None,
        "lens_calibration": lens_info,
        "failures": {**failures, **({f"distorted_{k}": v for k, v in dist_fail.items()} if lens_true is not None
                                    else {})},
        "flagged_marker_frames": flagged,
        "speedup": None,
        "baseline": {
            "what": "the same frames: ArUco corners without refinement, Hough corners without the least-squares "
                    "refinement (accuracy, not speed)",
            "marker_corner_rmse_px_unrefined": rms(corner_err_none),
            "marker_registration_rmse_px_unrefined": rms(reg_none),
            "hough_registration_rmse_px_no_ls_refinement": rms(hreg_base),
            "registration_rmse_px_distorted_no_undistortion": rms(reg_dist_none) if lens_true is not None else None,
            "thesis_bonn_px": "< 5 (Bonn), < 3 (extended), at 256 and 800 px rectified",
        },
        "targets": {"corner_rmse_px": 0.2, "registration_rmse_px": 0.25, "hough_registration_rmse_px": 1.0,
                    "ms_per_megapixel": 30.0, "registration_rmse_px_distorted": 0.25},
        "seconds": time.perf_counter() - t0,
    }
