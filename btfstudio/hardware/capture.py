"""The capture engine and the capture session folder.

Session folder layout (stable: the rectification stage reads it with :mod:`btfstudio.core.rectify.session`,
the read side of this module, which needs no hardware package)
---------------------------------------------------------------
::

    SESSION/
      session.json     what was planned: format/version, the plan (samplings, pairs in capture order, their
                       angles and device positions), the rig (name + TOML text), material, camera settings
                       (exposure, frame size), simulator settings when simulated, creation time
      rig.toml         the rig file used
      journal.jsonl    append-only, one JSON record per line, each flushed and fsynced before the engine
                       goes on; every record has "event" and "time" (unix seconds)
      frames/NNNNN.dng one raw frame per plan position NNNNN (capture order), written to a temporary name,
                       fsynced and renamed, *then* journalled
      .lock            held (flock) while an engine runs on the session

Journal events: ``start`` (a run begins: resumed, planned, already captured), ``frame`` (below),
``fault`` (a device error and the recovery attempt), ``pause`` (with ``reason``), ``abort``, ``done``.
A ``frame`` record holds: ``index`` (plan position), ``view``, ``light`` (indices into the plan's view and
light samplings, -1 for custom lists), planned ``theta_l, phi_l, theta_v, phi_v`` (degrees), ``file``
(relative path), ``sha256``, ``bytes``, ``exposure_s``, ``commanded`` and ``reported`` device positions
({device: {axis: degrees}}), ``reported_angles`` (forward kinematics of the reported positions), ``t_start``,
``t_trigger``, ``t_done`` (unix seconds), ``attempts``, ``frame_id`` (camera trigger id), ``rig`` (name, file
and SHA-256 of the rig file the frame was taken with),
``nominal_homography`` (holder mm -> raw px predicted from the *commanded* positions, the rig geometry and the
camera model ``camera.K`` of session.json; None without a model) and ``truth``: the
simulator's ground truth (``homography_mm_to_px`` 3x3 holder mm -> raw px, ``pose``, true angles, ``K``,
lamp level ...) or None for a real camera.

Crash safety: a frame counts as captured when its journal record exists *and* its file has that checksum.
A kill at any moment leaves either no file, a temporary file (ignored and removed), a renamed file without a
record (taken again, overwriting it), or a file and its record; a partial last journal line is cut off on
the next open. So ``btfstudio capture --resume SESSION`` loses no frame and takes none twice. (A frame whose
file was later lost or damaged is taken again; its new record carries ``"replaces": true``.)

Faults: a :class:`~btfstudio.core.errors.DeviceError` (after the drivers' own retries) suspends the frame;
the engine journals it, recovers (reconnect, clear a stall and re-home, re-light the lamp) and retries up to
``max_retries`` times with a growing wait, then pauses with the reason. Pause, resume (run again) and abort
are also operator requests (:meth:`CaptureEngine.request_pause`, :meth:`CaptureEngine.request_abort`).
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import os
import time
from pathlib import Path

import numpy as np

from ..core.atomic import atomic_dir, json_default, write_bytes, write_json
from ..core.errors import Cancelled, DeviceError, InputError
from ..core.rectify.session import FORMAT, CaptureSession, JournalReader, describe_session, is_session  # noqa: F401
from .drivers import Camera, DeviceRefused, Lamp, MotionController
from .kinematics import Rig, load_rig
from .plans import Plan, make_plan

__all__ = ["Session", "Journal", "create_session", "open_session", "is_session", "RigConnection",
           "CaptureEngine", "describe_session", "run_capture", "FORMAT"]

VERSION = 1


# ---------------------------------------------------------------------- journal

class Journal(JournalReader):
    """Append-only JSON-lines file; every append is flushed and fsynced (the reading is
    :class:`btfstudio.core.rectify.session.JournalReader`'s)."""

    def repair(self) -> int:
        """Cut a partial last line (a record cut short by a crash); returns the bytes removed."""
        if not self.path.exists():
            return 0
        size = self.path.stat().st_size
        if size == 0:
            return 0
        with open(self.path, "rb+") as fh:
            fh.seek(max(0, size - 1))
            if fh.read(1) == b"\n":
                return 0
            fh.seek(0)
            data = fh.read()
            keep = data.rfind(b"\n") + 1
            fh.truncate(keep)
            fh.flush()
            os.fsync(fh.fileno())
            return size - keep

    def append(self, record: dict) -> None:
        record = {"time": time.time(), **record}
        line = (json.dumps(record, separators=(",", ":"), default=_json_default) + "\n").encode()
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            os.write(fd, line)
            os.fsync(fd)
        finally:
            os.close(fd)


def _json_default(o):
    """Journal records never fail to serialise: numpy values and paths as JSON, anything else as text."""
    try:
        return json_default(o)
    except TypeError:
        return str(o)


# ---------------------------------------------------------------------- session

class Session(CaptureSession):
    """A capture session folder (see the module docstring): the read side of
    :class:`btfstudio.core.rectify.session.CaptureSession` plus the plan and rig objects and a journal that
    appends."""

    journal_class = Journal

    def __init__(self, path):
        super().__init__(path)
        self.plan = Plan.from_dict(self.meta["plan"])

    @property
    def rig(self) -> Rig:
        return load_rig(self.meta["rig"]["config"])


def open_session(path) -> Session:
    """Open an existing capture session folder."""
    return Session(path)


def create_session(path, plan: Plan, rig: Rig, *, material: str | None = None, exposure_s: float | None = None,
                   camera: dict | None = None, sim: dict | None = None, time_scale: float = 1.0,
                   holder: dict | None = None, notes: str = "") -> Session:
    """Create a new session folder for ``plan`` on ``rig`` (the folder must not hold a session yet)."""
    path = Path(path)
    if is_session(path):
        raise InputError(path, "a new session folder (use --resume to continue this one)", "an existing session")
    if path.exists():
        if not path.is_dir() or any(path.iterdir()):
            raise InputError(path, "an empty or new folder for the session", "a folder with other files")
        path.rmdir()
    toml_text = rig.to_toml_text()
    meta = {"format": FORMAT, "version": VERSION, "created": time.time(),
            "plan": plan.to_dict(), "planned_duration": plan.duration(rig),
            "rig": {"name": rig.name, "source": rig.source, "config": rig.config, "toml": toml_text},
            "material": material, "exposure_s": float(exposure_s if exposure_s is not None
                                                      else rig.timing["exposure_s"]),
            "camera": camera or {}, "sim": sim, "time_scale": float(time_scale), "holder": holder,
            "notes": notes}
    # built in a temporary folder and renamed: a crash leaves either no session or a complete one
    with atomic_dir(path) as tmp:
        (tmp / "frames").mkdir()
        write_bytes(tmp / "rig.toml", toml_text.encode())
        write_json(tmp / "session.json", meta)
    return Session(path)


# ---------------------------------------------------------------------- devices

class RigConnection:
    """Drivers for every device of a rig, from {device: url}.

    Parameters
    ----------
    rig : Rig
    urls : dict
        device -> pyserial URL (motion devices named as in the rig, plus ``lamp`` and ``camera``).
    timeout, retries, reconnect_s : driver settings (see :class:`~btfstudio.hardware.drivers.Instrument`).
    """

    def __init__(self, rig: Rig, urls: dict, *, timeout: float = 1.0, retries: int = 4, reconnect_s: float = 5.0):
        self.rig = rig
        missing = [d for d in [*rig.devices, "lamp", "camera"] if d not in urls]
        if missing:
            raise InputError(f"rig {rig.name} devices", f"URLs for {[*rig.devices, 'lamp', 'camera']}",
                             f"none for {missing}")
        kw = dict(timeout=timeout, retries=retries, reconnect_s=reconnect_s)
        self.urls = dict(urls)
        self.motion = {}
        try:
            for d in rig.devices:
                self.motion[d] = MotionController(urls[d], name=d, **kw)
            self.lamp = Lamp(urls["lamp"], name="lamp", **kw)
            self.camera = Camera(urls["camera"], name="camera", **kw)
        except Exception as exc:
            self.close()
            import serial
            if isinstance(exc, (serial.SerialException, OSError)):
                raise DeviceError(f"rig {rig.name}", "devices answering at the configured URLs", str(exc)) from None
            raise

    def close(self) -> None:
        for d in list(self.motion.values()) + [getattr(self, "lamp", None), getattr(self, "camera", None)]:
            if d is not None:
                d.close()

    def status(self) -> dict:
        """Status of every device ({name: dict}, or {'error': ...})."""
        out = {}
        for name, drv in [*self.motion.items(), ("lamp", self.lamp), ("camera", self.camera)]:
            try:
                st = drv.status()
                if name in self.motion:
                    st["position"] = drv.position()
                out[name] = st
            except DeviceError as exc:
                out[name] = {"error": str(exc)}
        return out

    def stats(self) -> dict:
        return {name: dict(drv.stats) for name, drv in [*self.motion.items(), ("lamp", self.lamp),
                                                          ("camera", self.camera)]}

    def home(self, timeout_scale: float = 1.0, poll: float = 0.02) -> None:
        ts = [ctrl.home() for ctrl in self.motion.values()]
        for ctrl, t in zip(self.motion.values(), ts):
            ctrl.wait_idle(timeout=3 * t + 5.0 * timeout_scale + 1.0, poll=poll)


# ---------------------------------------------------------------------- engine

class CaptureEngine:
    """Runs a session's plan on a connected rig, frame by frame, with a checkpoint per frame.

    Parameters
    ----------
    session : Session
    rig : RigConnection
    progress : Progress, optional
        Receives (done, total, message); its cancellation pauses the run.
    max_retries : int
        Recovery attempts per frame before pausing.
    retry_wait_s : float
        First wait before a retry (doubles each time; wall-clock seconds).
    time_scale : float
        The simulator's time scale, applied to the engine's own settle wait (1 for a real rig).
    poll_s : float
        Status polling interval.
    position_tolerance_deg : float
        Largest accepted difference between commanded and reported positions.
    verify : bool or "auto"
        Check the SHA-256 of frames already on disk when resuming (see :meth:`Session.captured`).
    overlap_readout : bool, optional
        Start the move to the next frame as soon as the exposure ends, while the camera reads out (default:
        the rig's ``[timing] overlap_readout``). The frame's pose was fixed at the trigger, so this is safe.
    on_event : callable(dict), optional
        Called with every journal record (and ``{"event": "preview", ...}`` after each frame).
    """

    def __init__(self, session: Session, rig: RigConnection, *, progress=None, max_retries: int = 3,
                 retry_wait_s: float = 0.2, time_scale: float = 1.0, poll_s: float = 0.02,
                 position_tolerance_deg: float = 1e-3, verify="auto", overlap_readout: bool | None = None,
                 on_event=None):
        self.session = session
        self.rig = rig
        self.kin = session.rig
        self.progress = progress
        self.max_retries = int(max_retries)
        self.retry_wait_s = float(retry_wait_s)
        self.time_scale = float(time_scale)
        self.poll_s = float(poll_s)
        self.tol = float(position_tolerance_deg)
        self.verify = verify
        self.on_event = on_event
        self._pause = False
        self._abort = False
        self.state = "idle"
        self.reason = ""
        self.overlap = bool(self.kin.timing["overlap_readout"] if overlap_readout is None else overlap_readout)
        self.exposure_s = float(session.meta.get("exposure_s", self.kin.timing["exposure_s"]))
        toml = session.meta.get("rig", {}).get("toml", "")
        self._rig_ref = {"name": self.kin.name, "file": "rig.toml",
                         "sha256": hashlib.sha256(toml.encode()).hexdigest()}
        self._ready = False

    # ---------------------------------------------------------------- operator requests
    def request_pause(self) -> None:
        """Pause after the current frame (run() returns with state 'paused'; run again to resume)."""
        self._pause = True

    def request_abort(self) -> None:
        """Stop after the current frame and journal an abort."""
        self._abort = True

    # ---------------------------------------------------------------- helpers
    def _log(self, record: dict) -> None:
        self.session.journal.append(record)
        if self.on_event is not None:
            try:
                self.on_event(record)
            except Exception:
                pass

    def _sleep(self, physical_s: float) -> None:
        if physical_s > 0:
            time.sleep(physical_s * self.time_scale)

    def _prepare(self) -> None:
        """Home the motion devices, switch the lamp on and wait for it, set the exposure."""
        self.rig.home(timeout_scale=self.time_scale, poll=self.poll_s)
        t = self.rig.lamp.on()
        self.rig.lamp.wait_ready(timeout=3 * t + 2.0, poll=self.poll_s)
        self.rig.camera.set_exposure(self.exposure_s)
        self._ready = True

    def _recover(self, exc: Exception) -> None:
        """Bring the rig back to a usable state after a fault (raises DeviceError when it cannot)."""
        for name, ctrl in self.rig.motion.items():
            st = ctrl.status()
            if st.get("state") == "STALLED" or st.get("homed") in ("0", 0):
                ctrl.clear()
                t = ctrl.home()
                ctrl.wait_idle(timeout=3 * t + 2.0, poll=self.poll_s)
            elif st.get("state") != "IDLE":
                ctrl.stop()
        st = self.rig.lamp.status()
        if st.get("state") != "READY":
            t = self.rig.lamp.on()
            self.rig.lamp.wait_ready(timeout=3 * t + 2.0, poll=self.poll_s)
        self.rig.camera.set_exposure(self.exposure_s)

    def _nominal_homography(self, positions: dict):
        """Holder mm -> raw px predicted from the rig geometry and the camera model in session.json
        (``camera.K``) for ``positions``, or None without a camera model."""
        cam = self.session.meta.get("camera") or {}
        if "K" not in cam:
            return None
        from .sim.camera import holder_homography, look_at
        pose = self.kin.pose(positions)
        Rwc, C = look_at(pose.camera_pos_mm, cam.get("up", (0.0, 0.0, 1.0)))
        return holder_homography(np.asarray(cam["K"], float), Rwc, C, pose.R).tolist()

    def _premove(self, next_k: int) -> None:
        """Start the move to frame ``next_k`` while the camera reads out (the exposure is over)."""
        t_end = time.monotonic() + 3 * self.exposure_s * self.time_scale + 2.0
        with contextlib.suppress(DeviceError):   # a fault here shows up (and is handled) at the next frame
            while self.rig.camera.status().get("state") == "EXPOSING":
                if time.monotonic() > t_end:
                    return
                time.sleep(self.poll_s)
            for d, axes in self.session.plan.position_dict(next_k).items():
                self.rig.motion[d].move(**axes)

    def _take(self, k: int, attempt: int, next_k: int | None = None) -> dict:
        plan = self.session.plan
        t_start = time.time()
        cmd = plan.position_dict(k)
        ts = {d: self.rig.motion[d].move(**axes) for d, axes in cmd.items()}
        for d, t in ts.items():
            self.rig.motion[d].wait_idle(timeout=3 * t + 2.0, poll=self.poll_s)
        reported = {d: self.rig.motion[d].position() for d in cmd}
        for d, axes in cmd.items():
            for a, v in axes.items():
                if abs(reported[d].get(a, np.inf) - v) > self.tol:
                    raise DeviceError(d, f"axis {a} at {v:.6g}° (within {self.tol:g}°)",
                                      f"{reported[d].get(a)}° after the move")
        self._sleep(self.kin.timing["settle_s"])
        lamp = self.rig.lamp.status()
        if lamp.get("state") != "READY":
            raise DeviceError("lamp", "state READY before the exposure", f"{lamp}")
        cam = self.rig.camera
        fid = k * 16 + (attempt % 16) + 1
        t_trig = time.time()
        t = cam.trigger(fid)
        if next_k is not None and self.overlap:
            self._premove(next_k)
        cam.wait_idle(timeout=3 * t + 2.0, poll=self.poll_s)
        data = None
        t_end = time.monotonic() + 2.0 + 3 * t
        while True:
            try:
                data = cam.data(fid)
                break
            except DeviceRefused as exc:
                if exc.code != "NOTREADY" or time.monotonic() > t_end:
                    raise
                time.sleep(self.poll_s)
        truth = cam.meta(fid)
        rel = self.session.frame_file(k)
        write_bytes(self.session.path / rel, data)
        try:
            ang = self.kin.angles(reported)
        except InputError:
            ang = None
        rec_nominal = self._nominal_homography(cmd)
        rec = {"event": "frame", "index": int(k), "view": int(plan.view_index[k]), "light": int(plan.light_index[k]),
               "theta_l": float(plan.angles[k, 0]), "phi_l": float(plan.angles[k, 1]),
               "theta_v": float(plan.angles[k, 2]), "phi_v": float(plan.angles[k, 3]),
               "file": rel, "sha256": hashlib.sha256(data).hexdigest(), "bytes": len(data),
               "exposure_s": self.exposure_s, "commanded": cmd, "reported": reported,
               "reported_angles": ang, "t_start": t_start, "t_trigger": t_trig, "t_done": time.time(),
               "attempts": attempt + 1, "frame_id": fid, "rig": self._rig_ref, "nominal_homography": rec_nominal,
               "truth": truth}
        with contextlib.suppress(DeviceError):
            cam.delete(fid)
        return rec

    # ---------------------------------------------------------------- run
    def run(self) -> dict:
        """Capture every frame not captured yet. Returns a summary with ``state`` 'done', 'paused' or
        'aborted' (and ``reason``)."""
        s = self.session
        s.journal.repair()
        for tmp in s.frames_dir.glob(".*.tmp"):
            with contextlib.suppress(OSError):
                tmp.unlink()
        lock = _SessionLock(s.path / ".lock")
        with lock:
            return self._run()

    def _run(self) -> dict:
        s = self.session
        plan = s.plan
        done = s.captured(verify=self.verify)
        todo = [k for k in range(len(plan)) if k not in done]
        self._journalled = {int(r["index"]) for r in s.frame_records()}
        self._pause = self._abort = False
        self._log({"event": "start", "planned": len(plan), "captured": len(done), "remaining": len(todo),
                   "resumed": bool(done) or any(r.get("event") == "start" for r in s.records())})
        self.state = "running"
        n_done = len(done)
        t0 = time.monotonic()
        self._report(n_done, len(plan), "preparing the rig")
        for i, k in enumerate(todo):
            next_k = todo[i + 1] if i + 1 < len(todo) else None
            if self._abort:
                return self._finish("aborted", "aborted by the operator", n_done)
            if self._pause:
                return self._finish("paused", "paused by the operator", n_done)
            attempt = 0
            while True:
                try:
                    if not self._ready:
                        self._prepare()
                    rec = self._take(k, attempt, None if (self._pause or self._abort) else next_k)
                    break
                except Cancelled:
                    return self._finish("paused", "paused by the operator", n_done)
                except DeviceError as exc:
                    attempt += 1
                    self._log({"event": "fault", "index": int(k), "attempt": attempt, "error": str(exc),
                               "type": type(exc).__name__})
                    if attempt > self.max_retries:
                        return self._finish("paused", f"device fault at frame {k} after {attempt} tries: {exc}",
                                            n_done)
                    time.sleep(self.retry_wait_s * 2 ** (attempt - 1))
                    try:
                        self._recover(exc)
                    except DeviceError as exc2:
                        self._log({"event": "fault", "index": int(k), "attempt": attempt,
                                   "error": f"recovery failed: {exc2}", "type": type(exc2).__name__})
                        self._ready = False
            if k in self._journalled:
                rec["replaces"] = True     # its earlier file was missing or damaged
            self._log(rec)
            n_done += 1
            if self.on_event is not None:
                with contextlib.suppress(Exception):
                    self.on_event({"event": "preview", "index": k, "path": str(s.path / rec["file"])})
            rate = (time.monotonic() - t0) / max(1, n_done - len(done))
            if self.progress is not None and hasattr(self.progress, "t0"):
                # the bar's ETA is elapsed/fraction - elapsed: re-base its clock on this run's rate, so that
                # frames captured before a resume do not make the ETA look short
                self.progress.t0 = time.monotonic() - rate * n_done
            self._report(n_done, len(plan), f"frame {k} θl={rec['theta_l']:g} φl={rec['phi_l']:g} "
                         f"θv={rec['theta_v']:g} φv={rec['phi_v']:g}")
        return self._finish("done", "", n_done)

    def _report(self, done, total, msg) -> None:
        if self.progress is not None:
            try:
                self.progress.update(done, total, msg)
            except Cancelled:
                self._pause = True

    def _finish(self, state: str, reason: str, n_done: int) -> dict:
        self.state, self.reason = state, reason
        ev = {"done": "done", "paused": "pause", "aborted": "abort"}[state]
        rec = {"event": ev, "captured": n_done, "planned": len(self.session.plan)}
        if reason:
            rec["reason"] = reason
        self._log(rec)
        return {"state": state, "reason": reason, "captured": n_done, "planned": len(self.session.plan),
                "session": str(self.session.path)}


class _SessionLock:
    def __init__(self, path):
        self.path = Path(path)
        self.fd = None

    def __enter__(self):
        import fcntl
        self.fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(self.fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(self.fd)
            self.fd = None
            raise InputError(self.path.parent, "a session no other capture is running on", "it is locked") from None
        return self

    def __exit__(self, *exc):
        import fcntl
        if self.fd is not None:
            fcntl.flock(self.fd, fcntl.LOCK_UN)
            os.close(self.fd)


# ---------------------------------------------------------------------- one call

def _sim_camera_model(kin: Rig, frame) -> dict:
    """The simulated camera's nominal model: frame size, intrinsics K and the image up direction."""
    from ..core.rectify.holder import HolderSpec
    from .sim.camera import SensorSpec, intrinsics
    sensor = SensorSpec(width=int(frame[0]), height=int(frame[1]))
    return {"frame": [sensor.width, sensor.height], "K": intrinsics(sensor, HolderSpec(), kin.radius).tolist(),
            "up": [0.0, 0.0, 1.0]}


def run_capture(out, *, plan="sparse", rig="bonn", sim: bool = True, resume: bool = False, urls: dict | None = None,
                material: str = "leather", size: int = 64, seed: int = 0, frame=(480, 360), time_scale: float = 0.01,
                faults: str | None = None, renderer: str | None = None, mount_error=(0.0, 0.0, 0.0),
                exposure_s: float | None = None,
                order: str = "optimize", order_time_s: float = 3.0, subset: int | None = None,
                max_retries: int = 3, retry_wait_s: float = 0.2, timeout: float | None = None,
                reconnect_s: float | None = None, progress=None, on_event=None, engine_hook=None) -> dict:
    """Create (or resume) a session and capture it, on the simulated rig or on devices at ``urls``.

    When resuming, the plan, rig and simulator settings come from the session (``faults`` may be
    changed). ``engine_hook(engine)`` is called once the engine exists (the GUI keeps it to pause/abort).
    Returns the engine summary plus ``describe_session`` figures and driver statistics.
    """
    from ..core.rectify.holder import HolderSpec
    from .sim.camera import SensorSpec
    from .sim.server import RigSimulator
    out = Path(out)
    if resume:
        session = open_session(out)
        simcfg = session.meta.get("sim")
        if sim and simcfg is None and urls is None:
            raise InputError(out, "a simulated session to resume with --sim", "a session of real devices "
                             "(pass --rig RIG.toml with its [devices])")
        kin = session.rig
    else:
        kin = load_rig(rig)
        p = make_plan(kin, plan, order=order, time_limit_s=order_time_s, subset=subset, seed=seed,
                      skip_unreachable=True)
        simcfg = {"material": material, "size": int(size), "seed": int(seed), "frame": [int(frame[0]), int(frame[1])],
                  "time_scale": float(time_scale), "faults": faults, "renderer": renderer,
                  "mount_error": [float(x) for x in mount_error]} if sim else None
        session = create_session(out, p, kin, material=material if sim else None, exposure_s=exposure_s,
                                 camera=_sim_camera_model(kin, frame) if sim else {}, sim=simcfg, time_scale=time_scale,
                                 holder=HolderSpec().to_dict() if sim else None)
    simulator = None
    try:
        if sim and urls is None:
            cfg = dict(simcfg)
            if faults is not None:
                cfg["faults"] = faults
            simulator = RigSimulator(kin, material=cfg["material"], size=cfg["size"], seed=cfg["seed"],
                                     sensor=SensorSpec(width=cfg["frame"][0], height=cfg["frame"][1]),
                                     time_scale=cfg["time_scale"], faults=cfg.get("faults"),
                                     renderer=cfg.get("renderer"), mount_error=cfg.get("mount_error", (0, 0, 0)))
            urls = simulator.start()
            ts = cfg["time_scale"]
        else:
            urls = urls or kin.device_urls
            if resume:
                ts = float(session.meta.get("time_scale") or (simcfg or {}).get("time_scale", 1.0))
            else:
                ts = float(time_scale)
        t_out = timeout if timeout is not None else max(0.2, min(1.0, 20 * ts + 0.1))
        conn = RigConnection(kin, urls, timeout=t_out,
                             reconnect_s=reconnect_s if reconnect_s is not None else max(1.0, 3 * t_out))
        try:
            eng = CaptureEngine(session, conn, progress=progress, max_retries=max_retries, retry_wait_s=retry_wait_s,
                                time_scale=ts, poll_s=min(0.02, max(0.002, 0.5 * ts)), on_event=on_event)
            if engine_hook is not None:
                engine_hook(eng)
            t0 = time.monotonic()
            res = eng.run()
            res["seconds"] = time.monotonic() - t0
            res["driver_stats"] = conn.stats()
        finally:
            conn.close()
    finally:
        if simulator is not None:
            res_faults = list(simulator.faults.log)
            simulator.stop()
        else:
            res_faults = []
    res.update({k: v for k, v in describe_session(session).items() if k in ("planned", "captured", "missing",
                                                                          "duplicates")})
    res["faults_injected"] = len(res_faults)
    res["planned_duration_h"] = session.meta.get("planned_duration", {}).get("total_h")
    return res
