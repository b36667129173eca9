"""The session file: SQLite (stdlib ``sqlite3``, WAL journal, ``synchronous=FULL``).

Tables: ``sessions`` (one row: name, protocol, the design JSON), ``stimuli`` (8-bit sRGB PNG by content
hash with the settings that rendered it), ``conditions`` (each condition's spec and stimulus),
``observers`` (an id, never a name unless one is given; the per-observer seed; simulated observers'
model), ``trials`` (each observer's planned trials) and ``responses``.

Durability. Each response is one transaction (``BEGIN IMMEDIATE`` … ``COMMIT``); a process killed at
any moment loses at most the trial on screen, and ``UNIQUE(observer, trial)`` makes a second answer
to the same trial fail (:class:`DuplicateResponse`) instead of being stored twice. A trial list is
stored whole before its first trial is shown, so a resumed run finds the first unanswered trial
(:meth:`SessionStore.next_trial`) and shows exactly what it would have shown. A new session file is
built under a temporary name and renamed into place (never half a session under the real name).
"""
from __future__ import annotations

import contextlib
import json
import os
import sqlite3
import tempfile
import time
from pathlib import Path

import numpy as np

from ..errors import BTFStudioError, InputError
from .design import Design, Trial, design_from_dict

__all__ = ["SessionStore", "DuplicateResponse", "SCHEMA_VERSION", "open_session"]

SCHEMA_VERSION = 1

SCHEMA = """
CREATE TABLE sessions (
    id INTEGER PRIMARY KEY CHECK (id = 1),
    name TEXT NOT NULL, protocol TEXT NOT NULL, design TEXT NOT NULL,
    created TEXT NOT NULL, software TEXT NOT NULL, schema INTEGER NOT NULL);
CREATE TABLE stimuli (
    hash TEXT PRIMARY KEY, width INTEGER NOT NULL, height INTEGER NOT NULL, png BLOB NOT NULL,
    settings TEXT NOT NULL, renderer TEXT NOT NULL, render_ms REAL, created TEXT NOT NULL);
CREATE TABLE conditions (
    id TEXT PRIMARY KEY, position INTEGER NOT NULL, grp TEXT NOT NULL, material TEXT NOT NULL,
    source TEXT NOT NULL, scene TEXT NOT NULL, role TEXT NOT NULL CHECK (role IN ('reference', 'candidate', 'catch')),
    spec TEXT NOT NULL, stimulus TEXT REFERENCES stimuli(hash), exposure_stops REAL);
CREATE TABLE observers (
    id TEXT PRIMARY KEY, name TEXT, seed INTEGER NOT NULL, kind TEXT NOT NULL CHECK (kind IN ('person', 'simulated')),
    model TEXT, created TEXT NOT NULL, info TEXT);
CREATE TABLE trials (
    observer TEXT NOT NULL REFERENCES observers(id), idx INTEGER NOT NULL, block TEXT NOT NULL,
    kind TEXT NOT NULL, grp TEXT NOT NULL, left_cond TEXT NOT NULL REFERENCES conditions(id),
    right_cond TEXT REFERENCES conditions(id), ref_cond TEXT REFERENCES conditions(id), correct TEXT,
    planned TEXT NOT NULL, PRIMARY KEY (observer, idx));
CREATE TABLE responses (
    id INTEGER PRIMARY KEY AUTOINCREMENT, observer TEXT NOT NULL, trial INTEGER NOT NULL,
    answer TEXT NOT NULL, chosen TEXT, rt_ms REAL NOT NULL, shown_at REAL, answered_at REAL,
    presented_ms REAL, timed_out INTEGER NOT NULL DEFAULT 0, pauses INTEGER NOT NULL DEFAULT 0,
    frame_ms REAL, stored_at TEXT NOT NULL,
    UNIQUE (observer, trial), FOREIGN KEY (observer, trial) REFERENCES trials(observer, idx));
"""

_TABLES = ("sessions", "stimuli", "conditions", "observers", "trials", "responses")


class DuplicateResponse(BTFStudioError):
    """A second answer to a trial that already has one (the unique constraint refused it)."""


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S")


def _connect(path, timeout: float = 10.0) -> sqlite3.Connection:
    con = sqlite3.connect(str(path), timeout=timeout, isolation_level=None, check_same_thread=False)
    con.execute("PRAGMA foreign_keys = ON")
    return con


class SessionStore:
    """An open session file. Use :meth:`create` for a new one and :func:`open_session` for an existing one."""

    def __init__(self, path, con: sqlite3.Connection):
        self.path = Path(path)
        self.con = con
        self._design: Design | None = None

    # ------------------------------------------------------------------ opening
    @classmethod
    def create(cls, path, design: Design, fill=None, *, overwrite: bool = False) -> "SessionStore":
        """Build a new session file for ``design``: ``fill(store)`` (rendering the stimuli) runs on a
        temporary file, which is renamed to ``path`` when it succeeds. Returns the open store."""
        path = Path(path)
        if path.exists() and not overwrite:
            raise InputError(path, "a new session file name", "an existing file (use --overwrite to replace it)")
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        os.close(fd)
        os.unlink(tmp)
        try:
            con = _connect(tmp)
            con.executescript("BEGIN;" + SCHEMA + "COMMIT;")
            from ..store import software_version
            con.execute("INSERT INTO sessions VALUES (1, ?, ?, ?, ?, ?, ?)",
                        (design.name, design.protocol, design.to_json(), _now(), software_version(), SCHEMA_VERSION))
            st = cls(tmp, con)
            st._design = design
            st._insert_conditions(design)
            if fill is not None:
                fill(st)
            con.close()
            for suffix in ("-wal", "-shm", "-journal"):
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(str(tmp) + suffix)
            os.replace(tmp, path)
        except BaseException:
            for suffix in ("", "-wal", "-shm", "-journal"):
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(str(tmp) + suffix)
            raise
        return open_session(path)

    def _insert_conditions(self, design: Design) -> None:
        from .design import catch_condition_ids
        rows, pos = [], 0
        for g in design.groups.values():
            for cid in g.conditions:
                c = design.conditions[cid]
                rows.append((cid, pos, g.id, c.material, c.source, c.scene,
                             "reference" if c.is_reference else "candidate", json.dumps(c.spec, sort_keys=True)))
                pos += 1
            if design.options.catch:
                ref = design.conditions[g.reference]
                wid = catch_condition_ids(design, g.id)["wrong"]
                src = {"id": f"catch-{design.options.catch_distortion}", "kind": "distorted",
                       "distortion": design.options.catch_distortion, "strength": 1.0, "of": ref.source, "seed": 0}
                spec = dict(ref.spec, source=src, base_source=ref.spec["source"])
                rows.append((wid, pos, g.id, ref.material, src["id"], ref.scene, "catch",
                             json.dumps(spec, sort_keys=True)))
                pos += 1
        with self.transaction():
            self.con.executemany("INSERT INTO conditions (id, position, grp, material, source, scene, role, spec) "
                                 "VALUES (?, ?, ?, ?, ?, ?, ?, ?)", rows)

    def close(self) -> None:
        with contextlib.suppress(sqlite3.ProgrammingError):
            self.con.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    @contextlib.contextmanager
    def transaction(self):
        """``BEGIN IMMEDIATE`` … ``COMMIT`` (``ROLLBACK`` on an exception)."""
        self.con.execute("BEGIN IMMEDIATE")
        try:
            yield self.con
        except BaseException:
            self.con.execute("ROLLBACK")
            raise
        self.con.execute("COMMIT")

    # ------------------------------------------------------------------ session
    @property
    def design(self) -> Design:
        if self._design is None:
            row = self.con.execute("SELECT design FROM sessions WHERE id = 1").fetchone()
            self._design = design_from_dict(json.loads(row[0]), "/", str(self.path))
        return self._design

    def info(self) -> dict:
        name, protocol, created, software = self.con.execute(
            "SELECT name, protocol, created, software FROM sessions WHERE id = 1").fetchone()
        n = {t: self.con.execute(f"SELECT COUNT(*) FROM {t}").fetchone()[0] for t in _TABLES[1:]}
        return {"path": str(self.path), "name": name, "protocol": protocol, "created": created, "software": software,
                **{f"{k}": v for k, v in n.items()}}

    # ------------------------------------------------------------------ conditions and stimuli
    def conditions(self) -> list[dict]:
        cur = self.con.execute("SELECT id, position, grp, material, source, scene, role, spec, stimulus, exposure_stops "
                               "FROM conditions ORDER BY position")
        keys = ("id", "position", "group", "material", "source", "scene", "role", "spec", "stimulus", "exposure_stops")
        out = []
        for r in cur:
            d = dict(zip(keys, r))
            d["spec"] = json.loads(d["spec"])
            out.append(d)
        return out

    def put_stimulus(self, condition: str, stim, exposure_stops: float) -> None:
        """Store a :class:`~.stimuli.RenderedStimulus` (once per hash) and point the condition at it."""
        from ..imageio import encode_png8
        png = encode_png8(stim.pixels)
        with self.transaction():
            self.con.execute("INSERT OR IGNORE INTO stimuli VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                             (stim.hash, int(stim.pixels.shape[1]), int(stim.pixels.shape[0]), png,
                              json.dumps(stim.settings, sort_keys=True, default=str), stim.renderer, stim.render_ms,
                              _now()))
            self.con.execute("UPDATE conditions SET stimulus = ?, exposure_stops = ? WHERE id = ?",
                             (stim.hash, float(exposure_stops), condition))

    def stimulus_pixels(self, h: str) -> np.ndarray:
        """The 8-bit sRGB pixels (H, W, 3) of a stored stimulus."""
        import cv2
        row = self.con.execute("SELECT png FROM stimuli WHERE hash = ?", (h,)).fetchone()
        if row is None:
            raise InputError(self.path, f"stimulus {h[:12]}…", "no such stimulus")
        a = cv2.imdecode(np.frombuffer(row[0], np.uint8), cv2.IMREAD_COLOR)
        return np.ascontiguousarray(cv2.cvtColor(a, cv2.COLOR_BGR2RGB))

    def stimulus_png(self, h: str) -> bytes:
        row = self.con.execute("SELECT png FROM stimuli WHERE hash = ?", (h,)).fetchone()
        if row is None:
            raise InputError(self.path, f"stimulus {h[:12]}…", "no such stimulus")
        return bytes(row[0])

    def stimulus_of(self, condition: str) -> str | None:
        row = self.con.execute("SELECT stimulus FROM conditions WHERE id = ?", (condition,)).fetchone()
        if row is None:
            raise InputError(self.path, f"condition {condition!r}", "no such condition")
        return row[0]

    def stimuli(self) -> list[dict]:
        cur = self.con.execute("SELECT hash, width, height, settings, renderer, render_ms FROM stimuli")
        return [{"hash": h, "width": w, "height": ht, "settings": json.loads(s), "renderer": r, "render_ms": ms}
                for h, w, ht, s, r, ms in cur]

    # ------------------------------------------------------------------ observers and trials
    def observers(self) -> list[dict]:
        cur = self.con.execute("SELECT id, name, seed, kind, model, created, info FROM observers ORDER BY created, id")
        return [{"id": i, "name": n, "seed": s, "kind": k, "model": json.loads(m) if m else None, "created": c,
                 "info": json.loads(inf) if inf else None} for i, n, s, k, m, c, inf in cur]

    def has_observer(self, observer: str) -> bool:
        return self.con.execute("SELECT 1 FROM observers WHERE id = ?", (observer,)).fetchone() is not None

    def add_observer(self, observer: str, *, name: str | None = None, kind: str = "person", model=None,
                     trials: list[Trial] | None = None, info: dict | None = None) -> bool:
        """Register an observer with their planned trials in one transaction. Returns False (and changes
        nothing) when the observer exists already."""
        from .design import observer_seed
        observer = str(observer).strip()
        if not observer:
            raise InputError("observer id", "a non-empty id", repr(observer))
        if self.has_observer(observer):
            return False
        with self.transaction():
            self.con.execute("INSERT INTO observers VALUES (?, ?, ?, ?, ?, ?, ?)",
                             (observer, name, observer_seed(self.design.options.seed, observer), kind,
                              json.dumps(model) if model is not None else None, _now(),
                              json.dumps(info) if info else None))
            if trials:
                self._insert_trials(trials)
        return True

    def add_trials(self, trials: list[Trial]) -> None:
        with self.transaction():
            self._insert_trials(trials)

    def _insert_trials(self, trials):
        now = _now()
        self.con.executemany("INSERT INTO trials VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                             [(t.observer, t.index, t.block, t.kind, t.group, t.left, t.right, t.reference,
                               t.correct, now) for t in trials])

    def trials(self, observer: str) -> list[Trial]:
        cur = self.con.execute("SELECT observer, idx, block, kind, grp, left_cond, right_cond, ref_cond, correct "
                               "FROM trials WHERE observer = ? ORDER BY idx", (observer,))
        return [Trial(*r) for r in cur]

    def n_trials(self, observer: str, block: str | None = None) -> int:
        if block is None:
            return self.con.execute("SELECT COUNT(*) FROM trials WHERE observer = ?", (observer,)).fetchone()[0]
        return self.con.execute("SELECT COUNT(*) FROM trials WHERE observer = ? AND block = ?",
                                (observer, block)).fetchone()[0]

    def next_trial(self, observer: str) -> Trial | None:
        """The first planned trial of ``observer`` without a response (None when all are answered)."""
        r = self.con.execute(
            "SELECT t.observer, t.idx, t.block, t.kind, t.grp, t.left_cond, t.right_cond, t.ref_cond, t.correct "
            "FROM trials t LEFT JOIN responses r ON r.observer = t.observer AND r.trial = t.idx "
            "WHERE t.observer = ? AND r.id IS NULL ORDER BY t.idx LIMIT 1", (observer,)).fetchone()
        return Trial(*r) if r else None

    def n_answered(self, observer: str | None = None) -> int:
        if observer is None:
            return self.con.execute("SELECT COUNT(*) FROM responses").fetchone()[0]
        return self.con.execute("SELECT COUNT(*) FROM responses WHERE observer = ?", (observer,)).fetchone()[0]

    # ------------------------------------------------------------------ responses
    def record_response(self, trial: Trial, answer: str, rt_ms: float, *, shown_at: float | None = None,
                        answered_at: float | None = None, presented_ms: float | None = None,
                        timed_out: bool = False, pauses: int = 0, frame_ms: float | None = None) -> str | None:
        """Store one answer in its own transaction; returns the chosen condition id (None for ratings).

        ``answer`` is 'left' or 'right' (2AFC) or '1'…'5' (rating). Raises :class:`DuplicateResponse` when the
        trial already has an answer, :class:`InputError` for an answer the protocol does not have."""
        answer = str(answer)
        if trial.right is None:
            if answer not in ("1", "2", "3", "4", "5"):
                raise InputError(f"answer to trial {trial.index}", "a rating 1-5", repr(answer))
            chosen = None
        else:
            if answer not in ("left", "right"):
                raise InputError(f"answer to trial {trial.index}", "'left' or 'right'", repr(answer))
            chosen = trial.left if answer == "left" else trial.right
        try:
            with self.transaction():
                self.con.execute(
                    "INSERT INTO responses (observer, trial, answer, chosen, rt_ms, shown_at, answered_at, presented_ms, "
                    "timed_out, pauses, frame_ms, stored_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    (trial.observer, int(trial.index), answer, chosen, float(rt_ms), shown_at, answered_at,
                     presented_ms, int(bool(timed_out)), int(pauses), frame_ms, _now()))
        except sqlite3.IntegrityError as exc:
            if "UNIQUE" in str(exc):
                raise DuplicateResponse(f"{self.path}: trial {trial.index} of observer {trial.observer!r} "
                                        f"already has an answer; not stored twice") from None
            raise InputError(self.path, f"trial {trial.index} of observer {trial.observer!r} planned",
                             f"no such trial ({exc})") from None
        return chosen

    def responses(self, observer: str | None = None) -> list[dict]:
        """Every response joined with its trial, in (observer, trial) order."""
        q = ("SELECT r.observer, r.trial, t.block, t.kind, t.grp, t.left_cond, t.right_cond, t.ref_cond, t.correct, "
             "r.answer, r.chosen, r.rt_ms, r.shown_at, r.answered_at, r.presented_ms, r.timed_out, r.pauses, r.frame_ms, "
             "r.stored_at, r.id FROM responses r JOIN trials t ON t.observer = r.observer AND t.idx = r.trial")
        args = ()
        if observer is not None:
            q += " WHERE r.observer = ?"
            args = (observer,)
        q += " ORDER BY r.observer, r.trial"
        keys = ("observer", "trial", "block", "kind", "group", "left", "right", "reference", "correct", "answer",
                "chosen", "rt_ms", "shown_at", "answered_at", "presented_ms", "timed_out", "pauses", "frame_ms",
                "stored_at", "id")
        return [dict(zip(keys, r)) for r in self.con.execute(q, args)]


def open_session(path) -> SessionStore:
    """Open an existing session file (WAL journal; a run killed earlier is recovered by SQLite)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "a session file (made by `btfstudio session new`)", "no such file")
    try:
        con = _connect(path)
        con.execute("PRAGMA journal_mode = WAL")
        con.execute("PRAGMA synchronous = FULL")
        con.execute("PRAGMA busy_timeout = 10000")
        tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
    except sqlite3.DatabaseError as exc:
        raise InputError(path, "a BTF Studio session file (SQLite)", f"not a database ({exc})") from None
    missing = [t for t in _TABLES if t not in tables]
    if missing:
        con.close()
        raise InputError(path, "a BTF Studio session file", f"a database without the tables {missing}")
    v = con.execute("SELECT schema FROM sessions WHERE id = 1").fetchone()
    if v is None or int(v[0]) > SCHEMA_VERSION:
        con.close()
        raise InputError(path, f"session schema ≤ {SCHEMA_VERSION}", f"{v[0] if v else 'no session row'}")
    return SessionStore(path, con)
