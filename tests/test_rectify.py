"""Rectification: holder geometry, sub-pixel accuracy against known homographies (markers and Hough),
area-correct warping, flags for bad frames, batch/incremental session rectification, CLI."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from btfstudio.core.errors import InputError
from btfstudio.core.rectify.holder import HolderSpec, render_holder, render_holder_layers
from btfstudio.core.rectify.frame import RectifyParams, apply_h, rectify_frame, sample_to_output, warp_sample
from btfstudio.core.rectify.sim import camera_homography, read_journal, render_frame, write_session

W, H, F = 640, 480, 1340.0
SPEC = HolderSpec()


@pytest.fixture(scope="module")
def textures():
    tm, T = render_holder(SPEC, None, 6.0, markers=True)
    th, _ = render_holder(SPEC, None, 6.0, markers=False)
    return tm.mean(axis=2), th.mean(axis=2), T


def _frame(tex, T, tv, pv, seed=0, **kw):
    Ht = camera_homography(tv, pv, width=W, height=H, focal_px=F, jitter_mm=1.0, jitter_deg=0.3, seed=seed)
    Hn = camera_homography(tv, pv, width=W, height=H, focal_px=F)
    return render_frame(tex, T, Ht, width=W, height=H, seed=seed, **kw), Ht, Hn


def _registration_rmse(H_est, H_true, size=128):
    R = sample_to_output(SPEC, size)
    g = np.linspace(-50, 50, 11)
    X, Y = np.meshgrid(g, g)
    p = np.c_[X.ravel(), Y.ravel()]
    e = apply_h(R @ np.linalg.inv(H_est), apply_h(H_true, p)) - apply_h(R, p)
    return float(np.sqrt(np.mean(np.sum(e ** 2, axis=1))))


def test_holder_layout_and_marker_corners_match_aruco():
    tex, T = render_holder(SPEC, None, 8.0)
    assert SPEC.n_markers == 16 and SPEC.half_mm == pytest.approx(82.0)
    np.testing.assert_allclose(SPEC.sample_corners_mm(), [[-50, 50], [50, 50], [50, -50], [-50, -50]])
    # the sample is exactly covered: coverage sums to its area in texture px
    alb, frac, _ = render_holder_layers(SPEC, 8.0)
    assert frac.sum() == pytest.approx((100 * 8.0) ** 2, rel=1e-6)
    u8 = np.clip(tex.mean(axis=2) / 0.85 * 255, 0, 255).astype(np.uint8)
    det = cv2.aruco.ArucoDetector(SPEC.aruco_dictionary(), cv2.aruco.DetectorParameters())
    corners, ids, _ = det.detectMarkers(u8)
    assert sorted(ids.ravel().tolist()) == list(range(16))
    model = SPEC.marker_corners_mm()
    for c, i in zip(corners, ids.ravel()):
        # same corner order as ArUco (TL, TR, BR, BL), within the detector's pixel precision
        assert np.abs(c.reshape(4, 2) - apply_h(T, model[int(i)])).max() < 1.0


@pytest.mark.parametrize("tv,pv", [(0, 0), (45, 30), (60, 100)])
def test_marker_rectification_is_sub_pixel(textures, tv, pv):
    tm, _, T = textures
    img, Ht, _ = _frame(tm, T, tv, pv, seed=int(tv + pv), cfa=True)
    r = rectify_frame(img, spec=SPEC, params=RectifyParams(size=128))
    assert r.ok and r.method == "markers", r.flags
    d = r.detection
    corner = np.sqrt(np.mean(np.sum((apply_h(Ht, d.model_points) - d.image_points) ** 2, axis=1)))
    assert corner < 0.2
    assert _registration_rmse(r.H, Ht) < 0.25
    assert r.stats["registration_estimate_px"] < 0.25
    assert r.image.shape == (128, 128, 3)


@pytest.mark.parametrize("tv,pv", [(0, 0), (60, 100), (75, 200)])
def test_hough_method_without_markers(textures, tv, pv):
    _, th, T = textures
    img, Ht, Hn = _frame(th, T, tv, pv, seed=7)
    r = rectify_frame(img, spec=SPEC, params=RectifyParams(size=128), hint_H=Hn)
    assert r.ok and r.method == "hough", r.flags
    assert _registration_rmse(r.H, Ht) < 1.0
    # the plain thesis method (no least-squares refinement) is worse but still found
    rb = rectify_frame(img, spec=SPEC, params=RectifyParams(size=128, hough_refine=False), hint_H=Hn)
    assert rb.H is not None
    assert _registration_rmse(r.H, Ht) <= _registration_rmse(rb.H, Ht)


def test_warp_registers_to_the_sample_texture():
    # a smooth random sample texture, head-on: the rectified image must equal it (no half-pixel shift)
    rng = np.random.default_rng(1)
    samp = cv2.GaussianBlur(rng.uniform(0.1, 0.7, (64, 64)).astype(np.float32), (0, 0), 2.0)
    samp = cv2.resize(samp, (256, 256), interpolation=cv2.INTER_CUBIC)
    tex, T = render_holder(SPEC, np.repeat(samp[..., None], 3, 2), 6.0)
    Ht = camera_homography(20, 10, width=W, height=H, focal_px=F)
    img = render_frame(tex, T, Ht, width=W, height=H, psf_px=0.0, full_well=0, read_noise=0)
    out = warp_sample(img, Ht, 64, SPEC)[..., 0]
    ref = cv2.resize(samp, (64, 64), interpolation=cv2.INTER_AREA)
    inner = (slice(4, -4), slice(4, -4))
    (dx, dy), _ = cv2.phaseCorrelate(ref[inner].astype(np.float64), out[inner].astype(np.float64))
    assert abs(dx) < 0.05 and abs(dy) < 0.05
    assert np.abs(out[inner] - ref[inner]).mean() < 0.01


def test_warp_is_area_correct_no_aliasing():
    # stripes far above the output's Nyquist rate: the area-correct warp averages them out,
    # a plain point-sampled warp aliases them into strong patterns
    x = np.arange(600)
    stripes = (0.1 + 0.8 * ((x // 2) % 2))[None, :].repeat(600, 0).astype(np.float32)
    Ht = camera_homography(0, 0, width=W, height=H, focal_px=F)
    tex, T = render_holder(SPEC, np.repeat(stripes[..., None], 3, 2), 6.0)
    img = render_frame(tex, T, Ht, width=W, height=H, psf_px=0.0, full_well=0, read_noise=0)
    good = warp_sample(img, Ht, 32, SPEC)[3:-3, 3:-3, 0]
    alias = warp_sample(img, Ht, 32, SPEC, supersample=1)[3:-3, 3:-3, 0]
    assert good.std() < 0.03
    assert alias.std() > 3 * good.std()
    assert abs(good.mean() - 0.5) < 0.05


def test_bad_frames_are_flagged_and_not_rectified(textures):
    tm, _, T = textures
    P = RectifyParams(size=64)
    black = np.zeros((H, W, 3), np.float32)
    r = rectify_frame(black, spec=SPEC, params=P)
    assert not r.ok and "underexposed" in r.flags and r.image is None
    noise = np.random.default_rng(0).uniform(0.2, 0.8, (H, W, 3)).astype(np.float32)
    r = rectify_frame(noise, spec=SPEC, params=P)
    assert not r.ok and "no_holder" in r.flags and r.image is None
    grey = np.full((H, W, 3), 0.5, np.float32)
    assert "no_holder" in rectify_frame(grey, spec=SPEC, params=P).flags
    img, _, _ = _frame(tm, T, 30, 0, illumination=4.0)          # sample (0.3 * 4) clips at 1
    r = rectify_frame(img, spec=SPEC, params=P)
    assert not r.ok and "saturated" in r.flags and r.image is None
    img, _, _ = _frame(tm, T, 30, 0, psf_px=6.0)
    r = rectify_frame(img, spec=SPEC, params=RectifyParams(size=64, max_blur_px=2.5))
    assert not r.ok and ("blur" in r.flags or "no_holder" in r.flags)
    img, _, _ = _frame(tm, T, 30, 0)
    assert rectify_frame(img, spec=SPEC, params=P).ok          # the same frame, good, passes
    with pytest.raises(InputError):
        rectify_frame(np.zeros((4, 4, 3), np.float32), spec=SPEC, params=P)
    with pytest.raises(InputError):
        RectifyParams(method="magic").check()


def _write_dng(path, rgb, black=256, white=4095):
    """RGGB DNG of a linear RGB frame, written by the test with tifffile."""
    import tifffile
    h, w = rgb.shape[0] // 2 * 2, rgb.shape[1] // 2 * 2
    m = np.empty((h, w))
    m[0::2, 0::2] = rgb[0:h:2, 0:w:2, 0]
    m[0::2, 1::2] = rgb[0:h:2, 1:w:2, 1]
    m[1::2, 0::2] = rgb[1:h:2, 0:w:2, 1]
    m[1::2, 1::2] = rgb[1:h:2, 1:w:2, 2]
    mosaic = np.round(black + np.clip(m, 0, 1) * (white - black)).astype(np.uint16)
    tags = [(254, 4, 1, 0, True), (33421, 3, 2, (2, 2), True), (33422, 1, 4, (0, 1, 1, 2), True),
            (33434, 5, 1, (1, 10), True), (50706, 1, 4, (1, 4, 0, 0), True), (50708, 2, 0, "test", True),
            (50710, 1, 3, (0, 1, 2), True), (50711, 3, 1, 1, True), (50714, 4, 1, black, True),
            (50717, 4, 1, white, True),
            (50721, 10, 9, (1, 1, 0, 1, 0, 1, 0, 1, 1, 1, 0, 1, 0, 1, 0, 1, 1, 1), True),
            (50728, 5, 3, (1, 1, 1, 1, 1, 1), True)]
    tifffile.imwrite(str(path), mosaic, photometric=32803, compression=None, extratags=tags, metadata=None)


def test_batch_session_flags_resume_and_retake(tmp_path, textures):
    from btfstudio.core.rectify.batch import rectify_session
    from btfstudio.core.store import open_dataset

    sess = tmp_path / "sess"
    views = [(0, 0), (30, 0), (45, 90)]
    write_session(sess, views, lights_deg=[(0, 0), (45, 0)], width=W, height=H, focal_px=F, px_per_mm=6.0,
                  seed=2)
    recs = read_journal(sess)
    assert len(recs) == 6 and all("truth" in r for r in recs)
    # frame 1: all black; frame 2: not an image; frame 3 re-encoded as a DNG written here
    import tifffile
    tifffile.imwrite(str(sess / recs[1]["file"]), np.zeros((H, W, 3), np.uint16), photometric="rgb")
    (sess / recs[2]["file"]).write_bytes(b"garbage" * 10)
    img3 = tifffile.imread(str(sess / recs[3]["file"])).astype(np.float32) / 65535
    _write_dng(sess / "frames" / "00003.dng", img3)
    recs[3]["file"] = "frames/00003.dng"
    (sess / "journal.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))

    out = tmp_path / "ds.btfd"
    res = rectify_session(sess, out, params=RectifyParams(size=64))
    assert res["written"] == 4 and res["processed"] == 6
    flagged = {f["index"]: f["flags"] for f in res["flagged"]}
    assert flagged == {1: ["underexposed"], 2: ["unreadable"]}
    with open_dataset(out) as ds:
        w = ds.written
        assert w.sum() == 4 and not w[0, 1] and not w[1, 0]
        # rectified sample ~ uniform 0.3 grey x shading / exposure (no exposure in the TIFFs: 1 s)
        im = ds.read_image(0, 0)
        assert abs(float(np.median(im)) - 0.3) < 0.02
        d = ds.load_derived("rectification")
        assert np.isnan(d["homography"][0, 1]).all() and np.isfinite(d["homography"][0, 0]).all()
        assert d["flags"][0, 1] == 1 and d.attrs["flagged"]
    # a second run processes nothing
    res2 = rectify_session(sess, out, params=RectifyParams(size=64))
    assert res2["processed"] == 0 and res2["skipped"] == 6 and res2["written"] == 4
    # a re-take of the black frame (a new journal record for the same directions) replaces the flag
    good = write_session(tmp_path / "retake", [views[0]], lights_deg=[(45, 0)], width=W, height=H,
                         focal_px=F, px_per_mm=6.0, seed=5)
    (sess / "frames" / "00006.tiff").write_bytes((good / "frames" / "00000.tiff").read_bytes())
    rt = dict(recs[1], index=6, file="frames/00006.tiff")
    with open(sess / "journal.jsonl", "a") as fh:
        fh.write(json.dumps(rt) + "\n")
    res3 = rectify_session(sess, out, params=RectifyParams(size=64))
    assert res3["processed"] == 1 and res3["written"] == 5
    assert [f["index"] for f in res3["flagged"]] == [2]


def test_cli_rectify_json(tmp_path, capsys):
    from btfstudio.cli import main
    sess = write_session(tmp_path / "s", [(0, 0), (60, 45)], width=W, height=H, focal_px=F, px_per_mm=6.0)
    code = main(["rectify", str(sess), "--size", "32", "--out", str(tmp_path / "d"), "--json"])
    assert code == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert res["written"] == 2 and res["flagged"] == []
    assert res["stats"]["registration_estimate_px"]["max"] < 0.25
    code = main(["rectify", str(tmp_path / "nothere"), "--out", str(tmp_path / "d2"), "--json"])
    assert code == 2


def test_residual_flag(textures):
    tm, _, T = textures
    img, _, _ = _frame(tm, T, 30, 0)
    r = rectify_frame(img, spec=SPEC, params=RectifyParams(size=32, max_residual_px=1e-4))
    assert not r.ok and r.flags == ["residual"] and r.image is None


def test_simulator_dng_frame_rectifies_to_expected_linear_values(tmp_path):
    cam = pytest.importorskip("btfstudio.hardware.sim.camera")
    from btfstudio.core.geometry import sph_to_vec_deg
    from btfstudio.core.rectify.raw import decode_frame
    from btfstudio.hardware.kinematics import Pose
    from btfstudio.hardware.sim.dng import write_dng

    level = 0.4
    sensor = cam.SensorSpec(width=640, height=480, vignetting=0.0)
    scene = cam.Scene(renderer=lambda tl, pl, tv, pv: np.full((16, 16, 3), level, np.float32), sensor=sensor)
    for tv, pv in ((0, 0), (60, 30)):
        v = sph_to_vec_deg(tv, pv)
        pose = Pose(np.eye(3), np.array([0.0, 0.0, 1.0]), v, scene.radius_mm * v)
        mosaic, truth = cam.render_raw(scene, pose, (0, 0, tv, pv), exposure_s=0.25, frame_id=tv)
        f = tmp_path / f"f{tv}.dng"
        write_dng(f, mosaic, black_level=sensor.black_level, white_level=sensor.white_level,
                  channel_gains=sensor.channel_gains, exposure_s=0.25)
        fr = decode_frame(f)
        r = rectify_frame(fr.image, spec=scene.holder, params=RectifyParams(size=64), saturated=fr.saturated)
        assert r.ok and r.method == "markers", r.flags
        assert _registration_rmse(r.H, np.array(truth["homography_mm_to_px"]), size=64) < 0.25
        # camera raw RGB = radiance x filter gain x DN per unit radiance / (white - black)
        expected = level * np.array(sensor.channel_gains) * truth["linear_scale_dn"] \
            / (sensor.white_level - sensor.black_level)
        np.testing.assert_allclose(r.image[8:-8, 8:-8].reshape(-1, 3).mean(axis=0), expected, rtol=0.02)


def test_follow_rectifies_frames_arriving_during_a_capture(tmp_path):
    import threading
    import time as _time
    from btfstudio.core.rectify.batch import rectify_session

    src = write_session(tmp_path / "full", [(0, 0), (30, 60)], width=W, height=H, focal_px=F, px_per_mm=6.0)
    recs = read_journal(src)
    live = tmp_path / "live"
    (live / "frames").mkdir(parents=True)
    (live / "session.json").write_text((src / "session.json").read_text())

    def add(rec):
        (live / rec["file"]).write_bytes((src / rec["file"]).read_bytes())
        with open(live / "journal.jsonl", "a") as fh:
            fh.write(json.dumps(rec) + "\n")

    add(recs[0])
    t = threading.Timer(0.4, add, args=(recs[1],))
    t.start()
    t0 = _time.monotonic()
    res = rectify_session(live, tmp_path / "ds", params=RectifyParams(size=32), follow=1.5, poll_s=0.1)
    t.join()
    assert res["written"] == 2 and res["processed"] == 2 and _time.monotonic() - t0 >= 1.5


@pytest.mark.parametrize("nominal", [False, True])
def test_markerless_session_orientation_is_consistent(tmp_path, nominal):
    """Without markers, the four-fold symmetry of the frame is resolved by the record's nominal
    homography (then exactly the truth's orientation) or, without it, by correlation with the first
    frame: every frame gets the same orientation, none is mis-rotated."""
    from btfstudio.core.rectify.batch import _rot_mm, rectify_session

    rng = np.random.default_rng(8)
    samp = cv2.GaussianBlur(rng.uniform(0.05, 0.6, (96, 96)).astype(np.float32), (0, 0), 2.5)
    views = [(0, 0), (30, 100), (45, 200), (60, 300)]     # the holder turns with φ in the image
    sess = write_session(tmp_path / "s", views, sample_image=np.repeat(samp[..., None], 3, 2), markers=False,
                         width=W, height=H, focal_px=F, px_per_mm=6.0, seed=3)
    recs = read_journal(sess)
    for r in recs:
        if not nominal:
            r.pop("nominal_homography")
    (sess / "journal.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
    out = tmp_path / "d"
    res = rectify_session(sess, out, params=RectifyParams(size=64))
    assert res["written"] == 4, res["flagged"]
    state = json.loads((out / "rectify_state.json").read_text())
    ks = []
    for r in recs:
        He = np.array(state["frames"][str(r["index"])]["H"])
        Ht = np.array(r["truth"]["homography"])
        errs = [_registration_rmse(He, Ht @ _rot_mm(k), size=64) for k in range(4)]
        ks.append(int(np.argmin(errs)))
        assert min(errs) < 1.0
    assert len(set(ks)) == 1
    if nominal:
        assert ks[0] == 0
