"""Simulated device firmware: state machines answering the rig line protocol.

Each device's :meth:`handle` takes a parsed command and returns the reply (word, args, fields) and an
optional binary payload; the server (:mod:`btfstudio.hardware.sim.server`) does the framing, the
transport and the fault injection. All durations are physical seconds multiplied by ``time_scale``
(0.01 makes a 5 s readout take 50 ms), measured on the monotonic clock.
"""
from __future__ import annotations

import hashlib
import threading
import time

import numpy as np

from ..protocol import Message, encode_json, format_value

__all__ = ["SimDevice", "MotionSim", "LampSim", "CameraSim"]


class SimDevice:
    """Base: identification and the command table."""

    model = "SIM"

    def __init__(self, name: str, time_scale: float = 1.0, serial: str = "0001"):
        self.name = name
        self.time_scale = float(time_scale)
        self.serial = serial
        self.lock = threading.RLock()
        self.faults = None  # set by the server: a FaultInjector or None

    def idn_fields(self) -> dict:
        return {"model": self.model, "serial": self.serial, "fw": "1.0"}

    def handle(self, msg: Message):
        """(word, args, fields, payload_bytes_or_None) for a command."""
        with self.lock:
            if msg.word == "*IDN?":
                return "IDN", [], self.idn_fields(), None
            fn = getattr(self, "cmd_" + msg.word.replace("?", "_Q").replace("*", ""), None)
            if fn is None:
                return "ERR", ["UNKNOWN", msg.word], {}, None
            try:
                return fn(msg)
            except (KeyError, ValueError) as exc:
                return "ERR", ["ARG", type(exc).__name__, str(exc).replace(" ", "_")[:60]], {}, None


class MotionSim(SimDevice):
    """A multi-axis controller: constant speed per axis, soft limits, homing, stalls.

    Parameters
    ----------
    axes : dict
        axis -> (lo, hi, speed_deg_s, home).
    start : dict, optional
        Power-on positions (unknown to the host until it homes); default: a few degrees off home.
    """

    model = "GMC-3"

    def __init__(self, name, axes: dict, time_scale: float = 1.0, start: dict | None = None, seed: int = 0):
        super().__init__(name, time_scale)
        self.axes = {a: tuple(float(x) for x in v) for a, v in axes.items()}
        rng = np.random.default_rng(seed)
        self.pos0 = {a: (start or {}).get(a, v[3] + float(rng.uniform(-3, 3))) for a, v in self.axes.items()}
        self.target = dict(self.pos0)
        self.t0 = time.monotonic()
        self.stall_at: dict | None = None   # axis -> fraction of the path where it stalls
        self.homed = False
        self.homing = False
        self.stalled = False

    def idn_fields(self):
        return {**super().idn_fields(), "axes": ",".join(self.axes)}

    # ---------------------------------------------------------------- kinematics of the motion
    def _current(self, now=None) -> dict:
        now = time.monotonic() if now is None else now
        el = max(0.0, now - self.t0) / max(self.time_scale, 1e-12)
        out = {}
        for a, (lo, hi, spd, home) in self.axes.items():
            p0, p1 = self.pos0[a], self.target[a]
            d = p1 - p0
            travel = min(abs(d), spd * el)
            if self.stall_at is not None and a in self.stall_at:
                travel = min(travel, abs(d) * self.stall_at[a])
            out[a] = p0 + np.sign(d) * travel
        return out

    def _moving(self, now=None) -> bool:
        cur = self._current(now)
        return any(abs(cur[a] - self.target[a]) > 1e-12 for a in self.axes)

    def _update(self):
        """Settle state transitions (end of homing, stall detection)."""
        now = time.monotonic()
        if self.stall_at is not None and not self.stalled:
            cur = self._current(now)
            # stalled once every stalling axis reached its stall point
            done = all(abs(cur[a] - (self.pos0[a] + (self.target[a] - self.pos0[a]) * f)) < 1e-9
                       for a, f in self.stall_at.items())
            if done:
                self.stalled = True
                self.homed = False
                self.homing = False
                self.pos0, self.target, self.t0 = cur, dict(cur), now
                self.stall_at = None
        if self.homing and not self._moving(now):
            self.homing = False
            self.homed = True

    def _start(self, targets: dict, maybe_stall: bool = True) -> float:
        now = time.monotonic()
        cur = self._current(now)
        self.pos0 = cur
        self.target = {a: targets.get(a, cur[a]) for a in self.axes}
        self.t0 = now
        self.stall_at = None
        if maybe_stall and self.faults is not None:
            f = self.faults.stall(self.name)
            if f is not None:
                moving = [a for a in self.axes if abs(self.target[a] - cur[a]) > 1e-9]
                if moving:
                    self.stall_at = {moving[0]: f}
        t = max((abs(self.target[a] - cur[a]) / self.axes[a][2] for a in self.axes), default=0.0)
        return t * self.time_scale

    # ---------------------------------------------------------------- commands
    def cmd_HOME(self, msg):
        self._update()
        self.stalled = False
        axes = msg.args or list(self.axes)
        for a in axes:
            if a not in self.axes:
                return "ERR", ["ARG", "unknown_axis", a], {}, None
        t = self._start({a: self.axes[a][3] for a in axes}, maybe_stall=False)
        self.homing = True
        self.homed = False
        return "OK", [], {"t": t}, None

    def cmd_MOVE(self, msg):
        self._update()
        if self.stalled:
            return "ERR", ["STALLED", "send_CLR_and_HOME"], {}, None
        if not self.homed:
            return "ERR", ["NOTHOMED", "send_HOME_first"], {}, None
        if not msg.fields:
            return "ERR", ["ARG", "no_targets"], {}, None
        targets = {}
        for a, v in msg.fields.items():
            if a not in self.axes:
                return "ERR", ["ARG", "unknown_axis", a], {}, None
            x = float(v)
            lo, hi = self.axes[a][:2]
            if not (lo - 1e-9 <= x <= hi + 1e-9):
                return "ERR", ["LIMIT", a, format_value(x), format_value(lo), format_value(hi)], {}, None
            targets[a] = x
        return "OK", [], {"t": self._start(targets)}, None

    def cmd_POS_Q(self, msg):
        self._update()
        return "POS", [], {a: round(v, 9) for a, v in self._current().items()}, None

    def cmd_STAT_Q(self, msg):
        self._update()
        if self.stalled:
            state = "STALLED"
        elif self.homing:
            state = "HOMING"
        elif self._moving():
            state = "MOVING"
        else:
            state = "IDLE"
        return "STAT", [], {"state": state, "homed": int(self.homed)}, None

    def cmd_LIM_Q(self, msg):
        return "LIM", [], {a: f"{format_value(v[0])}:{format_value(v[1])}" for a, v in self.axes.items()}, None

    def cmd_SPD_Q(self, msg):
        return "SPD", [], {a: v[2] for a, v in self.axes.items()}, None

    def cmd_STOP(self, msg):
        self._update()
        cur = self._current()
        self.pos0, self.target, self.t0, self.stall_at = cur, dict(cur), time.monotonic(), None
        self.homing = False
        return "OK", [], {}, None

    def cmd_CLR(self, msg):
        self._update()
        self.stalled = False
        return "OK", [], {}, None

    # ---------------------------------------------------------------- for the camera
    def actual(self) -> dict:
        with self.lock:
            self._update()
            return self._current()


class LampSim(SimDevice):
    """A lamp whose output rises exponentially during the warm-up and is stable afterwards."""

    model = "HMI-575"

    def __init__(self, name="lamp", warmup_s: float = 90.0, time_scale: float = 1.0):
        super().__init__(name, time_scale)
        self.warmup_s = float(warmup_s)
        self.on_since: float | None = None

    def level(self) -> float:
        if self.on_since is None:
            return 0.0
        el = (time.monotonic() - self.on_since) / max(self.time_scale, 1e-12)
        if el >= self.warmup_s:
            return 1.0
        return float(0.6 + 0.4 * (1.0 - np.exp(-5.0 * el / max(self.warmup_s, 1e-9))))

    def state(self) -> str:
        if self.on_since is None:
            return "OFF"
        el = (time.monotonic() - self.on_since) / max(self.time_scale, 1e-12)
        return "READY" if el >= self.warmup_s else "WARMING"

    def cmd_ON(self, msg):
        if self.on_since is None:
            self.on_since = time.monotonic()
        el = (time.monotonic() - self.on_since)
        return "OK", [], {"t": max(0.0, self.warmup_s * self.time_scale - el)}, None

    def cmd_OFF(self, msg):
        self.on_since = None
        return "OK", [], {}, None

    def cmd_STAT_Q(self, msg):
        return "STAT", [], {"state": self.state(), "level": round(self.level(), 6)}, None


class CameraSim(SimDevice):
    """A raw still camera: renders the scene for the rig's actual pose and serves the DNG bytes.

    Parameters
    ----------
    world : object
        Provides ``snapshot() -> (pose, angles, positions, lamp_level)`` and ``render(frame_id, snapshot,
        exposure) -> (dng_bytes, truth)``.
    readout_s : float
        Physical readout + transfer time after the exposure.
    buffer : int
        Frames kept in the camera (the oldest is dropped).
    """

    model = "DCS-SIM"

    def __init__(self, name, world, sensor, readout_s: float = 5.0, exposure_s: float = 0.25,
                 time_scale: float = 1.0, buffer: int = 16):
        super().__init__(name, time_scale)
        self.world = world
        self.sensor = sensor
        self.readout_s = float(readout_s)
        self.exposure_s = float(exposure_s)
        self.buffer = int(buffer)
        self.frames: dict[int, dict] = {}
        self.busy_until = 0.0
        self.exposing_until = 0.0
        self.last = -1
        self._threads = []

    def cmd_CFG_Q(self, msg):
        s = self.sensor
        return "CFG", [], {"width": s.width, "height": s.height, "bits": 12, "black": s.black_level,
                           "white": s.white_level, "cfa": s.cfa}, None

    def cmd_EXP(self, msg):
        x = float(msg.fields["s"])
        if not (1e-6 <= x <= 60.0):
            return "ERR", ["ARG", "exposure_out_of_range", format_value(x)], {}, None
        self.exposure_s = x
        return "OK", [], {}, None

    def cmd_EXP_Q(self, msg):
        return "EXP", [], {"s": self.exposure_s}, None

    def cmd_TRIG(self, msg):
        fid = int(msg.fields["id"])
        now = time.monotonic()
        if fid in self.frames:
            return "OK", [], {"t": max(0.0, self.frames[fid]["ready_at"] - now)}, None
        if now < self.busy_until:
            return "ERR", ["NOTREADY", "busy"], {}, None
        snap = self.world.snapshot()   # the pose at the moment of the exposure
        t_exp = self.exposure_s * self.time_scale
        t = t_exp + self.readout_s * self.time_scale
        rec = {"ready_at": now + t, "data": None, "truth": None, "event": threading.Event()}
        self.frames[fid] = rec
        self.exposing_until = now + t_exp
        self.busy_until = now + t
        self.last = fid
        while len(self.frames) > self.buffer:
            self.frames.pop(next(iter(self.frames)))
        exposure = self.exposure_s

        def work():
            try:
                data, truth = self.world.render(fid, snap, exposure)
            except Exception as exc:  # a rendering bug must not kill the firmware
                data, truth = b"", {"error": f"{type(exc).__name__}: {exc}"}
            rec["data"], rec["truth"] = data, truth
            rec["sha256"] = hashlib.sha256(data).hexdigest()
            rec["event"].set()
        th = threading.Thread(target=work, daemon=True, name=f"render-{fid}")
        th.start()
        return "OK", [], {"t": t}, None

    def _state(self) -> str:
        now = time.monotonic()
        if now < self.exposing_until:
            return "EXPOSING"
        if now < self.busy_until:
            return "READOUT"
        rec = self.frames.get(self.last)
        if rec is not None and not rec["event"].is_set():
            return "READOUT"
        return "IDLE"

    def cmd_STAT_Q(self, msg):
        return "STAT", [], {"state": self._state(), "last": self.last}, None

    def _ready(self, fid):
        rec = self.frames.get(fid)
        if rec is None:
            return None, ("ERR", ["NOFRAME", str(fid)], {}, None)
        if time.monotonic() < rec["ready_at"] or not rec["event"].is_set():
            return None, ("ERR", ["NOTREADY", "readout"], {}, None)
        if not rec["data"]:
            return None, ("ERR", ["NOFRAME", "render_failed", str(rec["truth"])[:60].replace(" ", "_")], {}, None)
        return rec, None

    def cmd_DATA_Q(self, msg):
        rec, err = self._ready(int(msg.fields["id"]))
        if err:
            return err
        return "DATA", [], {"id": int(msg.fields["id"]), "n": len(rec["data"]), "sha256": rec["sha256"]}, rec["data"]

    def cmd_META_Q(self, msg):
        rec, err = self._ready(int(msg.fields["id"]))
        if err:
            return err
        return "META", [], {"id": int(msg.fields["id"]), "b64": encode_json(rec["truth"])}, None

    def cmd_DEL(self, msg):
        self.frames.pop(int(msg.fields["id"]), None)
        return "OK", [], {}, None
