"""The headless demo pipeline: every built stage, on the embedded default, into one HTML report.

Stages are modules ``stage_NN_name.py`` in this package, run in name order. Each defines ``TITLE``,
optionally ``REQUIRES`` (keys of ``ctx.state`` it needs from earlier stages) and ``run(ctx, section)``.
A failing stage is reported in its section and the demo goes on with the stages that do not need it.
"""
from __future__ import annotations

import importlib
import pkgutil
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

from ..core.progress import Progress
from .report import Report


@dataclass
class DemoContext:
    out: Path
    work: Path
    seed: int = 0
    size: int = 64
    quick: bool = False
    state: dict = field(default_factory=dict)
    progress: Progress | None = None
    log: list = field(default_factory=list)

    def say(self, msg: str) -> None:
        self.log.append(msg)
        if self.progress is not None and self.progress.callback is not None:
            self.progress.callback(self.progress.fraction, msg, None)


def stages():
    pkg = importlib.import_module(__name__)
    mods = []
    for info in sorted(pkgutil.iter_modules(pkg.__path__), key=lambda m: m.name):
        if info.name.startswith("stage_"):
            mods.append(importlib.import_module(f"{__name__}.{info.name}"))
    return mods


def run_demo(out, *, seed: int = 0, size: int = 64, quick: bool = False, only=None,
             progress: Progress | None = None) -> dict:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    work = out / "work"
    work.mkdir(exist_ok=True)
    report = Report(out)
    from .. import __version__
    report.meta = {"btfstudio": __version__, "seed": seed, "size": size, "quick": quick,
                   "started": time.strftime("%Y-%m-%d %H:%M:%S")}
    ctx = DemoContext(out=out, work=work, seed=seed, size=size, quick=quick, progress=progress)
    mods = [m for m in stages() if not only or any(o in m.__name__ for o in only)]
    failed = []
    for i, mod in enumerate(mods):
        sec = report.section(getattr(mod, "TITLE", mod.__name__))
        if progress is not None:
            progress.update(i, len(mods), sec.title)
        missing = [k for k in getattr(mod, "REQUIRES", ()) if k not in ctx.state]
        t0 = time.perf_counter()
        if missing:
            sec.status = "skipped"
            sec.text(f"Skipped: needs {', '.join(missing)} from an earlier stage.")
        else:
            try:
                mod.run(ctx, sec)
            except Exception:  # a stage failure is reported, the others go on
                sec.error(traceback.format_exc())
                failed.append(sec.title)
        sec.seconds = time.perf_counter() - t0
        report.write()
    if progress is not None:
        progress.update(len(mods), len(mods), "done")
    path = report.write()
    return {"report": str(path), "sections": [s.title for s in report.sections], "failed": failed,
            "summary": report.summary()}
