"""Drivers of the rig's devices, over any pyserial port (see :mod:`btfstudio.hardware.protocol`).

A driver talks through a port opened by :func:`serial.serial_for_url`: a real ``/dev/ttyUSB0``, a pty
``/dev/pts/5``, ``socket://127.0.0.1:5001`` (the simulator, or a serial-to-Ethernet bridge) or
``loop://``; or through any object with ``write``, ``read``, ``readline`` and ``close`` (the byte-dialogue
tests pass a scripted port, see :mod:`btfstudio.hardware.testing`).

Robustness (what :meth:`Instrument.ask` does about a bad link):

* a reply that does not arrive within ``timeout`` seconds, a garbled reply (bad checksum) or an
  ``ERR CHECKSUM`` answer: the command is sent again with a new tag, up to ``retries`` times;
* a late reply carrying an older tag is discarded (it answers an earlier attempt);
* a closed connection (the device rebooted, the cable was pulled): the port is reopened, retrying for up
  to ``reconnect_s`` seconds, and the command is sent again;
* when all of that fails, :class:`~btfstudio.core.errors.DeviceError` names the device, the command and
  what happened. A refusal (``ERR LIMIT`` ...) raises :class:`DeviceRefused` at once, with its code.
"""
from __future__ import annotations

import hashlib
import threading
import time

import serial

from ..core.errors import DeviceError
from .protocol import MAX_TAG, Message, ProtocolError, decode_json, frame, parse_line

__all__ = ["Instrument", "MotionController", "Lamp", "Camera", "DeviceRefused", "open_port"]


class DeviceRefused(DeviceError):
    """The device understood the command and refused it (``ERR <code> ...``)."""

    def __init__(self, device: str, command: str, code: str, text: str):
        self.code = code
        super().__init__(device, f"acceptance of {command!r}", f"ERR {code} {text}".strip())


def open_port(url: str, timeout: float = 1.0, baudrate: int = 115200):
    """Open ``url`` with :func:`serial.serial_for_url` (8N1, no flow control)."""
    return serial.serial_for_url(url, baudrate=baudrate, timeout=timeout, write_timeout=timeout)


class Instrument:
    """A device speaking the rig line protocol.

    Parameters
    ----------
    port : str or port object
        A pyserial URL (opened, and reopened after a disconnect, by this object) or an open port.
    name : str, optional
        Device name used in error messages (default: the URL).
    timeout : float
        Seconds to wait for each reply.
    retries : int
        Re-sends of a command after a time-out, garbled reply or lost connection.
    reconnect_s : float
        How long to keep trying to reopen a lost connection before giving up.
    """

    def __init__(self, port, name: str | None = None, timeout: float = 1.0, retries: int = 4,
                 reconnect_s: float = 10.0):
        self.url = port if isinstance(port, str) else None
        self.name = name or (self.url or type(self).__name__)
        self.timeout = float(timeout)
        self.retries = int(retries)
        self.reconnect_s = float(reconnect_s)
        self._port = open_port(port, self.timeout) if isinstance(port, str) else port
        self._tag = 0
        self._lock = threading.RLock()
        self.stats = {"commands": 0, "retries": 0, "timeouts": 0, "garbled": 0, "stale": 0, "junk": 0,
                      "reconnects": 0}

    # ---------------------------------------------------------------- link
    def close(self) -> None:
        port, self._port = self._port, None
        if port is None:
            return
        try:
            sock = getattr(port, "_socket", None)
            if sock is not None:
                # pyserial's socket:// close() sleeps 0.3 s "for quick reconnects"; close the socket directly
                import socket as _socket
                try:
                    sock.shutdown(_socket.SHUT_RDWR)
                except OSError:
                    pass
                sock.close()
                port._socket = None
                port.is_open = False
            else:
                port.close()
        except Exception:
            pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _next_tag(self) -> int:
        self._tag = self._tag % MAX_TAG + 1
        return self._tag

    def _reconnect(self, why: str) -> None:
        if self.url is None:
            raise DeviceError(self.name, "an open connection", f"connection lost ({why})")
        self.close()
        t_end = time.monotonic() + self.reconnect_s
        wait = 0.02
        last = why
        while True:
            try:
                self._port = open_port(self.url, self.timeout)
                self.stats["reconnects"] += 1
                return
            except (serial.SerialException, OSError, ValueError) as exc:
                last = str(exc)
            if time.monotonic() >= t_end:
                raise DeviceError(self.name, f"the device back at {self.url} within {self.reconnect_s:g} s",
                                  f"no connection ({last})")
            time.sleep(wait)
            wait = min(0.5, wait * 2)

    def _readline(self, deadline: float) -> bytes | None:
        buf = bytearray()
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            self._set_timeout(left)
            chunk = self._port.readline()
            if chunk:
                buf.extend(chunk)
                if buf.endswith(b"\n"):
                    return bytes(buf)

    def _drain(self) -> None:
        """Discard whatever the device sent that was not read (before re-sending a command)."""
        reset = getattr(self._port, "reset_input_buffer", None)
        if reset is not None:
            reset()

    def _set_timeout(self, t: float) -> None:
        try:
            self._port.timeout = max(0.001, min(t, self.timeout))
        except Exception:
            pass

    def _read_exact(self, n: int, deadline: float) -> bytes | None:
        buf = bytearray()
        while len(buf) < n:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            self._set_timeout(left)
            chunk = self._port.read(n - len(buf))
            if chunk:
                buf.extend(chunk)
        return bytes(buf)

    # ---------------------------------------------------------------- exchange
    def ask(self, word: str, *args, _payload: bool = False, **fields) -> Message | tuple[Message, bytes]:
        """Send a command and return its reply (and the binary payload when ``_payload``).

        Thread-safe: one exchange at a time per device (a status monitor and a capture can share a driver).

        Raises
        ------
        DeviceRefused
            On an ``ERR`` reply other than ``CHECKSUM``.
        DeviceError
            When no valid reply came after all retries.
        """
        with self._lock:
            return self._ask(word, args, _payload, fields)

    def _ask(self, word, args, _payload, fields):
        self.stats["commands"] += 1
        command = " ".join([word, *map(str, args), *(f"{k}={v}" for k, v in fields.items())])
        problems = []
        for attempt in range(self.retries + 1):
            if attempt:
                self.stats["retries"] += 1
            if self._port is None:
                self._reconnect("port closed")      # raises when the device stays away
            tag = self._next_tag()
            line = frame(tag, word, *args, **fields)
            try:
                if attempt:
                    self._drain()
                self._port.write(line)
                flush = getattr(self._port, "flush", None)
                if flush is not None:
                    flush()
                got = self._await(tag, word, _payload)
            except (serial.SerialException, OSError) as exc:
                problems.append(f"connection lost ({exc})")
                self._reconnect(str(exc))            # raises when the device stays away
                continue
            if isinstance(got, str):
                problems.append(got)
                continue
            msg = got[0]
            if msg.word == "ERR":
                raise DeviceRefused(self.name, command, msg.error_code or "?", msg.text)
            return got if _payload else msg
        raise DeviceError(self.name, f"a valid reply to {command!r} within {self.retries + 1} tries",
                          "; ".join(dict.fromkeys(problems)) or "nothing")

    def _await(self, tag: int, word: str, payload: bool):
        """The reply with ``tag`` (Message, bytes), or a string saying why there is none."""
        deadline = time.monotonic() + self.timeout
        while True:
            raw = self._readline(deadline)
            if raw is None:
                self.stats["timeouts"] += 1
                return f"no reply within {self.timeout:g} s"
            try:
                msg = parse_line(raw, self.name)
            except ProtocolError as exc:
                if not raw.startswith(b"#"):
                    self.stats["junk"] += 1      # not a reply line (e.g. the rest of a cut payload): skip
                    continue
                self.stats["garbled"] += 1
                return f"garbled reply ({exc.found[:60]})"
            if msg.tag != tag and msg.tag != 0:
                self.stats["stale"] += 1
                if payload and msg.word == "DATA":  # skip a stale payload
                    try:
                        self._read_exact(int(msg.fields.get("n", 0)), deadline)
                    except ValueError:
                        pass
                continue
            if msg.word == "ERR" and msg.error_code == "CHECKSUM":
                self.stats["garbled"] += 1
                return "the device saw a garbled command"
            data = b""
            if payload and msg.word != "ERR":
                try:
                    n = int(msg.fields["n"])
                    want = msg.fields["sha256"]
                except (KeyError, ValueError):
                    return f"a payload header without n= and sha256= ({raw[:60]!r})"
                data = self._read_exact(n, time.monotonic() + self.timeout + n / 2e6)
                if data is None:
                    self.stats["timeouts"] += 1
                    return f"payload of {n} bytes cut short"
                if hashlib.sha256(data).hexdigest() != want:
                    self.stats["garbled"] += 1
                    return "payload checksum mismatch"
            return (msg, data)

    def idn(self) -> dict:
        """Identification fields (model, serial, fw, ...)."""
        return dict(self.ask("*IDN?").fields)

    def status(self) -> dict:
        return dict(self.ask("STAT?").fields)


def _floats(msg: Message) -> dict:
    return {k: float(v) for k, v in msg.fields.items()}


class MotionController(Instrument):
    """Multi-axis motion controller: the sample robot, the camera rail or a lamp arm."""

    def axes(self) -> list[str]:
        return [a for a in self.idn().get("axes", "").split(",") if a]

    def home(self, *axes: str) -> float:
        """Start homing (all axes by default); returns the device's time estimate in seconds."""
        return self.ask("HOME", *axes).float("t")

    def move(self, **targets: float) -> float:
        """Start an absolute move (degrees); returns the device's motion-time estimate in seconds."""
        return self.ask("MOVE", **{k: float(v) for k, v in targets.items()}).float("t")

    def position(self) -> dict:
        return _floats(self.ask("POS?"))

    def limits(self) -> dict:
        return {k: tuple(float(x) for x in v.split(":")) for k, v in self.ask("LIM?").fields.items()}

    def speeds(self) -> dict:
        return _floats(self.ask("SPD?"))

    def stop(self) -> None:
        self.ask("STOP")

    def clear(self) -> None:
        self.ask("CLR")

    def wait_idle(self, timeout: float, poll: float = 0.05) -> dict:
        """Poll ``STAT?`` until the controller is idle; returns the last status.

        Raises
        ------
        DeviceError
            When an axis stalls or the motion does not end within ``timeout`` seconds.
        """
        t_end = time.monotonic() + timeout
        while True:
            st = self.status()
            state = st.get("state")
            if state == "IDLE":
                return st
            if state == "STALLED":
                raise DeviceError(self.name, "the motion to complete", f"a stalled axis ({st})")
            if time.monotonic() > t_end:
                raise DeviceError(self.name, f"the motion to end within {timeout:.3g} s", f"state {state}")
            time.sleep(poll)


class Lamp(Instrument):
    """The light source: on/off with a warm-up until its output is stable."""

    def on(self) -> float:
        return self.ask("ON").float("t")

    def off(self) -> None:
        self.ask("OFF")

    def wait_ready(self, timeout: float, poll: float = 0.05) -> dict:
        t_end = time.monotonic() + timeout
        while True:
            st = self.status()
            if st.get("state") == "READY":
                return st
            if st.get("state") == "OFF":
                raise DeviceError(self.name, "the lamp warming up", "state OFF (switch it on first)")
            if time.monotonic() > t_end:
                raise DeviceError(self.name, f"READY within {timeout:.3g} s", f"state {st.get('state')}")
            time.sleep(poll)


class Camera(Instrument):
    """A remote-controlled raw still camera; frames come back as DNG bytes."""

    def config(self) -> dict:
        msg = self.ask("CFG?")
        out = {}
        for k, v in msg.fields.items():
            try:
                out[k] = int(v)
            except ValueError:
                out[k] = v
        return out

    def set_exposure(self, seconds: float) -> None:
        self.ask("EXP", s=float(seconds))

    def exposure(self) -> float:
        return self.ask("EXP?").float("s")

    def trigger(self, frame_id: int) -> float:
        """Expose frame ``frame_id`` (idempotent per id); returns exposure + readout time in seconds."""
        return self.ask("TRIG", id=int(frame_id)).float("t")

    def wait_idle(self, timeout: float, poll: float = 0.05) -> dict:
        t_end = time.monotonic() + timeout
        while True:
            st = self.status()
            if st.get("state") == "IDLE":
                return st
            if time.monotonic() > t_end:
                raise DeviceError(self.name, f"the exposure to end within {timeout:.3g} s", f"state {st.get('state')}")
            time.sleep(poll)

    def data(self, frame_id: int) -> bytes:
        """The DNG bytes of frame ``frame_id`` (checked against the SHA-256 the camera announces)."""
        msg, data = self.ask("DATA?", _payload=True, id=int(frame_id))
        return data

    def meta(self, frame_id: int) -> dict | None:
        """The simulator's ground truth for a frame, or None when the camera does not offer it."""
        try:
            msg = self.ask("META?", id=int(frame_id))
        except DeviceRefused as exc:
            if exc.code in ("UNKNOWN", "NOFRAME"):
                return None
            raise
        return decode_json(msg.fields["b64"]) if "b64" in msg.fields else None

    def delete(self, frame_id: int) -> None:
        self.ask("DEL", id=int(frame_id))
