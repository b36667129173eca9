"""Fault injection for the simulated rig.

Spec: comma-separated items ``kind[@device[:WORD]]=value``, plus ``seed=N``. ``value`` is a probability per
command (``0.05``) or ``#N`` (exactly once, at the device's N-th command, or its N-th ``WORD`` command such
as ``TRIG`` or ``MOVE``), optionally followed by ``/SECONDS`` (a duration for ``delay`` and ``disconnect``,
wall-clock seconds).

=============  ============================================================================================
kind           effect
=============  ============================================================================================
``drop``       the command is executed but its reply is never sent (the host times out and re-sends)
``garble``     one byte of the reply (or of a binary payload) is corrupted (the checksum catches it)
``delay``      the reply is sent late, after ``/SECONDS`` (default 1.5 s): a stale reply for the host
``disconnect`` the device closes its connection and refuses new ones for ``/SECONDS`` (default 1 s)
``stall``      a motor stalls part-way through a move (motion controllers only): ``STALLED`` until cleared
``down``       the device goes away and does not come back within the run (``#N`` only; for pause tests)
=============  ============================================================================================

Examples: ``drop=0.05,garble=0.05``; ``disconnect@robot=#12/0.8,stall@rail=#5``; ``down@camera:TRIG=#4``.
"""
from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

from ...core.errors import InputError

__all__ = ["FaultSpec", "FaultInjector", "parse_faults", "KINDS"]

KINDS = ("drop", "garble", "delay", "disconnect", "stall", "down")
DEFAULT_DURATION = {"delay": 1.5, "disconnect": 1.0, "down": 1e9}


@dataclass
class FaultSpec:
    kind: str
    device: str | None
    prob: float | None
    at: int | None
    duration: float
    word: str | None = None


def parse_faults(spec: str | None) -> tuple[list[FaultSpec], int]:
    """Parse a fault spec into (faults, seed)."""
    faults, seed = [], 0
    if not spec:
        return faults, seed
    for item in str(spec).split(","):
        item = item.strip()
        if not item:
            continue
        if "=" not in item:
            raise InputError("--faults", "items kind[@device]=value (see btfstudio.hardware.sim.faults)", repr(item))
        key, val = item.split("=", 1)
        if key == "seed":
            try:
                seed = int(val)
            except ValueError:
                raise InputError("--faults", "seed=<integer>", repr(item)) from None
            continue
        kind, _, dev = key.partition("@")
        dev, _, word = dev.partition(":")
        if kind not in KINDS:
            raise InputError("--faults", f"a fault kind among {KINDS}", repr(kind))
        val, _, dur = val.partition("/")
        try:
            duration = float(dur) if dur else DEFAULT_DURATION.get(kind, 0.0)
            if val.startswith("#"):
                prob, at = None, int(val[1:])
            else:
                prob, at = float(val), None
                if not 0.0 <= prob <= 1.0:
                    raise ValueError
        except ValueError:
            raise InputError("--faults", "a probability in [0, 1] or #N, optionally /SECONDS", repr(item)) from None
        if kind == "down" and at is None:
            raise InputError("--faults", "down@device=#N (a device lost for good at its N-th command)", repr(item))
        faults.append(FaultSpec(kind, dev or None, prob, at, duration, word or None))
    return faults, seed


class FaultInjector:
    """Decides, per device command, which faults strike (seeded, thread-safe)."""

    def __init__(self, spec: str | None = None):
        self.faults, self.seed = parse_faults(spec)
        self.spec = spec or ""
        self._rng = {}
        self._count = {}
        self._lock = threading.Lock()
        self.log: list[tuple[str, str, int]] = []   # (device, kind, command number)

    def _rng_for(self, device: str) -> np.random.Generator:
        if device not in self._rng:
            h = sum((i + 1) * ord(c) for i, c in enumerate(device))
            self._rng[device] = np.random.default_rng([self.seed, h])
        return self._rng[device]

    def on_command(self, device: str, word: str = "") -> list[FaultSpec]:
        """The faults that strike this ``word`` command of ``device`` (counts the command)."""
        with self._lock:
            n = self._count.get(device, 0) + 1
            self._count[device] = n
            nw = self._count.get((device, word), 0) + 1
            self._count[(device, word)] = nw
            rng = self._rng_for(device)
            hits = []
            for f in self.faults:
                if f.kind == "stall" or (f.device and f.device != device) or (f.word and f.word != word):
                    continue
                if f.at is not None:
                    if f.at == (nw if f.word else n):
                        hits.append(f)
                elif f.prob and rng.random() < f.prob:
                    hits.append(f)
            for f in hits:
                self.log.append((device, f.kind, n))
            return hits

    def stall(self, device: str) -> float | None:
        """For a move of ``device``: the fraction of the path where a motor stalls, or None."""
        with self._lock:
            n = self._count.get(device, 0)
            rng = self._rng_for(device)
            for f in self.faults:
                if f.kind != "stall" or (f.device and f.device != device):
                    continue
                if f.word:
                    n = self._count.get((device, f.word), 0)
                if (f.at is not None and f.at == n) or (f.at is None and f.prob and rng.random() < f.prob):
                    self.log.append((device, "stall", n))
                    return float(rng.uniform(0.2, 0.8))
            return None
