"""The simulated rig: DNG frames LibRaw decodes, devices with finite speed / limits / homing / warm-up,
the truth recorded per frame, socket, pty and separate-process transports, and fault injection."""
import json
import subprocess
import sys
import time

import cv2
import numpy as np
import pytest
import rawpy

from btfstudio.core.errors import DeviceError, InputError
from btfstudio.core.rectify.holder import HolderSpec
from btfstudio.hardware.drivers import Camera, DeviceRefused, Lamp, MotionController
from btfstudio.hardware.sim.camera import SensorSpec
from btfstudio.hardware.sim.dng import dng_bytes
from btfstudio.hardware.sim.faults import parse_faults
from btfstudio.hardware.sim.server import RigSimulator


def _flat(*a):
    return np.full((8, 8, 3), 0.3, np.float32)


def test_dng_decodes_to_the_written_raw_values(tmp_path):
    rng = np.random.default_rng(0)
    m = rng.integers(256, 4096, (48, 64)).astype(np.uint16)
    p = tmp_path / "x.dng"
    p.write_bytes(dng_bytes(m, black_level=256, white_level=4095, channel_gains=(0.5, 1.0, 0.8), exposure_s=0.125))
    with rawpy.imread(str(p)) as r:
        assert r.raw_type == rawpy.RawType.Flat
        assert np.array_equal(r.raw_image_visible, m)
        assert r.color_desc.decode()[:3] == "RGB"
        assert [r.color_desc.decode()[c] for c in r.raw_pattern.ravel()] == list("RGGB")
        assert list(r.black_level_per_channel) == [256] * 4 and r.white_level == 4095
        wb = np.array(r.camera_whitebalance[:3])
        assert np.allclose(wb / wb[1], [2.0, 1.0, 1.25], atol=1e-4)
    from btfstudio.core.rectify.raw import read_raw
    fr = read_raw(p)
    assert fr.cfa == "RGGB" and fr.exposure_s == pytest.approx(0.125)


@pytest.fixture
def sim():
    s = RigSimulator("bonn", sensor=SensorSpec(width=160, height=120), time_scale=0.01, renderer=_flat)
    s.start()
    yield s
    s.stop()


def test_motion_controller_against_the_simulator():
    sim = RigSimulator("bonn", sensor=SensorSpec(width=16, height=12), time_scale=1.0, renderer=_flat)
    sim.start()
    try:
        _motion_checks(sim)
    finally:
        sim.stop()


def _motion_checks(sim):
    rob = MotionController(sim.urls["robot"], name="robot", timeout=0.5)
    assert rob.axes() == ["yaw", "tilt", "spin"]
    with pytest.raises(DeviceRefused) as ei:
        rob.move(yaw=10)
    assert ei.value.code == "NOTHOMED"
    t = rob.home()
    assert rob.status()["state"] == "HOMING"
    rob.wait_idle(timeout=3 * t + 1, poll=0.005)
    assert rob.position() == {"yaw": 0.0, "tilt": 0.0, "spin": 0.0}
    with pytest.raises(DeviceRefused, match="LIMIT tilt 95"):
        rob.move(tilt=95)
    t = rob.move(yaw=10.0, spin=-20.0)
    assert t == pytest.approx(0.5, rel=1e-6)      # 10° at 20 deg/s and 20° at 40 deg/s: 0.5 s
    st = rob.status()
    mid = rob.position()
    rob.wait_idle(timeout=2, poll=0.01)
    end = rob.position()
    assert end == {"yaw": 10.0, "tilt": 0.0, "spin": -20.0}
    assert st["state"] == "MOVING" and 0 < mid["yaw"] < 10 and -20 < mid["spin"] < 0
    rob.close()


def test_lamp_warms_up(sim):
    lamp = Lamp(sim.urls["lamp"], name="lamp", timeout=0.5)
    assert lamp.status()["state"] == "OFF"
    t = lamp.on()
    assert t == pytest.approx(90 * 0.01, abs=0.05)
    st = lamp.status()
    assert st["state"] == "WARMING" and float(st["level"]) < 1.0
    assert float(lamp.wait_ready(timeout=3, poll=0.01)["level"]) == 1.0
    lamp.off()
    with pytest.raises(DeviceError, match="OFF"):
        lamp.wait_ready(timeout=0.1)


def _prepare(sim, angles):
    rig = sim.rig
    ctl = {d: MotionController(sim.urls[d], name=d, timeout=0.5) for d in rig.devices}
    for c in ctl.values():
        c.wait_idle(timeout=3 * c.home() + 1, poll=0.005)
    pos = rig.positions(*angles)
    for d, axes in pos.items():
        ctl[d].wait_idle(timeout=3 * ctl[d].move(**axes) + 1, poll=0.005)
    lamp = Lamp(sim.urls["lamp"], name="lamp", timeout=0.5)
    lamp.wait_ready(timeout=3 * lamp.on() + 1, poll=0.01)
    return pos


def test_camera_frame_shows_the_holder_where_the_truth_says(sim, tmp_path):
    sim.sensor = SensorSpec(width=320, height=240, read_noise_dn=0.5)
    sim.camera.sensor = sim.sensor
    angles = (30.0, 0.0, 20.0, 120.0)
    pos = _prepare(sim, angles)
    cam = Camera(sim.urls["camera"], name="camera", timeout=0.5)
    assert cam.config()["width"] == 320
    cam.set_exposure(0.25)
    t = cam.trigger(5)
    assert cam.trigger(5) <= t           # idempotent: the same id is not exposed twice
    cam.wait_idle(timeout=3 * t + 2, poll=0.005)
    for _ in range(200):
        try:
            data = cam.data(5)
            break
        except DeviceRefused as exc:
            assert exc.code == "NOTREADY"
            time.sleep(0.01)
    truth = cam.meta(5)
    assert np.allclose([truth[k] for k in ("theta_l", "phi_l", "theta_v", "phi_v")], angles, atol=1e-6)
    p = tmp_path / "f.dng"
    p.write_bytes(data)
    with rawpy.imread(str(p)) as r:
        raw = r.raw_image_visible.copy()
    assert raw.shape == (240, 320) and raw.max() <= 4095 and raw.min() >= 0
    # markers found in the demosaiced green channel sit where the truth homography puts them
    g = cv2.cvtColor(raw, cv2.COLOR_BayerRG2RGB)[..., 1].astype(float)
    g8 = np.clip((g - 256) / (g.max() - 256) * 255, 0, 255).astype(np.uint8)
    spec = HolderSpec()
    corners, ids, _ = cv2.aruco.ArucoDetector(spec.aruco_dictionary()).detectMarkers(g8)
    assert ids is not None and len(ids) >= 10
    H = np.array(truth["homography_mm_to_px"])
    mc = spec.marker_corners_mm()
    errs = []
    for c, i in zip(corners, ids.ravel()):
        q = (H @ np.c_[mc[int(i)], np.ones(4)].T).T
        errs.append(np.abs(q[:, :2] / q[:, 2:] - c[0]).max())
    assert max(errs) < 2.0
    with pytest.raises(DeviceRefused, match="NOFRAME"):
        cam.data(99)


def test_rig_sim_runs_as_a_separate_process():
    proc = subprocess.Popen([sys.executable, "-m", "btfstudio", "rig-sim", "--time-scale", "0.01", "--frame",
                             "64x48", "--watch-stdin"], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        info = json.loads(proc.stdout.readline())
        assert set(info["urls"]) == {"robot", "rail", "lamp", "camera"}
        assert all(u.startswith("socket://127.0.0.1:") for u in info["urls"].values())
        with MotionController(info["urls"]["rail"], name="rail", timeout=1.0) as rail:
            assert rail.idn()["model"] == "GMC-3" and rail.axes() == ["angle"]
            assert rail.limits() == {"angle": (-5.0, 175.0)}
    finally:
        proc.stdin.close()           # the simulator exits when its parent's pipe closes
        assert proc.wait(timeout=10) == 0


def test_pty_transport():
    s = RigSimulator("bonn", transport="pty", time_scale=0.01, renderer=_flat, sensor=SensorSpec(width=16, height=12))
    urls = s.start()
    try:
        assert urls["lamp"].startswith("/dev/")
        with Lamp(urls["lamp"], name="lamp", timeout=0.5) as lamp:
            assert lamp.idn()["model"] == "HMI-575"
            lamp.on()
            assert lamp.status()["state"] in ("WARMING", "READY")
    finally:
        s.stop()


def test_fault_spec_parsing():
    faults, seed = parse_faults("drop=0.1,garble@camera=#3,disconnect@robot:MOVE=#5/0.5,seed=4")
    assert seed == 4 and [(f.kind, f.device, f.prob, f.at, f.word) for f in faults] == [
        ("drop", None, 0.1, None, None), ("garble", "camera", None, 3, None), ("disconnect", "robot", None, 5, "MOVE")]
    assert faults[2].duration == 0.5
    for bad in ("explode=0.1", "drop=2", "drop", "down=0.5", "seed=x"):
        with pytest.raises(InputError, match="--faults"):
            parse_faults(bad)


def test_drivers_survive_injected_link_faults():
    s = RigSimulator("bonn", time_scale=0.01, renderer=_flat, sensor=SensorSpec(width=16, height=12),
                     faults="drop@lamp=#2,garble@lamp=#4,disconnect@lamp=#6/0.3,delay@lamp=#8/0.3")
    s.start()
    try:
        lamp = Lamp(s.urls["lamp"], name="lamp", timeout=0.15, reconnect_s=3.0)
        for _ in range(8):
            assert lamp.status()["state"] in ("OFF", "WARMING", "READY")
        st = lamp.stats
        assert st["timeouts"] >= 2 and st["garbled"] >= 1 and st["reconnects"] >= 1
        time.sleep(0.3)
        assert lamp.status()["state"] == "OFF"
        assert lamp.stats["stale"] >= 1          # the delayed reply arrived late and was discarded
        assert [k for _, k, _ in s.faults.log] == ["drop", "garble", "disconnect", "delay"]
    finally:
        s.stop()


def test_mount_error_is_in_the_truth(tmp_path):
    """A holder mounted off-centre and turned: the truth homography still matches the markers in the frame,
    the nominal (commanded) homography does not, and the true φ differs from the planned one by the turn."""
    from btfstudio.hardware.capture import open_session, run_capture
    out = tmp_path / "m"
    res = run_capture(out, plan="rings:0/1,40/2", subset=3, frame=(320, 240), size=16, time_scale=0.002,
                      order="nn", mount_error=(3.0, -2.0, 1.5))
    assert res["state"] == "done"
    spec = HolderSpec()
    mc = spec.marker_corners_mm()
    for r in open_session(out).frames():
        with rawpy.imread(str(out / r["file"])) as raw:
            m = raw.raw_image_visible.copy()
        g = cv2.cvtColor(m, cv2.COLOR_BayerRG2RGB)[..., 1].astype(float)
        g8 = np.clip((g - 256) / (g.max() - 256) * 255, 0, 255).astype(np.uint8)
        corners, ids, _ = cv2.aruco.ArucoDetector(spec.aruco_dictionary()).detectMarkers(g8)
        assert ids is not None and len(ids) >= 8

        def err(H):
            H = np.asarray(H)
            e = []
            for c, i in zip(corners, ids.ravel()):
                q = (H @ np.c_[mc[int(i)], np.ones(4)].T).T
                e.append(np.abs(q[:, :2] / q[:, 2:] - c[0]).max())
            return max(e)
        assert err(r["truth"]["homography_mm_to_px"]) < 2.0
        assert err(r["nominal_homography"]) > 4.0
        if r["theta_l"] > 0:      # directional light: exactly the turn
            dphi = (r["truth"]["phi_l"] - r["phi_l"] + 180) % 360 - 180
            assert dphi == pytest.approx(-1.5, abs=1e-6)
        if r["theta_v"] > 0:      # the view also sees the holder centre 3.6 mm off the rig centre
            dphi = (r["truth"]["phi_v"] - r["phi_v"] + 180) % 360 - 180
            assert dphi == pytest.approx(-1.5, abs=0.3)
