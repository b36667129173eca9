"""Fault injection for the batch's fault tests and its bench: SIGKILL a local worker in mid-task.

:class:`WorkerKiller` watches a running :class:`~.runner.BatchRun` on a local cluster; after a delay
it waits until a worker process has journalled the ``start`` of a task without its ``done`` (so the
kill lands inside a task, not between two), and sends that process SIGKILL. Dask's nanny starts a new
worker and the scheduler reruns the lost tasks elsewhere; the products must come out identical.
Only processes of this machine that the run's own cluster started are ever signalled.
"""
from __future__ import annotations

import json
import os
import signal
import socket
import threading
import time
from pathlib import Path


def running_task(workdir, pid: int) -> str | None:
    """The task a process has started and not (yet) finished, from its journal file, or None."""
    f = Path(workdir) / "journal" / f"{socket.gethostname()}-{pid}.jsonl"
    if not f.exists():
        return None
    last = None
    for line in f.read_text(errors="replace").splitlines():
        try:
            e = json.loads(line)
        except ValueError:
            continue
        if e["event"] == "start":
            last = e["task"]
        elif e["event"] in ("done", "error") and e["task"] == last:
            last = None
    return last


class WorkerKiller(threading.Thread):
    """Kill one worker of ``batch_run`` (a BatchRun on a ``local:N`` cluster) in mid-task after ``delay_s``.

    After the run, ``killed`` is ``{"pid", "task", "at_s"}`` (None when no kill happened: the run ended
    first or has no local workers).
    """

    def __init__(self, batch_run, delay_s: float, *, timeout_s: float = 600.0):
        super().__init__(daemon=True, name="batch-worker-killer")
        self.batch_run = batch_run
        self.delay_s = float(delay_s)
        self.timeout_s = timeout_s
        self.killed = None
        self._halt = threading.Event()

    def stop(self):
        self._halt.set()

    def run(self):
        t0 = time.monotonic()
        if self._halt.wait(self.delay_s):
            return
        while not self._halt.is_set() and time.monotonic() - t0 < self.timeout_s:
            ex = self.batch_run.executor
            if ex is None or getattr(ex, "cluster", None) is None and getattr(ex, "kind", "") != "client":
                if self._halt.wait(0.05):
                    return
                continue
            try:
                pids = list(ex.worker_pids().values())
            except Exception:
                pids = []
            for pid in pids:
                if pid == os.getpid():
                    continue
                task = running_task(self.batch_run.plan.workdir, pid)
                if task is not None:
                    os.kill(int(pid), signal.SIGKILL)
                    self.killed = {"pid": int(pid), "task": task, "at_s": round(time.monotonic() - t0, 3)}
                    return
            if self._halt.wait(0.01):
                return
