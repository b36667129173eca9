"""A Qt-free model of the rig for interactive use (the Capture panel is a view over it).

:class:`RigController` connects to the simulated rig (started in this process) or to devices at given
URLs, monitors device status in a background thread, jogs and homes axes, estimates plan durations and runs
captures on the connected devices with the :class:`~btfstudio.hardware.capture.CaptureEngine` (pause,
resume, abort). Drivers serialise their commands, so the monitor and a running capture share them safely.
"""
from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np

from ..core.errors import DeviceError, InputError
from ..core.rectify.holder import HolderSpec
from .capture import CaptureEngine, RigConnection, _sim_camera_model, create_session, is_session, open_session
from .kinematics import load_rig
from .plans import make_plan

__all__ = ["RigController", "plan_estimate", "preview_rgb8"]


def plan_estimate(rig="bonn", plan: str = "sparse", subset: int | None = None, seed: int = 0) -> dict:
    """Frames and planned duration of a plan on a rig (nearest-neighbour order, for a quick estimate)."""
    kin = load_rig(rig)
    p = make_plan(kin, plan, order="nn", subset=subset, seed=seed, skip_unreachable=True)
    d = p.duration(kin)
    d.update(skipped=len(p.skipped), plan=plan, naive_motion_s=p.ordering["naive_motion_s"])
    return d


def preview_rgb8(path, max_side: int = 640) -> np.ndarray:
    """A display image (uint8 RGB) of a raw frame: bilinear demosaic (half-size for frames over 2 Mpx),
    as-shot white balance, scaled to its 99.5th percentile, sRGB."""
    from ..core.colour import to_srgb8
    from ..core.rectify.raw import read_raw
    import tifffile
    with tifffile.TiffFile(str(path)) as tf:
        big = tf.pages[0].shape[0] * tf.pages[0].shape[1] > 2_000_000
    fr = read_raw(path, demosaic="half" if big else "bilinear", colour="wb")
    img = fr.image / max(1e-6, float(np.percentile(fr.image, 99.5)))
    rgb = to_srgb8(np.clip(img, 0, 1))
    step = max(1, int(np.ceil(max(rgb.shape[:2]) / max_side)))
    return np.ascontiguousarray(rgb[::step, ::step])


class RigController:
    """Connection, status, jog/home and captures for one rig.

    Parameters
    ----------
    rig : str
        Built-in rig name or TOML path.
    sim : bool
        Start the simulated rig (in this process) on connect; else use ``urls`` or the rig's ``[devices]``.
    urls : dict, optional
        {device: url} of real devices (or of a ``btfstudio rig-sim`` process).
    material, size, seed, frame, time_scale, faults :
        Simulator settings (see :class:`~btfstudio.hardware.sim.server.RigSimulator`).
    """

    def __init__(self, rig="bonn", *, sim: bool = True, urls: dict | None = None, material: str = "leather",
                 size: int = 64, seed: int = 0, frame=(480, 360), time_scale: float = 0.01,
                 faults: str | None = None, timeout: float | None = None):
        self.kin = load_rig(rig)
        self.sim_enabled = bool(sim)
        self.urls = dict(urls or {})
        self.material, self.size, self.seed = material, int(size), int(seed)
        self.frame = (int(frame[0]), int(frame[1]))
        self.time_scale = float(time_scale) if sim else 1.0
        self.faults = faults
        self.timeout = timeout
        self.simulator = None
        self.conn: RigConnection | None = None
        self.engine: CaptureEngine | None = None
        self.status: dict = {}
        self.status_time = 0.0
        self._monitor: threading.Thread | None = None
        self._stop = threading.Event()
        self.last_frame: dict | None = None
        self.events: list[dict] = []

    # ---------------------------------------------------------------- connection
    @property
    def connected(self) -> bool:
        return self.conn is not None

    def connect(self) -> dict:
        """Start the simulator (when simulated) and open every device; returns {device: url}."""
        if self.conn is not None:
            return dict(self.conn.urls)
        urls = self.urls or self.kin.device_urls
        if self.sim_enabled:
            from .sim.camera import SensorSpec
            from .sim.server import RigSimulator
            self.simulator = RigSimulator(self.kin, material=self.material, size=self.size, seed=self.seed,
                                          sensor=SensorSpec(width=self.frame[0], height=self.frame[1]),
                                          time_scale=self.time_scale, faults=self.faults)
            urls = self.simulator.start()
        if not urls:
            raise InputError(f"rig {self.kin.name}", "device URLs ([devices] in the rig file) or the simulator",
                             "no URLs")
        t = self.timeout if self.timeout is not None else max(0.2, min(1.0, 20 * self.time_scale + 0.1))
        try:
            self.conn = RigConnection(self.kin, urls, timeout=t, reconnect_s=max(1.0, 3 * t))
        except Exception:
            self._stop_sim()
            raise
        return dict(urls)

    def disconnect(self) -> None:
        self.stop_monitor()
        if self.conn is not None:
            self.conn.close()
            self.conn = None
        self._stop_sim()

    def _stop_sim(self):
        if self.simulator is not None:
            self.simulator.stop()
            self.simulator = None

    def _need(self) -> RigConnection:
        if self.conn is None:
            raise DeviceError(f"rig {self.kin.name}", "a connected rig", "not connected (connect first)")
        return self.conn

    # ---------------------------------------------------------------- status
    def refresh(self) -> dict:
        """Query every device now; returns {device: status dict} (also kept in :attr:`status`)."""
        self.status = self._need().status()
        self.status_time = time.time()
        return self.status

    def start_monitor(self, interval_s: float = 0.5) -> None:
        """Refresh :attr:`status` every ``interval_s`` seconds in a background thread."""
        if self._monitor is not None and self._monitor.is_alive():
            return
        self._stop.clear()

        def loop():
            while not self._stop.is_set():
                try:
                    if self.conn is not None:
                        self.refresh()
                except Exception as exc:   # shown as a status, never raised into the GUI
                    self.status = {"error": {"error": str(exc)}}
                self._stop.wait(interval_s)
        self._monitor = threading.Thread(target=loop, daemon=True, name="rig-monitor")
        self._monitor.start()

    def stop_monitor(self) -> None:
        self._stop.set()
        if self._monitor is not None:
            self._monitor.join(timeout=5)
            self._monitor = None

    # ---------------------------------------------------------------- jog / home
    def home(self, device: str | None = None, progress=None) -> dict:
        """Home one motion device (or all) and wait; returns the positions."""
        conn = self._need()
        devs = [device] if device else list(conn.motion)
        ts = {d: conn.motion[d].home() for d in devs}
        for d, t in ts.items():
            conn.motion[d].wait_idle(timeout=3 * t + 2.0, poll=0.01)
        return {d: conn.motion[d].position() for d in devs}

    def jog(self, device: str, axis: str, delta_deg: float, wait: bool = True) -> dict:
        """Move one axis by ``delta_deg`` (clamped to its limits); returns the device position."""
        conn = self._need()
        if device not in conn.motion:
            raise InputError("jog", f"a motion device among {list(conn.motion)}", repr(device))
        lo, hi = self.kin.devices[device][axis][:2]
        cur = conn.motion[device].position()[axis]
        target = float(np.clip(cur + float(delta_deg), lo, hi))
        t = conn.motion[device].move(**{axis: target})
        if wait:
            conn.motion[device].wait_idle(timeout=3 * t + 2.0, poll=0.01)
        return conn.motion[device].position()

    # ---------------------------------------------------------------- capture
    def capture(self, out, plan: str = "sparse", *, resume: bool = False, subset: int | None = None,
                order: str = "optimize", order_time_s: float = 2.0, max_retries: int = 3, progress=None,
                on_event=None) -> dict:
        """Create (or resume) session ``out`` and capture it on the connected devices."""
        conn = self._need()
        out = Path(out)
        if resume or is_session(out):
            session = open_session(out)
        else:
            p = make_plan(self.kin, plan, order=order, time_limit_s=order_time_s, subset=subset, seed=self.seed,
                          skip_unreachable=True)
            simcfg = None
            if self.sim_enabled:
                simcfg = {"material": self.material, "size": self.size, "seed": self.seed, "frame": list(self.frame),
                          "time_scale": self.time_scale, "faults": self.faults, "renderer": None}
            session = create_session(out, p, self.kin, material=self.material if self.sim_enabled else None,
                                     camera=_sim_camera_model(self.kin, self.frame) if self.sim_enabled else {},
                                     sim=simcfg, time_scale=self.time_scale,
                                     holder=HolderSpec().to_dict() if self.sim_enabled else None)

        def hook(rec):
            self.events.append(rec)
            if rec.get("event") == "frame":
                self.last_frame = rec
            if on_event is not None:
                on_event(rec)
        self.engine = CaptureEngine(session, conn, progress=progress, max_retries=max_retries,
                                    time_scale=self.time_scale, poll_s=min(0.02, max(0.002, 0.5 * self.time_scale)),
                                    on_event=hook)
        res = self.engine.run()
        from .capture import describe_session
        res.update({k: v for k, v in describe_session(session).items()
                    if k in ("planned", "captured", "missing", "duplicates")})
        return res

    def request_pause(self) -> None:
        if self.engine is not None:
            self.engine.request_pause()

    def request_abort(self) -> None:
        if self.engine is not None:
            self.engine.request_abort()
