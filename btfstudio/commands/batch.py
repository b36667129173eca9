"""``btfstudio batch PLAN.toml [--scheduler local:N|tcp://HOST:PORT] [--json]``: many materials, many stages.

Runs a batch plan (:mod:`btfstudio.batch.plan`) in process, on a local dask cluster of N workers, or on
an existing dask scheduler, with one progress bar per stage on stderr; a rerun resumes (finished tasks
are never run again). The report (per material and stage: state, tasks, ran, done before, failed,
error) is printed as a table, or as one JSON object with ``--json``. Exit status 1 when a material
failed (the others complete), 130 when interrupted (rerun the same command to resume).

Also here: :class:`StageBars` (the per-stage bars) and :func:`run_single_stage`, which ``fit``,
``rectify`` and ``segment`` use for ``--scheduler``.
"""
from __future__ import annotations

import json
import shutil
import sys
import time
from pathlib import Path


def add_scheduler_flag(p) -> None:
    p.add_argument("--scheduler", default=None, metavar="local:N|tcp://HOST:PORT",
                   help="run as batch tasks on a dask cluster: local:N worker processes (cores/N threads each) "
                        "or an existing scheduler's address (default: in this process)")


def register(sub):
    from . import _options as O
    p = sub.add_parser("batch", help="run a batch plan (materials × stages) in process or on a dask cluster",
                       description="Run the stages of a plan (TOML: [[sources]] and [stages.*]) for every "
                                   "material. Resumable: a rerun skips every finished task. See docs/batch.md.")
    p.add_argument("plan", help="the plan (TOML)")
    add_scheduler_flag(p)
    p.add_argument("--workdir", default=None, help="override the plan's work folder")
    O.add_quiet(p)
    O.add_json(p)
    p.set_defaults(func=run)


class StageBars:
    """One progress bar per stage on a terminal (redrawn in place), or a line per change elsewhere."""

    def __init__(self, stream=None, min_interval: float = 0.25, enabled: bool = True):
        self.stream = stream or sys.stderr
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.min_interval = min_interval if self.tty else 5.0
        self.enabled = enabled
        self._last = 0.0
        self._lines = 0
        self._prev = None

    @staticmethod
    def lines(snap: dict, width: int = 24, bar: bool = True) -> list[str]:
        """One line per stage: its bar, tasks done / known, materials by state, failed tasks."""
        out = []
        for c in snap["columns"]:
            a = snap["stages"][c]
            frac = a["done"] / a["total"] if a["total"] else 0.0
            fill = int(round(width * frac))
            states = ", ".join(f"{n} {s}" for s, n in sorted(a["states"].items()))
            fail = f", {a['failed']} task(s) failed" if a["failed"] else ""
            b = f"[{'#' * fill}{'.' * (width - fill)}] " if bar else ""
            out.append(f"{c:<8} {b}{a['done']:>5}/{a['total']:<5} ({states}{fail})")
        return out

    def __call__(self, snap: dict) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        final = snap.get("finished")
        if not final and now - self._last < self.min_interval:
            return
        lines = self.lines(snap, bar=self.tty)
        if not self.tty:
            if lines != self._prev or final:
                self.stream.write(f"[{snap['elapsed']:7.1f} s] " + " | ".join(" ".join(line.split())
                                                                           for line in lines) + "\n")
        else:
            if self._lines:
                self.stream.write(f"\x1b[{self._lines}F")
            for line in lines:
                self.stream.write("\x1b[2K" + line + "\n")
            self._lines = len(lines)
        self._prev = lines
        self._last = now
        self.stream.flush()


def _table(report: dict) -> str:
    cols = report["columns"]
    rows = [["material"] + cols]
    for name, m in report["materials"].items():
        row = [name]
        for c in cols:
            s = m["stages"][c]
            row.append(f"{s['state']} {s['done']}/{s['tasks']}" + (f" ({s['ran']} ran)" if s["ran"] else ""))
        rows.append(row)
    widths = [max(len(r[i]) for r in rows) for i in range(len(cols) + 1)]
    text = "\n".join("  ".join(v.ljust(w) for v, w in zip(r, widths)) for r in rows)
    errs = [f"  {name}: {m['error']}" for name, m in report["materials"].items() if m["error"]]
    return text + ("\nerrors:\n" + "\n".join(errs) if errs else "")


def run_with_bars(plan, scheduler, *, quiet: bool = False) -> dict:
    from ..batch import BatchRun
    bars = StageBars(enabled=not quiet)
    run_ = BatchRun(plan, scheduler, on_update=bars)
    try:
        return run_.run()
    except KeyboardInterrupt:
        print(f"\nbatch interrupted: finished tasks are kept in {plan.workdir}; run the same command again "
              "to resume", file=sys.stderr)
        raise


def run(args):
    from ..batch import load_plan
    plan = load_plan(args.plan)
    if args.workdir:
        plan.workdir = str(Path(args.workdir).resolve())
    report = run_with_bars(plan, args.scheduler, quiet=args.quiet or args.json)
    from ..batch import task_runs
    report["journal"] = task_runs(plan.workdir)
    from ..core import atomic
    atomic.write_json(Path(plan.workdir) / "report.json", report)
    if not args.json:
        print(_table(report))
        t = report["tasks"]
        print(f"{t['tasks']} tasks: {t['ran']} ran, {t['done_before']} done before, {t['failed']} failed; "
              f"{report['seconds']:.1f} s on {report['scheduler']} ({report['workers']} worker(s), "
              f"{report['threads_per_task']} thread(s) per task); report in {plan.workdir}/report.json",
              file=sys.stderr)
    return report, (0 if report["ok"] else 1)


def run_single_stage(source: dict, stage: str, options: dict, scheduler: str, workdir, *, result: str,
                     quiet: bool = False, source_options: dict | None = None, keep: bool = False):
    """Run one stage for one source as a batch (``--scheduler`` of fit, rectify, segment).

    Returns ``(report, part)``: the batch report and the content of the stage's part named ``result``
    (e.g. 'save'). The work folder is a checkpoint: kept when the run fails or is interrupted (the same
    command resumes), removed after success unless ``keep``. A failed stage raises
    :class:`~btfstudio.batch.runner.BatchFailed` with its tasks' first error.
    """
    from ..batch import plan_from_dict
    from ..batch.runner import BatchFailed
    from ..batch.stages import MaterialContext
    from ..batch.tasks import read_part
    stages = {} if stage == "source" else {stage: options}
    stages.update(source_options or {})
    plan = plan_from_dict({"workdir": str(workdir), "sources": [source], "stages": stages}, base=".")
    report = run_with_bars(plan, scheduler, quiet=quiet)
    m = next(iter(report["materials"].values()))
    if not m["ok"]:
        raise BatchFailed(f"{workdir} (kept to resume)", m["error"] or "the stage did not complete")
    ctx = MaterialContext(plan, plan.sources[0], 0)
    ext = "npz" if (stage, result) in (("source", "plan"),) else "json"
    part = read_part(ctx.part(stage, result, ext))
    if not keep:
        shutil.rmtree(workdir, ignore_errors=True)
    return report, part
