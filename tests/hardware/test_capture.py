"""Capture engine: sessions, SIGKILL crash/resume, injected faults, operator pause/abort, plans."""
import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rawpy

from btfstudio.commands.info import describe
from btfstudio.core.errors import InputError
from btfstudio.core.geometry import angular_distance, sph_to_vec_deg
from btfstudio.hardware.capture import is_session, open_session, run_capture
from btfstudio.hardware.kinematics import load_rig
from btfstudio.hardware.plans import make_plan, route_time

FAST = dict(frame=(64, 48), size=16, time_scale=0.002, order="nn", retry_wait_s=0.02)


def _check_session(path, planned):
    s = open_session(path)
    recs = s.frame_records()
    idx = [r["index"] for r in recs]
    assert sorted(idx) == list(range(planned)), "exactly one journal record per planned frame"
    for r in recs:
        f = Path(path) / r["file"]
        assert hashlib.sha256(f.read_bytes()).hexdigest() == r["sha256"]
        with rawpy.imread(str(f)) as raw:
            assert raw.raw_image_visible.shape == (48, 64)
        assert r["truth"] is not None and len(r["truth"]["homography_mm_to_px"]) == 3
        for key in ("commanded", "reported", "exposure_s", "t_start", "t_trigger", "t_done"):
            assert key in r
    assert not list((Path(path) / "frames").glob(".*"))
    d = describe(path)
    assert (d["planned"], d["captured"], d["missing"], d["duplicates"]) == (planned, planned, 0, 0)
    return s


def test_core_session_reader_reads_what_the_engine_wrote(tmp_path):
    """core/rectify/session.py (the read side, no hardware import) sees the session as the engine's Session."""
    from btfstudio.core.rectify import session as CS
    out = tmp_path / "s"
    run_capture(out, plan="rings:0/1,40/2", **FAST)
    hw, core = open_session(out), CS.open_session(out)
    assert isinstance(hw, CS.CaptureSession) and type(core) is CS.CaptureSession
    assert list(core.frames()) == list(hw.frames()) and core.captured() == hw.captured()
    assert core.planned == len(hw.plan) == 9 and core.plan_name == hw.plan.name
    assert core.views.name == hw.plan.views.name and np.allclose(core.lights.angles_deg, hw.plan.lights.angles_deg)
    assert CS.describe_session(core) == CS.describe_session(hw) == describe(out)
    assert isinstance(CS.open_session_or_folder(tmp_path), Path) and CS.open_session_or_folder(out).path == out
    with pytest.raises(InputError):
        CS.open_session(tmp_path)
    code = ("import sys; from btfstudio.core.rectify.session import open_session; "
            f"s = open_session({str(out)!r}); n = len(list(s.frames())); "
            "print(n, any(m.startswith('btfstudio.hardware') or m.startswith('btfstudio.commands') for m in sys.modules))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.split() == ["9", "False"]


def test_capture_session_layout_and_info(tmp_path, capsys):
    out = tmp_path / "s"
    res = run_capture(out, plan="rings:0/1,40/2", **FAST)
    assert res["state"] == "done" and res["captured"] == res["planned"] == 9
    s = _check_session(out, 9)
    meta = json.loads((out / "session.json").read_text())
    assert meta["format"] == "btfstudio-capture" and meta["rig"]["name"] == "bonn" and meta["material"] == "leather"
    assert (out / "rig.toml").read_text() == meta["rig"]["toml"]
    frames = list(s.frames())
    assert [f["index"] for f in frames] == list(range(9))
    # the truth angles are the planned ones, and reported positions are the commanded ones
    for f in frames:
        t = f["truth"]
        for a, b in (("theta_l", "phi_l"), ("theta_v", "phi_v")):
            err = angular_distance(sph_to_vec_deg(t[a], t[b]), sph_to_vec_deg(f[a], f[b]))
            assert np.degrees(err) < 1e-5
            err = angular_distance(sph_to_vec_deg(*f["reported_angles"][(0 if a == "theta_l" else 2):][:2]),
                                   sph_to_vec_deg(f[a], f[b]))
            assert np.degrees(err) < 1e-3
    with pytest.raises(InputError, match="--resume"):
        run_capture(out, plan="sparse", **FAST)
    from btfstudio.cli import main
    assert main(["info", str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert {k: info[k] for k in ("planned", "captured", "missing", "duplicates")} == \
        {"planned": 9, "captured": 9, "missing": 0, "duplicates": 0}


def _frames_in_journal(path):
    j = Path(path) / "journal.jsonl"
    if not j.exists():
        return 0
    return sum(1 for line in j.read_bytes().splitlines() if b'"event":"frame"' in line)


def test_sigkill_at_random_moments_then_resume(tmp_path):
    """A sparse capture (32 frames) killed with SIGKILL at 5 random moments, resumed each time with
    `btfstudio capture --resume`, ends with exactly the planned frames, each decodable, none twice."""
    import multiprocessing as mp
    from ._cli import run_cli_quietly
    out = tmp_path / "crash"
    planned = 32  # enough that 5 kills (at most 3 frames and 30 ms apart each) cannot use them all up
    base = ["capture", "--sim", "--plan", "sparse", "--subset", str(planned), "--frame", "64x48", "--size", "16",
            "--time-scale", "0.002", "--order", "nn", "--json"]
    rng = np.random.default_rng(2024)
    # a fork server with the package imported starts each capture process quickly (plain fork is unsafe
    # once this process has used OpenMP); every capture process is still killed with SIGKILL
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(["btfstudio.cli", "btfstudio.hardware.capture", "btfstudio.hardware.sim.server",
                                "btfstudio.core.materials", "btfstudio.commands.capture"])
    kills, moments = 0, []
    while kills < 5:
        argv = base + (["--resume", str(out)] if is_session(out) else ["--out", str(out)])
        n0 = _frames_in_journal(out)
        target = n0 + int(rng.integers(0, 4))          # 0..3 more frames, then a random fraction of a frame
        p = ctx.Process(target=run_cli_quietly, args=(argv,))
        p.start()
        t_end = time.monotonic() + 60
        while p.exitcode is None and _frames_in_journal(out) < target and time.monotonic() < t_end:
            time.sleep(0.001)
        time.sleep(float(rng.uniform(0.0, 0.03)))
        if p.exitcode is not None:
            pytest.fail(f"the capture ended (exit {p.exitcode}) before kill {kills + 1}")
        os.kill(p.pid, signal.SIGKILL)
        p.join()
        assert p.exitcode == -signal.SIGKILL
        kills += 1
        moments.append(_frames_in_journal(out))
    assert _frames_in_journal(out) < planned
    # the last resume runs to the end (exit status 0)
    p = ctx.Process(target=run_cli_quietly, args=(base + ["--resume", str(out)],))
    p.start()
    p.join(120)
    assert p.exitcode == 0
    s = _check_session(out, planned)
    starts = [r for r in s.records() if r["event"] == "start"]
    assert 5 <= len(starts) <= 6, moments


@pytest.mark.parametrize("spec", ["drop=0.08,seed=1", "garble=0.08,seed=2", "delay=0.04/0.25,seed=3",
                                  "disconnect=0.015/0.25,seed=4", "stall=0.25,seed=5"])
def test_each_fault_kind_is_survived(tmp_path, spec):
    out = tmp_path / "f"
    res = run_capture(out, plan="rings:0/1,40/3", subset=10, faults=spec, timeout=0.1, max_retries=4,
                      reconnect_s=1.0, **FAST)
    assert res["faults_injected"] > 0, "the fault must actually strike"
    assert res["state"] == "done", res["reason"]
    _check_session(out, 10)
    kind = spec.split("=")[0]
    stats = {k: sum(d[k] for d in res["driver_stats"].values()) for k in ("timeouts", "garbled", "reconnects")}
    if kind in ("drop", "delay"):
        assert stats["timeouts"] > 0
    if kind == "garble":
        assert stats["garbled"] > 0
    if kind == "disconnect":
        assert stats["reconnects"] > 0
    if kind == "stall":
        faults = [r for r in open_session(out).records() if r["event"] == "fault"]
        assert faults and all("stall" in r["error"].lower() for r in faults)


def test_device_lost_for_good_pauses_clearly_and_resumes(tmp_path):
    out = tmp_path / "down"
    res = run_capture(out, plan="rings:0/1,40/3", subset=10, faults="down@camera:TRIG=#4", timeout=0.1,
                      max_retries=2, reconnect_s=0.3, **FAST)
    assert res["state"] == "paused"
    assert "camera" in res["reason"] and "after 3 tries" in res["reason"]
    n = res["captured"]
    assert n == 3                  # the camera went away at its 4th trigger
    d = describe(out)
    assert (d["captured"], d["missing"], d["duplicates"], d["state"]) == (n, 10 - n, 0, "paused")
    res = run_capture(out, resume=True, faults="", **FAST)      # the camera is back
    assert res["state"] == "done"
    _check_session(out, 10)


def test_operator_pause_resume_and_abort(tmp_path):
    out = tmp_path / "op"
    box = {}

    def hook(engine):
        box["engine"] = engine

    def on_event(rec):
        if rec.get("event") == "frame" and rec["index"] == 2:
            box["engine"].request_pause()
    res = run_capture(out, plan="rings:0/1,40/3", subset=8, engine_hook=hook, on_event=on_event, **FAST)
    assert (res["state"], res["captured"], res["reason"]) == ("paused", 3, "paused by the operator")

    def on_event2(rec):
        if rec.get("event") == "frame" and rec["index"] == 5:
            box["engine"].request_abort()
    res = run_capture(out, resume=True, engine_hook=hook, on_event=on_event2, **FAST)
    assert (res["state"], res["captured"]) == ("aborted", 6)
    assert describe(out)["state"] == "aborted"
    res = run_capture(out, resume=True, **FAST)
    assert res["state"] == "done"
    _check_session(out, 8)


def test_plans_order_and_duration(tmp_path):
    rig = load_rig("bonn")
    naive = make_plan(rig, "sparse", order="given")
    best = make_plan(rig, "sparse", order="optimize", time_limit_s=1.0)
    assert len(best) == len(naive) == 225
    assert sorted(map(tuple, best.angles.tolist())) == sorted(map(tuple, naive.angles.tolist()))
    home = rig.position_vector(rig.home_positions())
    assert route_time(rig, best.positions, home) < 0.6 * route_time(rig, naive.positions, home)
    d = best.duration(rig)
    assert d["frames"] == 225 and d["sequential_s"] == pytest.approx(d["motion_s"] + 225 * d["per_frame_s"], rel=1e-9)
    # moves overlap the 5 s camera readout: at most the sequential time, at least the frames' own time
    assert d["overlap_readout"] and 225 * d["per_frame_s"] < d["total_s"] - d["warmup_s"] < d["sequential_s"]
    cfg = dict(rig.config)
    cfg["timing"] = dict(cfg["timing"], overlap_readout=False)
    seq = load_rig(cfg)
    d2 = make_plan(seq, "sparse", order="optimize", time_limit_s=1.0).duration(seq)
    assert d2["total_s"] == pytest.approx(d2["motion_s"] + 225 * d2["per_frame_s"] + d2["warmup_s"], rel=1e-9)
    # a custom list, with an unreachable pair skipped and reported
    csv = tmp_path / "pairs.csv"
    csv.write_text("# theta_l, phi_l, theta_v, phi_v\n30,0,0,0\n45,90,30,270\n95,0,0,0\n")
    with pytest.raises(InputError, match="θl within"):
        make_plan(rig, str(csv))
    p = make_plan(rig, str(csv), skip_unreachable=True)
    assert len(p) == 2 and len(p.skipped) == 1 and "95" in p.skipped[0]["reason"]
    sub = make_plan(rig, "bonn81", subset=50, seed=3, order="nn")
    assert len(sub) == 50 and sub.views.name == "bonn81"


def test_real_device_path_through_a_rig_file(tmp_path):
    """A rig TOML with [devices] URLs (here: a separately started simulator) is captured without --sim."""
    from btfstudio.hardware.kinematics import load_rig
    from btfstudio.hardware.sim.camera import SensorSpec
    from btfstudio.hardware.sim.server import RigSimulator
    sim = RigSimulator("bonn", sensor=SensorSpec(width=64, height=48), time_scale=0.002, size=16)
    urls = sim.start()
    try:
        cfg = dict(load_rig("bonn").config)
        cfg["devices"] = urls
        toml = tmp_path / "lab.toml"
        toml.write_text(load_rig(cfg).to_toml_text())
        assert load_rig(str(toml)).device_urls == urls
        from btfstudio.cli import main
        out = tmp_path / "real"
        code = main(["capture", "--rig", str(toml), "--plan", "rings:0/1,40/2", "--subset", "4", "--out", str(out),
                     "--time-scale", "0.002", "--order", "nn", "--json"])
        assert code == 0
        s = open_session(out)
        assert s.meta["sim"] is None and s.meta["material"] is None
        assert describe(out)["captured"] == 4
        assert all(r["truth"] is not None for r in s.frames())   # the simulator still answers META?
    finally:
        sim.stop()


def test_a_damaged_frame_is_taken_again_on_resume(tmp_path):
    out = tmp_path / "dmg"
    run_capture(out, plan="rings:0/1,40/2", subset=5, **FAST)
    s = open_session(out)
    victim = list(s.frames())[2]
    f = out / victim["file"]
    data = bytearray(f.read_bytes())
    data[len(data) // 2] ^= 0xFF           # same size, wrong checksum
    f.write_bytes(bytes(data))
    d = describe(out)
    assert (d["captured"], d["missing"]) == (4, 1)
    res = run_capture(out, resume=True, **FAST)
    assert res["state"] == "done"
    s = _check_session_allowing_retake(out, 5)
    assert [r["index"] for r in s.frame_records() if r.get("replaces")] == [victim["index"]]


def _check_session_allowing_retake(path, planned):
    s = open_session(path)
    latest = list(s.frames())
    assert [r["index"] for r in latest] == list(range(planned))
    for r in latest:
        assert hashlib.sha256((Path(path) / r["file"]).read_bytes()).hexdigest() == r["sha256"]
    d = describe(path)
    assert (d["planned"], d["captured"], d["missing"], d["duplicates"]) == (planned, planned, 0, 0)
    return s


@pytest.mark.parametrize("overlap", [True, False])
def test_next_move_overlaps_the_readout(tmp_path, overlap):
    """With overlap, when frame k is journalled the robot is already heading for frame k+1 (its pose was
    fixed at the trigger); without, it still stands at frame k."""
    from btfstudio.hardware.control import RigController
    from btfstudio.hardware.capture import CaptureEngine, create_session, _sim_camera_model
    c = RigController(frame=(64, 48), size=16, time_scale=0.002)
    c.connect()
    try:
        plan = make_plan(c.kin, "rings:0/1,40/2", order="nn", subset=6)
        s = create_session(tmp_path / "o", plan, c.kin, camera=_sim_camera_model(c.kin, (64, 48)), time_scale=0.002)
        seen = []

        def on_event(rec):
            if rec.get("event") == "frame" and rec["index"] + 1 < len(plan):
                seen.append((rec["index"], dict(c.simulator.motion["robot"].target)))
        eng = CaptureEngine(s, c.conn, time_scale=0.002, poll_s=0.002, overlap_readout=overlap, on_event=on_event)
        assert eng.run()["state"] == "done"
        assert len(seen) == len(plan) - 1
        for k, target in seen:
            want = plan.position_dict(k + 1 if overlap else k)["robot"]
            assert target == pytest.approx(want, abs=1e-9)
        _check_session(tmp_path / "o", len(plan))
    finally:
        c.disconnect()
