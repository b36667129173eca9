"""Where tasks run: in process, on a local dask cluster, or on an existing dask scheduler.

``scheduler`` strings (the ``--scheduler`` flag of ``btfstudio batch``, ``fit``, ``rectify``,
``segment``):

* ``None`` / ``"in-process"``: every task in this process, one after the other, with all cores
  (as the commands run without the flag);
* ``"local:N"``: a :class:`distributed.LocalCluster` of N worker processes with one task slot each;
  each task gets ``cores // N`` numba and BLAS threads, so workers × threads = cores;
* ``"tcp://HOST:PORT"`` (or any address a :class:`distributed.Client` accepts, or a scheduler file
  path ending in ``.json``): an existing cluster (``dask scheduler`` + ``dask worker``, SSH,
  dask-jobqueue on Slurm/PBS/SGE...). Workers must import this version of ``btfstudio`` and see the
  work folder and the datasets at the same paths (a shared file system).

:class:`WorkerSetup` is the worker plugin that fixes the threads of each worker process (threadpoolctl
for BLAS/OpenMP, ``numba.set_num_threads``) and imports the task module once.
"""
from __future__ import annotations

import logging
import os
import re
import time
from collections import deque

from ..core.errors import Cancelled, InputError
from .tasks import TaskSpec, execute

try:
    from distributed.diagnostics.plugin import WorkerPlugin
except ModuleNotFoundError:   # dask is only needed with --scheduler
    WorkerPlugin = object

_LOCAL_RE = re.compile(r"^local:(\d+)$")


def parse_scheduler(s: str | None) -> tuple[str, int | None]:
    """('in-process', None), ('local', N) or ('address', None) for a ``--scheduler`` value."""
    if s in (None, "", "in-process", "none"):
        return "in-process", None
    m = _LOCAL_RE.match(str(s))
    if m:
        n = int(m.group(1))
        if n < 1:
            raise InputError("--scheduler", "local:N with N ≥ 1 workers", repr(s))
        return "local", n
    if "://" in str(s) or str(s).endswith(".json"):
        return "address", None
    raise InputError("--scheduler", "local:N, tcp://HOST:PORT or a scheduler file (.json)", repr(s))


class WorkerSetup(WorkerPlugin):
    """Worker plugin: BLAS/OpenMP and numba threads of the worker process, set once at start-up.

    ``threads`` 0 means one thread (a cluster worker does not know how many siblings share its
    machine; start W workers of one thread each per node and set ``threads = cores / W`` in the plan).
    Each task also sets them for the thread it runs in (numba's setting is per thread).
    """

    name = "btfstudio-threads"

    def __init__(self, threads: int = 1):
        self.threads = max(1, int(threads or 1))

    def setup(self, worker):
        from threadpoolctl import threadpool_limits
        import numba
        self._limits = threadpool_limits(limits=self.threads)   # kept: the limit lasts as long as the worker
        numba.set_num_threads(max(1, min(self.threads, numba.config.NUMBA_NUM_THREADS)))
        os.environ["BTFSTUDIO_TASK_THREADS"] = str(self.threads)
        from . import tasks  # noqa: F401  (import the task module and its dependencies once)


# --------------------------------------------------------------------------- executors
class InProcessExecutor:
    """Runs submitted tasks one at a time in this process (FIFO)."""

    kind = "in-process"
    workers = 1

    def __init__(self):
        self.queue: deque = deque()

    def submit(self, spec: TaskSpec) -> None:
        self.queue.append(spec)

    @property
    def pending(self) -> int:
        return len(self.queue)

    def wait(self, timeout: float = 0.2) -> list:
        if not self.queue:
            return []
        spec = self.queue.popleft()
        try:
            return [(spec, execute(spec), None)]
        except (Cancelled, KeyboardInterrupt):
            raise
        except Exception as exc:
            return [(spec, None, exc)]

    def cancel(self) -> None:
        self.queue.clear()

    def worker_pids(self) -> dict:
        return {"in-process": os.getpid()}

    def close(self) -> None:
        self.queue.clear()


class DaskExecutor:
    """Submits tasks as dask futures (key = task id) and collects them as they finish."""

    def __init__(self, scheduler: str, *, threads: int = 0, memory_limit: str = "auto", client=None):
        from distributed import Client, LocalCluster
        kind, n = parse_scheduler(scheduler) if client is None else ("client", None)
        self.scheduler = scheduler
        self.cluster = None
        if client is not None:
            self.client, self.own_client = client, False
            self.kind = "client"
        elif kind == "local":
            self.cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                                        memory_limit=memory_limit, silence_logs=logging.ERROR)
            self.client, self.own_client = Client(self.cluster), True
            self.kind = "local"
        elif kind == "address":
            if str(scheduler).endswith(".json"):
                self.client = Client(scheduler_file=str(scheduler))
            else:
                self.client = Client(str(scheduler))
            self.own_client = True
            self.kind = "address"
        else:
            raise InputError("--scheduler", "local:N or a scheduler address for the dask executor", repr(scheduler))
        info = self.client.scheduler_info()
        self.workers = max(1, len(info.get("workers", {})))
        if threads:
            self.threads = int(threads)
        elif self.kind == "local":
            from .stages import default_threads
            self.threads = default_threads(n)
        else:
            self.threads = 1
        self.client.register_plugin(WorkerSetup(self.threads), name=WorkerSetup.name)
        self.futures: dict = {}
        self.token = os.urandom(4).hex()     # dask keys unique to this run (two runs may share a client)

    def submit(self, spec: TaskSpec) -> None:
        fut = self.client.submit(execute, spec, key=f"{spec.id}@{self.token}", pure=False)
        self.futures[spec.id] = (spec, fut)

    @property
    def pending(self) -> int:
        return len(self.futures)

    def wait(self, timeout: float = 0.2) -> list:
        from distributed import wait
        if not self.futures:
            time.sleep(min(timeout, 0.05))
            return []
        futs = [f for _, f in self.futures.values()]
        try:
            wait(futs, timeout=timeout, return_when="FIRST_COMPLETED")
        except TimeoutError:
            return []
        out = []
        for key, (spec, fut) in list(self.futures.items()):
            if fut.status == "finished":
                out.append((spec, fut.result(), None))
            elif fut.status in ("error", "cancelled"):
                try:
                    exc = fut.exception(timeout=5)
                except Exception as e:   # cancelled futures raise on exception()
                    exc = e
                out.append((spec, None, exc if exc is not None else RuntimeError(f"task {key} {fut.status}")))
            else:
                continue
            del self.futures[key]
            fut.release()
        return out

    def cancel(self) -> None:
        if self.futures:
            self.client.cancel([f for _, f in self.futures.values()], force=True)
        self.futures.clear()

    def worker_pids(self) -> dict:
        """{worker address: process id} (for the fault tests)."""
        return self.client.run(os.getpid)

    def processing(self) -> dict:
        """{worker address: [task keys it is running]}."""
        return {w: list(ks) for w, ks in self.client.processing().items()}

    def close(self) -> None:
        self.cancel()
        if self.own_client:
            try:
                self.client.close(timeout=10)
            except Exception:
                pass
        if self.cluster is not None:
            try:
                self.cluster.close(timeout=10)
            except Exception:
                pass


def make_executor(scheduler: str | None, *, threads: int = 0, memory_limit: str = "auto", client=None):
    """The executor for a ``--scheduler`` value (or an existing dask ``client``)."""
    if client is not None:
        return DaskExecutor("client", threads=threads, memory_limit=memory_limit, client=client)
    kind, _ = parse_scheduler(scheduler)
    if kind == "in-process":
        return InProcessExecutor()
    return DaskExecutor(scheduler, threads=threads, memory_limit=memory_limit)
