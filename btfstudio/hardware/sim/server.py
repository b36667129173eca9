"""The simulated rig: every device of a configured rig on its own loopback socket (or pty).

:class:`RigSimulator` builds the devices of a rig (:mod:`btfstudio.hardware.kinematics`): a motion
controller per moving device (sample robot, camera rail or lamp arm), the lamp and the camera, and
serves each on ``socket://127.0.0.1:PORT`` (or a pty ``/dev/pts/N``). The camera renders what it sees
for the *actual* device positions at the moment of the trigger (:mod:`.camera`), so a frame taken while a
motor is still moving or after a stall shows the wrong pose, as on a real rig. ``btfstudio rig-sim``
runs one in its own process and prints the URLs.
"""
from __future__ import annotations

import os
import select
import socket
import threading
import time

import numpy as np

from ...core.rectify.holder import HolderSpec
from ..kinematics import load_rig
from ..protocol import ProtocolError, frame, parse_line
from .camera import Scene, SensorSpec, render_raw
from .devices import CameraSim, LampSim, MotionSim
from .dng import dng_bytes
from .faults import FaultInjector

__all__ = ["RigSimulator", "material_renderer"]


def material_renderer(preset: str = "leather", size: int = 64, seed: int = 0, renderer: str | None = None):
    """A callable (θl, φl, θv, φv) -> image for a material preset of :mod:`btfstudio.core.materials`.

    ``renderer`` = ``"module:function"`` names another factory ``function(preset, size, seed)`` returning
    such a callable (to plug in a different renderer).
    """
    if renderer:
        import importlib
        mod, _, fn = renderer.partition(":")
        return getattr(importlib.import_module(mod), fn)(preset, size, seed)
    from ...core.materials import make_material, render_image
    mat = make_material(preset, int(size), seed=int(seed))
    return lambda tl, pl, tv, pv: render_image(mat, tl, pl, tv, pv)


class _Endpoint:
    """One device on one transport, with the fault layer between the device and the wire."""

    def __init__(self, device, faults: FaultInjector, transport: str = "socket", host: str = "127.0.0.1",
                 port: int = 0):
        self.device = device
        self.faults = faults
        self.transport = transport
        self.host = host
        self.port = port
        self.stop_event = threading.Event()
        self.down_until = 0.0
        self.dead = False
        self.conns: list = []
        self._lock = threading.Lock()
        self.threads: list[threading.Thread] = []
        self.rng = np.random.default_rng([faults.seed, 7, sum(map(ord, device.name))])

    # ---------------------------------------------------------------- start / stop
    def start(self) -> str:
        if self.transport == "pty":
            import tty
            self.master, self.slave = os.openpty()
            tty.setraw(self.slave)
            self.url = os.ttyname(self.slave)
            t = threading.Thread(target=self._serve_pty, daemon=True, name=f"pty-{self.device.name}")
        else:
            self._listen(self.port)
            self.url = f"socket://{self.host}:{self.port}"
            t = threading.Thread(target=self._accept_loop, daemon=True, name=f"srv-{self.device.name}")
        t.start()
        self.threads.append(t)
        return self.url

    def _listen(self, port: int) -> None:
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind((self.host, port))
        s.listen(4)
        s.settimeout(0.05)
        self.port = s.getsockname()[1]
        self.listener = s

    def stop(self) -> None:
        self.stop_event.set()
        self._close_all()
        try:
            self.listener.close()
        except Exception:
            pass
        if self.transport == "pty":
            for fd in (self.master, self.slave):
                try:
                    os.close(fd)
                except OSError:
                    pass

    def _close_all(self) -> None:
        with self._lock:
            for c in self.conns:
                try:
                    c.shutdown(socket.SHUT_RDWR)
                except OSError:
                    pass
                try:
                    c.close()
                except OSError:
                    pass
            self.conns.clear()

    # ---------------------------------------------------------------- socket transport
    def _accept_loop(self) -> None:
        while not self.stop_event.is_set():
            if self.dead:
                return
            if self.listener is None:
                if time.monotonic() >= self.down_until:
                    try:
                        self._listen(self.port)
                    except OSError:
                        time.sleep(0.02)
                        continue
                else:
                    time.sleep(0.01)
                    continue
            try:
                conn, _ = self.listener.accept()
            except (socket.timeout, OSError):
                continue
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            with self._lock:
                self.conns.append(conn)
            t = threading.Thread(target=self._serve_conn, args=(conn,), daemon=True)
            t.start()

    def _go_down(self, seconds: float, forever: bool = False) -> None:
        self.down_until = time.monotonic() + seconds
        if forever:
            self.dead = True
        try:
            if self.listener is not None:
                self.listener.close()
        except Exception:
            pass
        self.listener = None
        self._close_all()

    def _serve_conn(self, conn) -> None:
        buf = bytearray()
        send = lambda data: conn.sendall(data)  # noqa: E731
        while not self.stop_event.is_set():
            try:
                r, _, _ = select.select([conn], [], [], 0.1)
                if not r:
                    continue
                chunk = conn.recv(65536)
            except (OSError, ValueError):
                break
            if not chunk:
                break
            buf.extend(chunk)
            while b"\n" in buf:
                i = buf.index(b"\n")
                line = bytes(buf[: i + 1])
                del buf[: i + 1]
                try:
                    if self._process(line, send):
                        return
                except OSError:
                    return
        try:
            conn.close()
        except OSError:
            pass
        with self._lock:
            if conn in self.conns:
                self.conns.remove(conn)

    # ---------------------------------------------------------------- pty transport
    def _serve_pty(self) -> None:
        buf = bytearray()

        def send(data):
            if time.monotonic() >= self.down_until:
                os.write(self.master, data)
        while not self.stop_event.is_set():
            try:
                r, _, _ = select.select([self.master], [], [], 0.1)
                if not r:
                    continue
                chunk = os.read(self.master, 65536)
            except OSError:
                time.sleep(0.05)
                continue
            buf.extend(chunk)
            while b"\n" in buf:
                i = buf.index(b"\n")
                line = bytes(buf[: i + 1])
                del buf[: i + 1]
                if time.monotonic() < self.down_until or self.dead:
                    continue   # the device is switched off: nothing answers
                try:
                    self._process(line, send, pty=True)
                except OSError:
                    pass

    # ---------------------------------------------------------------- one command
    def _process(self, line: bytes, send, pty: bool = False) -> bool:
        """Handle one line; returns True when the connection was closed by a fault."""
        try:
            msg = parse_line(line, self.device.name)
        except ProtocolError as exc:
            code = "CHECKSUM" if "checksum" in exc.expected else "SYNTAX"
            tag = 0
            try:
                tag = int(line[1:line.index(b" ")])
            except (ValueError, IndexError):
                pass
            send(frame(tag if code == "CHECKSUM" else 0, "ERR", code))
            return False
        hits = {f.kind: f for f in self.faults.on_command(self.device.name, msg.word)}
        if "down" in hits:
            if pty:
                self.dead = True
            else:
                self._go_down(0.0, forever=True)
            return True
        if "disconnect" in hits:
            if pty:
                self.down_until = time.monotonic() + hits["disconnect"].duration
                return False
            self._go_down(hits["disconnect"].duration)
            return True
        word, args, fields, payload = self.device.handle(msg)
        out = frame(msg.tag, word, *args, **fields)
        if payload is not None:
            out_payload = bytes(payload)
        else:
            out_payload = b""
        if "garble" in hits:
            if out_payload and self.rng.random() < 0.5:
                b = bytearray(out_payload)
                k = int(self.rng.integers(len(b)))
                b[k] ^= 0x5A
                out_payload = bytes(b)
            else:
                b = bytearray(out)
                k = int(self.rng.integers(1, len(b) - 1))
                b[k] = (b[k] ^ 0x21) if (b[k] ^ 0x21) != 10 else (b[k] ^ 0x22)
                out = bytes(b)
        if "drop" in hits:
            return False
        data = out + out_payload
        if "delay" in hits:
            def late():
                time.sleep(hits["delay"].duration)
                try:
                    send(data)
                except OSError:
                    pass
            threading.Thread(target=late, daemon=True).start()
            return False
        send(data)
        return False


class RigSimulator:
    """All devices of a rig, simulated and served on loopback sockets (or ptys).

    Parameters
    ----------
    rig : str or Rig
        Built-in name or TOML path (default ``bonn``).
    material : str
        Preset of :mod:`btfstudio.core.materials` for the sample.
    size : int
        Texture size of the material (rendered sample resolution).
    seed : int
        Material and noise seed.
    sensor : SensorSpec, optional
        Camera sensor (frame size etc.).
    time_scale : float
        Multiplier of every physical duration (motion, warm-up, exposure, readout).
    faults : str, optional
        Fault spec (:mod:`.faults`).
    transport : ``"socket"`` or ``"pty"``
    renderer : callable or str, optional
        A callable (θl, φl, θv, φv) -> image, or ``"module:factory"`` (see :func:`material_renderer`).
    holder : HolderSpec, optional
    ports : dict, optional
        Fixed TCP ports per device (default: free ports).
    mount_error : (dx_mm, dy_mm, rotation_deg)
        How the holder sits on the robot: shifted in its plane and turned about its normal (a real mount is
        never exact). The truth (homography, angles in the holder frame) includes it; the rig's nominal model
        and the planned angles do not. Default: exact.
    """

    def __init__(self, rig="bonn", *, material: str = "leather", size: int = 64, seed: int = 0,
                 sensor: SensorSpec | None = None, time_scale: float = 1.0, faults: str | None = None,
                 transport: str = "socket", renderer=None, holder: HolderSpec | None = None,
                 ports: dict | None = None, mount_error=(0.0, 0.0, 0.0)):
        self.rig = load_rig(rig)
        self.mount_error = tuple(float(x) for x in mount_error)
        self.material = material
        self.size = int(size)
        self.seed = int(seed)
        self.sensor = sensor or SensorSpec()
        self.time_scale = float(time_scale)
        self.faults = FaultInjector(faults)
        self.transport = transport
        self.holder = holder or HolderSpec()
        self._renderer_arg = renderer
        self._scene = None
        self._scene_lock = threading.Lock()
        self.motion = {}
        for k, (dev, axes) in enumerate(self.rig.devices.items()):
            self.motion[dev] = MotionSim(dev, axes, time_scale=self.time_scale, seed=self.seed + 11 * k)
        tm = self.rig.timing
        self.lamp = LampSim("lamp", warmup_s=tm["lamp_warmup_s"], time_scale=self.time_scale)
        self.camera = CameraSim("camera", self, self.sensor, readout_s=tm["readout_s"],
                                exposure_s=tm["exposure_s"], time_scale=self.time_scale)
        self.devices = {**self.motion, "lamp": self.lamp, "camera": self.camera}
        for d in self.devices.values():
            d.faults = self.faults
        self.ports = dict(ports or {})
        self.endpoints: dict[str, _Endpoint] = {}
        self.urls: dict[str, str] = {}

    # ---------------------------------------------------------------- lifecycle
    def start(self) -> dict:
        """Start serving; returns {device: url}."""
        for name, dev in self.devices.items():
            ep = _Endpoint(dev, self.faults, self.transport, port=int(self.ports.get(name, 0)))
            self.urls[name] = ep.start()
            self.endpoints[name] = ep
        return dict(self.urls)

    def stop(self) -> None:
        for ep in self.endpoints.values():
            ep.stop()

    def __enter__(self):
        if not self.endpoints:
            self.start()
        return self

    def __exit__(self, *exc):
        self.stop()

    def info(self) -> dict:
        return {"urls": dict(self.urls), "rig": self.rig.name, "material": self.material, "size": self.size,
                "seed": self.seed, "time_scale": self.time_scale, "faults": self.faults.spec,
                "frame": [self.sensor.width, self.sensor.height], "transport": self.transport,
                "mount_error": list(self.mount_error)}

    # ---------------------------------------------------------------- the camera's world
    @property
    def scene(self) -> Scene:
        with self._scene_lock:
            if self._scene is None:
                r = self._renderer_arg
                if r is None or isinstance(r, str):
                    r = material_renderer(self.material, self.size, self.seed, renderer=r)
                self._scene = Scene(r, self.holder, self.sensor, radius_mm=self.rig.radius, seed=self.seed)
            return self._scene

    def snapshot(self) -> dict:
        positions = {d: m.actual() for d, m in self.motion.items()}
        return {"positions": positions, "lamp_level": self.lamp.level(), "t": time.time()}

    def render(self, frame_id: int, snap: dict, exposure_s: float):
        from ..kinematics import Pose, _rz
        from ...core.geometry import vec_to_sph_deg
        pose = self.rig.pose(snap["positions"])
        dx, dy, rot = self.mount_error
        if dx or dy or rot:
            # the holder sits on the robot shifted by (dx, dy) mm and turned by rot° about its normal
            Rh = pose.R @ _rz(np.radians(rot))
            origin = pose.R @ np.array([dx, dy, 0.0])
            v = pose.camera_pos_mm - origin
            v = v / np.linalg.norm(v)
            tl, pl = vec_to_sph_deg(Rh.T @ pose.light)
            tv, pv = vec_to_sph_deg(Rh.T @ v)
            angles = (float(tl), float(pl), float(tv), float(pv))
            hpose = Pose(Rh, pose.light, v, pose.camera_pos_mm)
        else:
            origin = np.zeros(3)
            angles = self.rig.angles(snap["positions"])
            hpose = pose
        mosaic, truth = render_raw(self.scene, hpose, angles, lamp_level=snap["lamp_level"],
                                   exposure_s=exposure_s, frame_id=frame_id, origin_mm=origin)
        truth["mount_error"] = {"dx_mm": dx, "dy_mm": dy, "rotation_deg": rot}
        truth["positions"] = snap["positions"]
        truth["frame_id"] = int(frame_id)
        truth["time"] = snap["t"]
        import json
        s = self.sensor
        data = dng_bytes(mosaic, cfa=s.cfa, black_level=s.black_level, white_level=s.white_level,
                         channel_gains=s.channel_gains, exposure_s=exposure_s,
                         description=json.dumps({"frame_id": int(frame_id), "truth": truth}, separators=(",", ":")))
        return data, truth
