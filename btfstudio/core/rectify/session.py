"""The read side of a capture session folder: what rectification (and ``btfstudio info``) needs to open one.

A session folder is written by the capture engine (:mod:`btfstudio.hardware.capture`, whose docstring
describes the layout: ``session.json``, the append-only ``journal.jsonl`` and ``frames/NNNNN.dng``); this
module only reads it, so that rectifying a capture needs neither the hardware package nor the command line.
:class:`btfstudio.hardware.capture.Session` extends :class:`CaptureSession` with the write side (the plan
object, the rig, appending to the journal).

Crash safety on the read side: a partial last journal line (a capture still writing, or killed) is not a
record; a frame counts as captured when its record exists and its file has the journalled size and checksum.
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

from ..errors import InputError

__all__ = ["FORMAT", "JournalReader", "CaptureSession", "is_session", "open_session", "open_session_or_folder",
           "describe_session"]

#: ``format`` of a capture session's ``session.json``.
FORMAT = "btfstudio-capture"


class JournalReader:
    """The records of an append-only JSON-lines journal (a partial last line is not a record)."""

    def __init__(self, path):
        self.path = Path(path)

    def records(self):
        if not self.path.exists():
            return
        with open(self.path, "rb") as fh:
            for raw in fh:
                if not raw.endswith(b"\n"):
                    break          # a partial last line is not a record
                try:
                    yield json.loads(raw)
                except ValueError:
                    continue


def is_session(path) -> bool:
    """Whether ``path`` is a capture session folder (its ``session.json`` says so)."""
    p = Path(path) / "session.json"
    if not p.is_file():
        return False
    try:
        return json.loads(p.read_text()).get("format") == FORMAT
    except (OSError, ValueError):
        return False


def _sha256(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


class CaptureSession:
    """A capture session folder, read only.

    Attributes
    ----------
    path : Path
    meta : dict
        ``session.json``.
    journal : JournalReader
    """

    journal_class = JournalReader

    def __init__(self, path):
        self.path = Path(path)
        if not is_session(self.path):
            raise InputError(self.path, "a capture session folder (session.json with format "
                             f"{FORMAT!r})", "no such session" if not self.path.exists() else "something else")
        self.meta = json.loads((self.path / "session.json").read_text())
        self.journal = self.journal_class(self.path / "journal.jsonl")

    # ------------------------------------------------------------------ the plan, as written
    @property
    def plan_name(self) -> str:
        return str(self.meta["plan"]["name"])

    @property
    def planned(self) -> int:
        """Frames in the plan."""
        return len(self.meta["plan"]["angles"])

    def _sampling(self, key):
        from ..geometry import Sampling
        s = self.meta["plan"].get(key)
        return None if s is None else Sampling.from_angles(s["name"], s["angles"])

    @property
    def views(self):
        """The plan's view sampling (None for a custom list of pairs)."""
        return self._sampling("views")

    @property
    def lights(self):
        """The plan's light sampling (None for a custom list of pairs)."""
        return self._sampling("lights")

    # ------------------------------------------------------------------ frames
    @property
    def frames_dir(self) -> Path:
        return self.path / "frames"

    def frame_file(self, index: int) -> str:
        return f"frames/{int(index):05d}.dng"

    def records(self) -> list[dict]:
        return list(self.journal.records())

    def frame_records(self) -> list[dict]:
        return [r for r in self.journal.records() if r.get("event") == "frame"]

    def frames(self):
        """Yield the frame records (dicts with 'index', 'theta_l', 'phi_l', 'theta_v', 'phi_v', 'file',
        'sha256', 'truth', ...), one per captured plan position (its latest record), by plan position."""
        latest: dict[int, dict] = {}
        for r in self.frame_records():
            latest[int(r["index"])] = r
        for k in sorted(latest):
            yield latest[k]

    def captured(self, verify="auto") -> dict[int, dict]:
        """{index: record} of frames whose file exists with the journalled size and checksum.

        ``verify``: True hashes every file, False checks sizes only, ``"auto"`` hashes everything when the
        session holds at most 2 GiB of frames, else the last 16 frames (files are renamed into place only
        when complete, so a size match is a strong check already).
        """
        recs = self.frame_records()
        if verify == "auto":
            total = sum(int(r.get("bytes", 0)) for r in recs)
            hash_from = 0 if total <= 2 * 1024 ** 3 else max(0, len(recs) - 16)
        else:
            hash_from = 0 if verify else len(recs)
        out = {}
        for i, r in enumerate(recs):
            f = self.path / r["file"]
            try:
                if f.stat().st_size != r["bytes"]:
                    continue
            except OSError:
                continue
            if i >= hash_from and _sha256(f) != r["sha256"]:
                continue
            out[int(r["index"])] = r
        return out

    def describe(self, verify="auto") -> dict:
        return describe_session(self, verify=verify)


def open_session(path) -> CaptureSession:
    """Open an existing capture session folder for reading."""
    return CaptureSession(path)


def open_session_or_folder(path):
    """A :class:`CaptureSession` when ``path`` is one, else the folder itself (a folder holding only a
    ``journal.jsonl`` and frames, as :mod:`btfstudio.core.rectify.sim` writes, is read by
    :func:`btfstudio.core.rectify.batch.rectify_session` directly)."""
    return CaptureSession(path) if is_session(path) else Path(path)


def describe_session(session, verify="auto") -> dict:
    """``{"planned", "captured", "missing", "duplicates", ...}`` of a session (``btfstudio info SESSION``)."""
    s = session if isinstance(session, CaptureSession) else CaptureSession(session)
    recs = s.frame_records()
    counts: dict[int, int] = {}
    for r in recs:
        if not r.get("replaces"):      # a re-take of a frame whose file was lost is not a duplicate
            counts[int(r["index"])] = counts.get(int(r["index"]), 0) + 1
    good = s.captured(verify=verify)
    planned = s.planned
    state = "new"
    for r in s.records():
        if r.get("event") in ("start", "pause", "abort", "done"):
            state = {"start": "interrupted", "pause": "paused", "abort": "aborted", "done": "done"}[r["event"]]
    if state == "interrupted" and len(good) == planned:
        state = "done"
    return {"kind": "capture session", "path": str(s.path), "plan": s.plan_name, "rig": s.meta["rig"]["name"],
            "material": s.meta.get("material"), "planned": planned, "captured": len(good),
            "missing": planned - len(good), "duplicates": int(sum(c - 1 for c in counts.values() if c > 1)),
            "state": state, "planned_duration_h": s.meta.get("planned_duration", {}).get("total_h")}
