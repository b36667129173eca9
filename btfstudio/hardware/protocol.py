"""The line protocol spoken by every device of the gonioreflectometer rig (real firmware or simulator).

Framing
-------
Every message is one ASCII line::

    #<tag> <BODY>*<HH>\\n

* ``tag`` is a decimal request number chosen by the host (1..9999, then wrapping to 1). The device
  repeats it in its reply, so that a late reply to an earlier request (after a host time-out) is
  recognised as stale and discarded instead of being taken for the answer to the current request.
* ``BODY`` is a command word followed by space-separated tokens; a token ``key=value`` is a field,
  any other token a positional argument. Values never contain spaces (binary or free text travels
  base64-encoded).
* ``HH`` is the XOR of all bytes before ``*`` (the ``#``, tag, space and body), as two upper-case hex
  digits, as in NMEA 0183. A line whose checksum does not match is rejected: a device answers
  ``ERR CHECKSUM`` (with tag ``0`` when the tag itself is unreadable), the host discards it and asks
  again.
* A reply announcing a binary payload (``DATA ... n=<bytes> sha256=<hex>``) is followed by exactly
  ``n`` raw bytes; the host checks their SHA-256 and asks again on a mismatch.

Replies are ``OK [fields]`` (command accepted), ``ERR <CODE> [message words]`` (refused), or the query
keyword with fields (``POS yaw=12.5 tilt=0``). Error codes: ``SYNTAX`` (unparsable line), ``CHECKSUM``,
``UNKNOWN`` (unknown command), ``ARG`` (bad or missing argument), ``LIMIT`` (target beyond a soft
limit), ``NOTHOMED`` (motion before homing), ``STALLED`` (an axis is stalled; send ``CLR``),
``NOTREADY`` (lamp not warm, camera busy), ``NOFRAME`` (no such frame in the camera buffer).

Every command is idempotent: re-sending it after a lost reply does no harm (moves are absolute,
homing restarts, triggers carry the frame id and a repeated id is not exposed twice).

Devices
-------
**Motion controller** (sample robot, camera rail, lamp arm; one firmware, ``axes`` differ):

====================  ======================================================  ==========================
command               reply                                                   notes
====================  ======================================================  ==========================
``*IDN?``             ``IDN model=M serial=S fw=F axes=a,b,c``
``HOME [axis ...]``   ``OK t=<s>``                                            homes (all) axes; t = time
``MOVE a=v [b=v]``    ``OK t=<s>`` / ``ERR LIMIT a v lo hi`` / ``ERR NOTHOMED``  absolute, degrees (rail: deg)
``POS?``              ``POS a=v b=v ...``                                     reported (encoder) position
``STAT?``             ``STAT state=IDLE|MOVING|HOMING|STALLED homed=0|1``
``LIM?``              ``LIM a=lo:hi ...``                                     soft limits
``SPD?``              ``SPD a=deg_per_s ...``
``STOP``              ``OK``                                                  decelerate and hold
``CLR``               ``OK``                                                  clear a stall (needs re-home)
====================  ======================================================  ==========================

Motion time: axes move simultaneously at their own constant speed, so a move takes
``max_a |Δa| / speed_a`` (``t`` in the ``OK`` reply); homing runs every axis to its index mark at
zero. A stalled axis stops where it is, reports ``state=STALLED homed=0`` and refuses moves until
``CLR`` and ``HOME``.

**Lamp** (HMI with Fresnel lens): ``*IDN?`` -> ``IDN ...``; ``ON`` -> ``OK t=<warm-up s>``;
``OFF`` -> ``OK``; ``STAT?`` -> ``STAT state=OFF|WARMING|READY level=<0..1>``. The output rises
during the warm-up and is stable (``READY``) after it; the host waits for ``READY`` before exposing.

**Camera** (remote-controlled still camera with a raw sensor):

====================  ======================================================
``*IDN?``             ``IDN model=M serial=S fw=F``
``CFG?``              ``CFG width=W height=H bits=12 black=B white=W cfa=RGGB``
``EXP s=<seconds>``   ``OK``  (exposure time); ``EXP?`` -> ``EXP s=<seconds>``
``TRIG id=<n>``       ``OK t=<s>`` exposure + readout time; a repeated id is not re-exposed
``STAT?``             ``STAT state=IDLE|EXPOSING|READOUT last=<id>``
``DATA? id=<n>``      ``DATA id=n n=<bytes> sha256=<hex>`` + n bytes (a DNG file) / ``ERR NOFRAME``
``META? id=<n>``      ``META id=n b64=<base64 JSON>`` (simulator only: the true pose of the frame)
``DEL id=<n>``        ``OK`` (free the frame buffer)
====================  ======================================================
"""
from __future__ import annotations

import base64
import json
from dataclasses import dataclass, field

from ..core.errors import DeviceError

__all__ = ["checksum", "frame", "parse_line", "Message", "ProtocolError", "format_value", "encode_json",
           "decode_json", "ERROR_CODES", "MAX_TAG"]

MAX_TAG = 9999
ERROR_CODES = ("SYNTAX", "CHECKSUM", "UNKNOWN", "ARG", "LIMIT", "NOTHOMED", "STALLED", "NOTREADY", "NOFRAME")


class ProtocolError(DeviceError):
    """A line that violates the framing (no tag, bad checksum, non-ASCII...)."""


def checksum(data: bytes) -> str:
    """NMEA-style XOR checksum of ``data`` as two upper-case hex digits."""
    x = 0
    for b in data:
        x ^= b
    return f"{x:02X}"


def format_value(v) -> str:
    """A field value as protocol text: floats with up to 9 significant decimals, no spaces."""
    if isinstance(v, bool):
        return "1" if v else "0"
    if isinstance(v, float):
        s = f"{v:.9f}".rstrip("0").rstrip(".")
        return "0" if s in ("-0", "") else s
    s = str(v)
    if " " in s or "\n" in s:
        raise ValueError(f"protocol value with whitespace: {s!r}")
    return s


def frame(tag: int, word: str, *args, **fields) -> bytes:
    """One framed line: ``#tag WORD args... key=value...*HH\\n``."""
    toks = [word] + [format_value(a) for a in args] + [f"{k}={format_value(v)}" for k, v in fields.items()]
    head = f"#{int(tag)} {' '.join(toks)}".encode("ascii")
    return head + b"*" + checksum(head).encode("ascii") + b"\n"


@dataclass
class Message:
    """A parsed line: ``tag``, command or reply ``word``, positional ``args`` and ``fields``."""

    tag: int
    word: str
    args: list = field(default_factory=list)
    fields: dict = field(default_factory=dict)
    raw: bytes = b""

    def __getitem__(self, key):
        return self.fields[key]

    def get(self, key, default=None):
        return self.fields.get(key, default)

    def float(self, key) -> float:
        try:
            return float(self.fields[key])
        except (KeyError, ValueError):
            raise ProtocolError("device reply", f"a numeric field {key!r}", repr(self.raw)) from None

    @property
    def ok(self) -> bool:
        return self.word != "ERR"

    @property
    def error_code(self) -> str | None:
        return self.args[0] if self.word == "ERR" and self.args else None

    @property
    def text(self) -> str:
        return " ".join(self.args[1:]) if self.word == "ERR" else " ".join(self.args)


def parse_line(line: bytes, source: str = "device") -> Message:
    """Parse one framed line (with or without its trailing newline).

    Raises
    ------
    ProtocolError
        When the line is not ASCII, has no ``#tag``, no ``*HH`` or a wrong checksum.
    """
    raw = bytes(line)
    body = raw.rstrip(b"\r\n")
    if not body.startswith(b"#") or len(body) < 6 or body[-3:-2] != b"*":
        raise ProtocolError(source, "a line '#tag BODY*HH'", repr(raw[:80]))
    head, cks = body[:-3], body[-2:]
    try:
        cks_s = cks.decode("ascii")
        text = head.decode("ascii")
    except UnicodeDecodeError:
        raise ProtocolError(source, "an ASCII line", repr(raw[:80])) from None
    if checksum(head) != cks_s.upper():
        raise ProtocolError(source, f"checksum {checksum(head)}", f"{cks_s} in {raw[:80]!r}")
    toks = text[1:].split(" ")
    try:
        tag = int(toks[0])
    except ValueError:
        raise ProtocolError(source, "a numeric tag after '#'", repr(raw[:80])) from None
    if len(toks) < 2 or not toks[1]:
        raise ProtocolError(source, "a command or reply word", repr(raw[:80]))
    args, fields = [], {}
    for t in toks[2:]:
        if not t:
            continue
        if "=" in t:
            k, v = t.split("=", 1)
            fields[k] = v
        else:
            args.append(t)
    return Message(tag, toks[1], args, fields, raw)


def encode_json(obj) -> str:
    """JSON as a space-free base64 field value."""
    return base64.b64encode(json.dumps(obj, separators=(",", ":")).encode()).decode("ascii")


def decode_json(s: str):
    return json.loads(base64.b64decode(s.encode("ascii")))
