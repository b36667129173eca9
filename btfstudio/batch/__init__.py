"""Batch processing: many materials through many stages, in process or on a dask.distributed cluster.

* :mod:`.plan`: the plan (TOML): sources (virtual materials, capture sessions, datasets, importable
  folders) and stages with their options; :class:`~.plan.BatchOptions`.
* :mod:`.tasks`: idempotent tasks, one atomically written part each; the task journal.
* :mod:`.stages`: how each stage splits into phases of tasks.
* :mod:`.cluster`: executors (in process, ``local:N``, ``tcp://HOST:PORT``) and the worker plugin.
* :mod:`.runner`: the driver (:func:`run_plan`, :class:`BatchRun`) and its report.
* :mod:`.digest`: content digests of products, to compare two runs byte for byte.

This package sits between ``core`` (plain functions it calls) and the command line / workstation
(which call it); it imports neither Qt nor the command line. See ``docs/batch.md``.
"""
from .plan import BatchOptions, Plan, Source, load_plan, plan_from_dict
from .runner import BatchRun, run_plan, task_runs

__all__ = ["BatchOptions", "Plan", "Source", "load_plan", "plan_from_dict", "BatchRun", "run_plan", "task_runs"]
