"""How each stage of a material splits into tasks, phase by phase.

A stage is a generator of **phases**: each ``yield`` gives a list of :class:`~.tasks.TaskSpec` that
may run at once (on any workers); the driver resumes the generator when they have all finished, and
the generator reads what it needs from their parts (small files: counts, versions, paths). Every
task's part has a fixed name, so a rerun finds the finished ones and skips them.

=========== ===================================================== =================================
stage       tasks                                                 part
=========== ===================================================== =================================
simulate    setup; one per view (its lights rendered, one pwrite); setup.json, view-NNN.json,
            mark                                                   mark.json
rectify     plan (frame list, orientation reference); one per     plan.npz, frames-NNNNN.json,
            range of ``frames_per_task`` frames; finish            finish.json
check       open the dataset, check it is whole                    check.json
import      import the source (one task: importers stream)         import.json
segment     scale; one per block of ``views_per_block`` views;     scale.json, block-NNN.npz,
            cluster (dimensionality, K-means, store)               cluster.json
lm/plm/plmc one per view (reflectance field); save                 view-NNN.npz, save.json
mrf         prepare (segmentation, range map, tiles); one per      prepare.npz, subspace-NN.npz,
            subspace; save                                         save.json
render      one per model × frame                                  <model>-NNN.npy (+ PNG)
=========== ===================================================== =================================
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from ..core.errors import DatasetError
from .plan import FIT_KINDS, Plan, Source
from .tasks import TaskSpec, read_part

#: Stages that must have finished before a stage starts (when the plan has them).
AFTER = {"segment": ("source",), "lm": ("source",), "plm": ("source",), "plmc": ("source",),
         "mrf": ("source", "segment"), "render": ("source", "lm", "plm", "plmc", "mrf")}


@dataclass
class MaterialContext:
    """Where one material's work goes."""

    plan: Plan
    source: Source
    threads: int

    @property
    def root(self) -> Path:
        return Path(self.plan.workdir) / self.source.name

    @property
    def dataset(self) -> str:
        if self.source.kind == "dataset":
            return self.source.path
        return self.source.out or str(self.root / f"{self.source.name}.btfd")

    def stage_key(self, stage: str) -> str:
        """A digest of everything a stage's result depends on: its options and, recursively, the
        stages it comes after (the source's description and options for 'source'). Parts live in
        ``parts/<stage>-<key>/``, so changing an option (here or upstream) makes new parts instead of
        reusing stale ones."""
        import hashlib
        import json
        if stage == "source":
            s = self.source
            blob = {"source": [s.kind, s.path, s.preset, s.size, s.views, s.lights, s.seed, s.format, s.out],
                    "options": self.plan.source_options.get(s.source_stage, {})}
        else:
            blob = {"options": self.plan.stages[stage],
                    "after": [self.stage_key(d) for d in AFTER.get(stage, ()) if d in self.plan.columns()]}
        return hashlib.sha1(json.dumps(blob, sort_keys=True, default=str).encode()).hexdigest()[:8]

    def stage_dir(self, stage: str) -> str:
        return f"{stage}-{self.stage_key(stage)}"

    def part(self, stage: str, key: str, ext: str) -> str:
        return str(self.root / "parts" / self.stage_dir(stage) / f"{key}.{ext}")

    def task(self, stage: str, key: str, fn: str, ext: str, **args) -> TaskSpec:
        return TaskSpec(id=f"{self.source.name}/{self.stage_dir(stage)}/{key}", material=self.source.name,
                        stage=stage, key=key, fn=fn, args=args, part=self.part(stage, key, ext),
                        workdir=self.plan.workdir, threads=self.threads)

    def dataset_shape(self) -> tuple[int, int]:
        import json
        f = Path(self.dataset) / "btf.json"
        try:
            meta = json.loads(f.read_text())
            return len(meta["views"]), len(meta["lights"])
        except (OSError, ValueError, KeyError) as exc:
            raise DatasetError(f, "the dataset's metadata", f"unreadable ({exc})") from exc


def phases(stage: str, ctx: MaterialContext):
    """The phase generator of ``stage`` ('source' or a plan stage) for one material."""
    if stage == "source":
        return _SOURCE[ctx.source.kind](ctx)
    if stage in FIT_KINDS:
        return _fit(ctx, stage)
    return {"segment": _segment, "mrf": _mrf, "render": _render}[stage](ctx)


# --------------------------------------------------------------------------- sources
def _simulate(ctx: MaterialContext):
    s = ctx.source
    common = dict(dataset=ctx.dataset, preset=s.preset, size=s.size, views=s.views, lights=s.lights, seed=s.seed,
                  options=ctx.plan.source_options.get("simulate", {}))
    setup = ctx.task("source", "setup", "simulate_setup", "json", **common)
    yield [setup]
    V = read_part(setup.part)["views"]
    yield [ctx.task("source", f"view-{v:03d}", "simulate_view", "json", view=v, **common) for v in range(V)]
    yield [ctx.task("source", "mark", "mark_dataset", "json", dataset=ctx.dataset)]


def _rectify(ctx: MaterialContext):
    opts = dict(ctx.plan.source_options.get("rectify", {}))
    opts.setdefault("material", ctx.source.name)
    common = dict(session=ctx.source.path, dataset=ctx.dataset, options=opts)
    plan = ctx.task("source", "plan", "rectify_plan", "npz", **common)
    yield [plan]
    n = len(read_part(plan.part)["meta"]["todo"])
    step = int(ctx.plan.options.frames_per_task)
    frames = [ctx.task("source", f"frames-{a:05d}", "rectify_frames", "json", plan_part=plan.part, start=a,
                       stop=min(n, a + step), **common) for a in range(0, n, step)]
    yield frames
    yield [ctx.task("source", "finish", "rectify_finish", "json", plan_part=plan.part,
                    frame_parts=[t.part for t in frames], **common)]


def _check(ctx: MaterialContext):
    yield [ctx.task("source", "check", "check_dataset", "json", dataset=ctx.dataset)]


def _import(ctx: MaterialContext):
    yield [ctx.task("source", "import", "import_source", "json", src=ctx.source.path, dataset=ctx.dataset,
                    format=ctx.source.format, options=ctx.plan.source_options.get("import", {}))]


_SOURCE = {"virtual": _simulate, "session": _rectify, "dataset": _check, "import": _import}


# --------------------------------------------------------------------------- analysis and models
def _segment(ctx: MaterialContext):
    opts = ctx.plan.stages["segment"]
    if opts["scale"] == "auto":
        t = ctx.task("segment", "scale", "segment_scale", "json", dataset=ctx.dataset)
        yield [t]
        scale = read_part(t.part)["scale"]
    else:
        scale = float(opts["scale"])
    V, _ = ctx.dataset_shape()
    b = int(ctx.plan.options.views_per_block)
    blocks = [ctx.task("segment", f"block-{a:03d}", "segment_block", "npz", dataset=ctx.dataset,
                       views=list(range(a, min(V, a + b))), options=opts, scale=scale) for a in range(0, V, b)]
    yield blocks
    yield [ctx.task("segment", "cluster", "segment_cluster", "json", dataset=ctx.dataset, options=opts, scale=scale,
                    block_parts=[t.part for t in blocks])]


def _fit(ctx: MaterialContext, kind: str):
    settings = ctx.plan.stages[kind]
    V, _ = ctx.dataset_shape()
    views = list(range(V))
    tasks = [ctx.task(kind, f"view-{v:03d}", "fit_view_task", "npz", dataset=ctx.dataset, kind=kind,
                      settings=settings, view=v) for v in views]
    yield tasks
    yield [ctx.task(kind, "save", "fit_save", "json", dataset=ctx.dataset, kind=kind, settings=settings, views=views,
                    view_parts=[t.part for t in tasks])]


def _mrf(ctx: MaterialContext):
    opts = ctx.plan.stages["mrf"]
    prep = ctx.task("mrf", "prepare", "mrf_prepare", "npz", dataset=ctx.dataset, options=opts)
    yield [prep]
    D = len(read_part(prep.part)["meta"]["kinds"])
    subs = [ctx.task("mrf", f"subspace-{k:02d}", "mrf_subspace", "npz", dataset=ctx.dataset, options=opts,
                     prep_part=prep.part, subspace=k) for k in range(D)]
    yield subs
    yield [ctx.task("mrf", "save", "mrf_save", "json", dataset=ctx.dataset, options=opts, prep_part=prep.part,
                    subspace_parts=[t.part for t in subs])]


def _render(ctx: MaterialContext):
    opts = ctx.plan.stages["render"]
    tasks = []
    for m in opts["models"]:
        model_dir = read_part(ctx.part(m, "save", "json"))["path"]
        for i, frame in enumerate(opts["frames"]):
            tasks.append(ctx.task("render", f"{m}-{i:03d}", "render_frame", "npy", model_dir=model_dir, frame=frame,
                                  size=opts["size"], seed=opts["seed"], tiles=opts["tiles"],
                                  exposure=opts["exposure"],
                                  png=str(ctx.root / "renders" / m / f"frame-{i:03d}.png")))
    yield tasks


def default_threads(workers: int) -> int:
    """Threads per task so that workers × threads = cores."""
    return max(1, (os.cpu_count() or 1) // max(1, int(workers)))
