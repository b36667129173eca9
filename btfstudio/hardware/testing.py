"""Byte-dialogue testing of drivers, after PyMeasure's ``expected_protocol``.

>>> from btfstudio.hardware.drivers import Lamp
>>> with expected_protocol(Lamp, [(b"#1 ON*59\\n", b"#1 OK t=90*1D\\n")]) as lamp:   # doctest: +SKIP
...     lamp.on()

Each pair is (bytes the driver must write, bytes the device answers); ``None`` as the answer means
the device stays silent (a lost reply). At the end every pair must have been consumed.
"""
from __future__ import annotations

import contextlib


class ScriptedPort:
    """A port object that checks each write against a script and serves the scripted answers."""

    def __init__(self, dialogue):
        self.dialogue = list(dialogue)
        self.pos = 0
        self.inbuf = bytearray()
        self.timeout = 1.0
        self.closed = False

    def write(self, data: bytes) -> int:
        if self.pos >= len(self.dialogue):
            raise AssertionError(f"unexpected write {bytes(data)!r}: the dialogue is over")
        want, answer = self.dialogue[self.pos]
        if bytes(data) != want:
            raise AssertionError(f"step {self.pos}: expected write {want!r}, got {bytes(data)!r}")
        self.pos += 1
        if answer:
            self.inbuf.extend(answer)
        return len(data)

    def flush(self):
        pass

    def readline(self) -> bytes:
        i = self.inbuf.find(b"\n")
        if i < 0:
            return b""  # a timeout: no complete line will ever come
        out = bytes(self.inbuf[: i + 1])
        del self.inbuf[: i + 1]
        return out

    def read(self, n: int = 1) -> bytes:
        out = bytes(self.inbuf[:n])
        del self.inbuf[:n]
        return out

    def close(self):
        self.closed = True

    def assert_done(self):
        if self.pos != len(self.dialogue):
            raise AssertionError(f"dialogue not finished: {len(self.dialogue) - self.pos} exchanges left, "
                                 f"next {self.dialogue[self.pos][0]!r}")
        if self.inbuf:
            raise AssertionError(f"unread device bytes {bytes(self.inbuf)!r}")


@contextlib.contextmanager
def expected_protocol(driver_cls, dialogue, **kwargs):
    """Construct ``driver_cls`` on a :class:`ScriptedPort` and check the whole dialogue was used."""
    kwargs.setdefault("timeout", 0.01)
    port = ScriptedPort(dialogue)
    drv = driver_cls(port, name=driver_cls.__name__, **kwargs)
    yield drv
    port.assert_done()

