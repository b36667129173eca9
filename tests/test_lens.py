"""Lens distortion: the model, the simulators' distorting cameras, ChArUco calibration, rig file storage,
undistortion before the homography (single frames and batch rectification)."""
import json

import cv2
import numpy as np
import pytest

from btfstudio.core.rectify.frame import RectifyParams, apply_h, rectify_frame, sample_to_output
from btfstudio.core.rectify.holder import HolderSpec, render_holder
from btfstudio.core.rectify.lens import (CharucoBoardSpec, LensModel, calibrate_charuco, charuco_view_homographies, model_error_px,
                                         load_lens, save_lens)
from btfstudio.core.rectify.sim import camera_homography, camera_matrix, render_frame

W, H_, F = 1000, 750, 2100.0
DIST = (-0.25, 0.1, 0.001, 0.001, 0.0)


@pytest.fixture(scope="module")
def lens():
    return LensModel.from_matrix(camera_matrix(W, H_, F), DIST, W, H_, source="test lens")


def test_model_matches_opencv_both_ways(lens):
    rng = np.random.default_rng(0)
    p = rng.uniform([0, 0], [W - 1, H_ - 1], (200, 2))
    d = lens.distort_points(p)
    ocv = cv2.projectPoints(np.c_[(p - [lens.cx, lens.cy]) / [lens.fx, lens.fy], np.ones(len(p))],
                            np.zeros(3), np.zeros(3), lens.K, lens.dist)[0].reshape(-1, 2)
    assert np.abs(d - ocv).max() < 1e-6
    assert np.abs(lens.undistort_points(d) - p).max() < 1e-8
    assert 10 < lens.max_displacement_px() < 20          # half the 2000x1500 bench frame: 14 px at the corners


def _reg(Hest, Ht, lens_true, lens_used, spec, size=256):
    R = sample_to_output(spec, size)
    g = np.linspace(-spec.sample_mm / 2, spec.sample_mm / 2, 11)
    pts = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    raw = lens_true.distort_points(apply_h(Ht, pts))
    if lens_used is not None:
        raw = lens_used.undistort_points(raw)
    return float(np.sqrt(np.mean(np.sum((apply_h(R @ np.linalg.inv(Hest), raw) - apply_h(R, pts)) ** 2, axis=1))))


def test_undistortion_before_the_homography(lens):
    spec = HolderSpec()
    tex, T = render_holder(spec, None, 8.0, markers=True)
    Ht = camera_homography(30.0, 40.0, width=W, height=H_, focal_px=F, jitter_mm=1.0, jitter_deg=0.3, seed=4)
    kw = dict(width=W, height=H_, psf_px=0.6, full_well=4000, read_noise=0.002, illumination=0.9, seed=2)
    img = render_frame(tex.mean(axis=2), T, Ht, lens=lens, **kw)
    straight = render_frame(tex.mean(axis=2), T, Ht, **kw)
    assert np.abs(img - straight).max() > 0.3          # the edges moved
    P = RectifyParams(size=256, method="markers")
    with_lens = rectify_frame(img, spec=spec, params=P, lens=lens, warp=False)
    as_is = rectify_frame(img, spec=spec, params=P, warp=False)
    assert with_lens.stats["undistorted"] and not as_is.stats["undistorted"]
    e_with = _reg(with_lens.H, Ht, lens, lens, spec)
    e_without = _reg(as_is.H, Ht, lens, None, spec)
    assert e_with < 0.05 and e_without > 4 * e_with
    ok = rectify_frame(img, spec=spec, params=P, lens=lens)
    assert ok.ok and ok.image.shape == (256, 256, 3)


def test_charuco_calibration_and_rig_file(tmp_path, lens):
    board = CharucoBoardSpec()
    btex, bT = board.texture(6.0)
    views = [render_frame(btex, bT, Hc, width=W, height=H_, psf_px=0.6, full_well=4000, read_noise=0.002,
                          illumination=0.9, seed=k, lens=lens)
             for k, Hc in enumerate(charuco_view_homographies(8, lens.K, W, H_, board, seed=1))]
    est = calibrate_charuco(views, board)
    assert est.views == 8 and est.rms_px < 0.2
    err = model_error_px(est, lens)
    assert err["max"] < 0.3 and err["rms"] < 0.1, err     # measured 0.21 / 0.05 px (uncalibrated: 14 px)
    assert model_error_px(LensModel.from_matrix(lens.K, (0, 0, 0, 0, 0), W, H_), lens)["max"] > 5
    # stored as the rig file's [lens] table; the rest of the file is kept and the rig still loads
    from importlib import resources

    from btfstudio.hardware.kinematics import load_rig
    rig = tmp_path / "bonn.toml"
    rig.write_text((resources.files("btfstudio") / "resources" / "rigs" / "bonn.toml").read_text())
    save_lens(rig, est)
    save_lens(rig, est)                                  # replaced, not appended twice
    text = rig.read_text()
    assert text.count("[lens]") == 1 and "# The Bonn University gonioreflectometer" in text
    back = load_lens(rig)
    assert back.rms_px == pytest.approx(est.rms_px) and np.allclose(back.dist, est.dist) and back.views == 8
    assert load_rig(str(rig)).name == "bonn"
    with pytest.raises(Exception, match="size it was calibrated at"):
        back.undistort_image(np.zeros((10, 12, 3), np.float32))


def test_hardware_sim_camera_distortion():
    from btfstudio.hardware.kinematics import load_rig
    from btfstudio.hardware.sim.camera import Scene, SensorSpec, render_raw
    rig = load_rig("bonn")
    pose = rig.pose(rig.positions(30.0, 0.0, 0.0, 0.0))
    flat = lambda *a: np.full((8, 8, 3), 0.5, np.float32)  # noqa: E731
    a, ta = render_raw(Scene(flat, sensor=SensorSpec()), pose, (30, 0, 0, 0))
    b, tb = render_raw(Scene(flat, sensor=SensorSpec(distortion=DIST)), pose, (30, 0, 0, 0))
    assert tb["distortion"] == list(DIST) and ta["distortion"] == [0.0] * 5
    assert tb["homography_mm_to_px"] == ta["homography_mm_to_px"]
    assert np.mean(np.abs(a.astype(float) - b.astype(float))) > 5


def test_batch_rectification_takes_the_session_rig_lens(tmp_path, lens):
    from btfstudio.core.rectify.batch import rectify_session
    from btfstudio.core.rectify.sim import write_session
    from btfstudio.core.store import open_dataset
    sess = write_session(tmp_path / "s", [(0.0, 0.0), (30.0, 60.0)], width=W, height=H_, focal_px=F, seed=1,
                         lens=lens)
    save_lens(sess / "rig.toml", lens)
    recs = [json.loads(x) for x in (sess / "journal.jsonl").read_text().splitlines()]
    res = rectify_session(sess, tmp_path / "a.btfd", params=RectifyParams(size=64))
    assert res["lens"]["source"] == "test lens"
    plain = rectify_session(sess, tmp_path / "b.btfd", params=RectifyParams(size=64), lens=None)
    assert plain["lens"] is None
    spec = HolderSpec()
    for out, used in ((tmp_path / "a.btfd", lens), (tmp_path / "b.btfd", None)):
        with open_dataset(out) as ds:
            Hs = ds.load_derived("rectification").array("homography")
        # registration error measured at 256 px rectified
        errs = [_reg(Hs[v, 0], np.array(r["truth"]["homography"]), lens, used, spec, 256)
                for v, r in enumerate(recs)]
        if used is not None:
            assert max(errs) < 0.05, errs
        else:
            assert min(errs) > 0.2, errs
