"""Demo stage: a batch plan of virtual materials, in process and on two local dask workers.

The plan simulates each material (one task per view), segments it (features by block of views, then
clustering), fits LM by view, fits the MRF model by subspace (full demo) and renders frames of the
models; it runs once in this process and once on ``local:2`` (one thread per worker), the products of
the two runs are compared file by file, and a rerun of the second shows that no finished task runs
again. Reproduce with ``btfstudio batch PLAN.toml [--scheduler local:2]``.
"""
from __future__ import annotations

TITLE = "Batch: materials × stages on dask workers (identity, resume)"


def run(ctx, section):
    import numpy as np
    from ..batch import plan_from_dict, run_plan, task_runs
    from ..batch.digest import compare, products_digest

    if ctx.quick:
        mats, size, dirs = ["leather", "wood"], 32, "rings:0/1,45/4"
        stages = {"segment": {"clusters": 3}, "lm": {"max_iter": 8, "init_sample": 256},
                  "render": {"models": ["lm"], "frames": [[0, 0, 45, 90], [45, 90, 45, 270]]}}
    else:
        mats, size, dirs = ["leather", "fabric", "wood"], max(32, min(ctx.size, 64)), "sparse"
        stages = {"segment": {}, "lm": {}, "mrf": {"range_tile": size // 2},
                  "render": {"models": ["lm", "mrf"], "frames": [[0, 0, 45, 90], [45, 90, 45, 270]]}}
    sources = [{"name": m, "virtual": m, "size": size, "directions": dirs, "seed": ctx.seed + i}
               for i, m in enumerate(mats)]

    def plan(name):
        return plan_from_dict({"workdir": str(ctx.work / "batch" / name), "sources": sources, "stages": stages})

    inproc = run_plan(plan("in-process"))
    workers = run_plan(plan("local2"), "local:2")
    again = run_plan(plan("local2"), "local:2")
    cmp = compare(products_digest(inproc), products_digest(workers))
    runs = task_runs(workers["workdir"])
    section.text(f"{len(mats)} virtual materials ({', '.join(mats)}) at {size}² with {dirs} views and lights "
                 f"went through {', '.join(workers['columns'])}: {workers['tasks']['tasks']} tasks, each writing "
                 f"one part atomically. In this process the plan took {inproc['seconds']:.1f} s, on two local "
                 f"workers {workers['seconds']:.1f} s (cluster start-up included). The two runs' {cmp['files']} "
                 f"product files are {'identical' if cmp['identical'] else 'NOT identical'}; the rerun ran "
                 f"{again['tasks']['ran']} tasks ({again['tasks']['done_before']} found done), and the journal "
                 f"shows {len(runs['finished_twice'])} tasks finished twice. Reproduce: btfstudio batch PLAN.toml "
                 f"--scheduler local:2 (docs/batch.md).")
    rows = []
    for m, d in workers["materials"].items():
        rows.append([m] + [f"{v['state']} {v['done']}/{v['tasks']}" for v in d["stages"].values()])
    section.table(rows, ["material"] + workers["columns"])
    import cv2
    tiles = []
    for m in mats:
        root = ctx.work / "batch" / "local2" / m / "renders"
        for png in sorted(root.rglob("*.png")):
            img = cv2.cvtColor(cv2.imread(str(png)), cv2.COLOR_BGR2RGB)
            tiles.append(cv2.resize(img, (96, 96), interpolation=cv2.INTER_NEAREST))
    if tiles:
        per = len(tiles) // len(mats)
        grid = np.concatenate([np.concatenate(tiles[i * per:(i + 1) * per], axis=1) for i in range(len(mats))], 0)
        section.image("renders", grid, "frames rendered by the batch's render tasks (rows: materials; columns: "
                      "model × frame)")
    section.figure("identical", bool(cmp["identical"]))
    section.figure("files_compared", cmp["files"])
    section.figure("tasks", workers["tasks"]["tasks"])
    section.figure("rerun_ran", again["tasks"]["ran"])
    section.figure("finished_twice", len(runs["finished_twice"]))
    section.figure("seconds_in_process", inproc["seconds"])
    section.figure("seconds_local2_with_startup", workers["seconds"])
    ctx.state["batch"] = {"workdir": workers["workdir"], "identical": bool(cmp["identical"])}
