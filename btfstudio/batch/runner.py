"""The batch driver: materials × stages, phases of tasks, on any executor; resumable; a report.

:func:`run_plan` (and :class:`BatchRun` for callers that watch it live, like the Batch panel) walks
every material's stages in pipeline order (:data:`~.stages.AFTER`): a stage starts when the stages it
needs have finished, its phases' tasks are submitted as soon as they are known (a task whose part
exists is counted ``done before`` and not submitted), and the client only reads small parts to plan
the next phase. A task that fails marks its stage failed when the phase's other tasks have ended;
the stages after it in that material are ``blocked``; every other material goes on.

Progress and cancel: ``progress.update`` is called with the tasks finished over the tasks known, and
raises :class:`~btfstudio.core.errors.Cancelled` when the caller cancelled; the driver then cancels
the futures it submitted (finished parts stay; a rerun resumes). ``on_update(snapshot)`` receives
:meth:`BatchRun.snapshot` after every change (at most ten times a second), from the driver's thread.
"""
from __future__ import annotations

import os
import threading
import time
from dataclasses import dataclass, field

from ..core.errors import Cancelled, InputError
from .cluster import make_executor, parse_scheduler
from .plan import Plan
from .stages import AFTER, MaterialContext, phases
from .tasks import error_text, journal_counts

WAITING, RUNNING, DONE, FAILED, BLOCKED, CANCELLED = "waiting", "running", "done", "failed", "blocked", "cancelled"
TERMINAL = (DONE, FAILED, BLOCKED, CANCELLED)


class BatchFailed(InputError):
    """A batch stage did not complete (the message carries its first task error, which names the file)."""

    def __init__(self, source, found: str):
        super().__init__(source, "every task of the stage to complete", found)


@dataclass
class Cell:
    """One material × stage of a run."""

    material: str
    stage: str
    state: str = WAITING
    total: int = 0          # tasks known so far
    finished: int = 0       # finished this run (ran or found done by the worker)
    ran: int = 0            # actually computed this run
    before: int = 0         # parts found done before submitting
    failed: int = 0
    seconds: float = 0.0    # task seconds (summed over workers)
    errors: list = field(default_factory=list)
    pending: set = field(default_factory=set)
    gen: object = None
    started: float | None = None
    ended: float | None = None

    @property
    def done_tasks(self) -> int:
        return self.finished + self.before

    def as_dict(self) -> dict:
        return {"state": self.state, "tasks": self.total, "done": self.done_tasks, "ran": self.ran,
                "done_before": self.before + (self.finished - self.ran), "failed": self.failed,
                "task_seconds": round(self.seconds, 3),
                "wall_seconds": None if self.started is None else round((self.ended or time.monotonic()) - self.started, 3),
                "error": self.errors[0] if self.errors else None, "errors": list(self.errors[:20])}


class BatchRun:
    """One run of a plan; :meth:`run` drives it, :meth:`snapshot` can be read from any thread."""

    def __init__(self, plan: Plan, scheduler: str | None = None, *, client=None, on_update=None):
        self.plan = plan
        self.scheduler = scheduler
        self.client = client
        self.on_update = on_update
        self.columns = plan.columns()
        self.cells = {(s.name, c): Cell(s.name, c) for s in plan.sources for c in self.columns}
        self.contexts: dict = {}
        self.executor = None
        self.costs: list = []          # per finished task: stage, fn, seconds, memory, bytes (for the bench)
        self._lock = threading.Lock()
        self._last_notify = 0.0
        self.t0 = None
        self.seconds = None
        self.cancelled = False

    # ------------------------------------------------------------------ reading
    def snapshot(self) -> dict:
        """{"columns": [...], "materials": {name: {column: cell dict}}, "stages": {column: {done, total}},
        "done", "total", "running"} — a copy, safe to read from another thread."""
        with self._lock:
            mats, agg = {}, {c: {"done": 0, "total": 0, "failed": 0, "states": {}} for c in self.columns}
            for (m, c), cell in self.cells.items():
                d = cell.as_dict()
                mats.setdefault(m, {})[c] = d
                a = agg[c]
                a["done"] += d["done"]
                a["total"] += d["tasks"]
                a["failed"] += d["failed"]
                a["states"][d["state"]] = a["states"].get(d["state"], 0) + 1
            done = sum(a["done"] for a in agg.values())
            total = sum(a["total"] for a in agg.values())
            return {"columns": list(self.columns), "materials": mats, "stages": agg, "done": done, "total": total,
                    "finished": all(cell.state in TERMINAL for cell in self.cells.values()),
                    "elapsed": 0.0 if self.t0 is None else time.monotonic() - self.t0}

    def _notify(self, force=False):
        if self.on_update is None:
            return
        now = time.monotonic()
        if force or now - self._last_notify >= 0.1:
            self._last_notify = now
            self.on_update(self.snapshot())

    # ------------------------------------------------------------------ driving
    def run(self, progress=None) -> dict:
        """Run to the end (or until cancelled); returns :meth:`report`."""
        os.makedirs(self.plan.workdir, exist_ok=True)
        self.t0 = time.monotonic()
        self.executor = make_executor(self.scheduler, threads=self.plan.options.threads,
                                      memory_limit=self.plan.options.memory_limit, client=self.client)
        threads = getattr(self.executor, "threads", 0)
        if parse_scheduler(self.scheduler)[0] == "in-process" and self.client is None:
            threads = int(self.plan.options.threads or 0)
        self.threads = threads
        for s in self.plan.sources:
            self.contexts[s.name] = MaterialContext(self.plan, s, threads)
        try:
            while True:
                if progress is not None:
                    snap = self.snapshot()
                    progress.update(snap["done"], max(1, snap["total"]),
                                    f"{snap['done']}/{snap['total']} tasks")
                self._start_ready()
                if all(c.state in TERMINAL for c in self.cells.values()):
                    break
                for spec, res, exc in self.executor.wait(0.2):
                    self._finished(spec, res, exc)
                self._notify()
        except (Cancelled, KeyboardInterrupt):
            self.cancelled = True
            self.executor.cancel()
            with self._lock:
                for c in self.cells.values():
                    if c.state not in TERMINAL:
                        c.state = CANCELLED
                        c.ended = time.monotonic()
            raise
        finally:
            self.seconds = time.monotonic() - self.t0
            try:
                self.executor.close()
            finally:
                self._notify(force=True)
        if progress is not None:
            progress.update(1, 1, "done")
        return self.report()

    def _start_ready(self):
        changed = True
        while changed:
            changed = False
            for (m, c), cell in self.cells.items():
                if cell.state != WAITING:
                    continue
                deps = [d for d in AFTER.get(c, ()) if d in self.columns]
                bad = [d for d in deps if self.cells[(m, d)].state in (FAILED, BLOCKED, CANCELLED)]
                if bad:
                    with self._lock:
                        cell.state = BLOCKED
                        cell.errors.append(f"not run: {m} / {bad[0]} did not complete")
                    changed = True
                    continue
                if all(self.cells[(m, d)].state == DONE for d in deps):
                    with self._lock:
                        cell.state = RUNNING
                        cell.started = time.monotonic()
                        cell.gen = phases(c, self.contexts[m])
                    self._advance(cell)
                    changed = True

    def _advance(self, cell: Cell):
        """Submit the next phase(s) of a cell until one has tasks left to run (or the stage ends)."""
        while True:
            try:
                tasks = next(cell.gen)
            except StopIteration:
                with self._lock:
                    cell.state, cell.ended = DONE, time.monotonic()
                return
            except (Cancelled, KeyboardInterrupt):
                raise
            except Exception as exc:     # planning the next phase failed (an unreadable part, a bad dataset)
                with self._lock:
                    cell.state, cell.ended = FAILED, time.monotonic()
                    cell.errors.append(f"{cell.material} / {cell.stage}: {error_text(exc)}")
                return
            submitted = 0
            with self._lock:
                for t in tasks:
                    cell.total += 1
                    if t.done:
                        cell.before += 1
                    else:
                        cell.pending.add(t.id)
                        submitted += 1
            for t in tasks:
                if t.id in cell.pending:
                    self.executor.submit(t)
            if submitted:
                return

    def _finished(self, spec, res, exc):
        cell = self.cells[(spec.material, spec.stage)]
        with self._lock:
            cell.pending.discard(spec.id)
            if exc is not None:
                cell.failed += 1
                cell.errors.append(f"{spec.id}: {error_text(exc)}")
            else:
                cell.finished += 1
                cell.seconds += float(res.get("seconds", 0.0))
                if res.get("status") == "ran":
                    cell.ran += 1
                    self.costs.append({"stage": spec.stage, "fn": spec.fn, "task": spec.id,
                                       "seconds": res["seconds"], "peak_rss_growth_mb": res.get("peak_rss_growth_mb"),
                                       "bytes_read": res.get("bytes_read"), "bytes_written": res.get("bytes_written"),
                                       "pid": res.get("pid"), "host": res.get("host")})
            phase_over = not cell.pending
            if phase_over and cell.failed:
                cell.state, cell.ended = FAILED, time.monotonic()
        if phase_over and cell.state == RUNNING:
            self._advance(cell)

    # ------------------------------------------------------------------ result
    def report(self) -> dict:
        snap = self.snapshot()
        mats = {}
        for s in self.plan.sources:
            st = snap["materials"][s.name]
            ctx = self.contexts.get(s.name)
            mats[s.name] = {"source": s.describe(), "dataset": ctx.dataset if ctx else None,
                            "ok": all(v["state"] == DONE for v in st.values()),
                            "error": next((v["error"] for v in st.values() if v["error"] and v["state"] == FAILED), None),
                            "stages": st}
        totals = {"tasks": 0, "ran": 0, "done_before": 0, "failed": 0}
        for m in mats.values():
            for v in m["stages"].values():
                totals["tasks"] += v["tasks"]
                totals["ran"] += v["ran"]
                totals["done_before"] += v["done_before"]
                totals["failed"] += v["failed"]
        ex = self.executor
        return {"plan": self.plan.path, "workdir": self.plan.workdir,
                "scheduler": self.scheduler or ("dask client" if self.client is not None else "in-process"),
                "workers": getattr(ex, "workers", 1),
                "threads_per_task": self.threads or (os.cpu_count() or 1), "seconds": round(self.seconds or 0.0, 3),
                "ok": all(m["ok"] for m in mats.values()), "cancelled": self.cancelled, "columns": self.columns,
                "materials": mats, "tasks": totals}


def run_plan(plan: Plan, scheduler: str | None = None, *, progress=None, on_update=None, client=None) -> dict:
    """Run a plan (see :class:`BatchRun`); returns the report (``ok``, ``materials`` × ``stages``, ``tasks``)."""
    return BatchRun(plan, scheduler, client=client, on_update=on_update).run(progress)


def task_runs(workdir) -> dict:
    """From the journal: how many tasks ran to the end more than once (``twice``: their ids), and
    the totals of starts and completions (the check of "no finished task runs twice")."""
    counts = journal_counts(workdir)
    twice = sorted(t for t, c in counts.items() if c["done"] > 1)
    return {"tasks": len(counts), "starts": sum(c["start"] for c in counts.values()),
            "completions": sum(c["done"] for c in counts.values()),
            "interrupted": sorted(t for t, c in counts.items() if c["start"] > c["done"] + c["error"]),
            "finished_twice": twice}
