"""``btfstudio bench batch``: a plan of virtual materials in process, on one worker, on two, with faults.

The plan: ``--materials`` (default leather, fabric, wood) at ``--size`` (64) with ``--directions``
(bonn81: 6561 images each), stages ``--stages`` (default segment, mrf, render of the MRF model; the
source stage simulates each material, one task per view). Parts of the bench (``--parts``, all by
default), each in a fresh work folder, all in this one run:

* ``identity``: the in-process run (the reference, all cores) and the run on ``local:2`` (one thread per
  worker): ``identical`` compares every product file (:mod:`btfstudio.batch.digest`);
* ``speedup``: the same plan on one worker with one thread (the baseline) and on two workers with one
  thread each, on clusters started and warmed up (imports, numba caches) before the clock starts:
  ``speedup_2_workers`` = baseline seconds / two-worker seconds. The machine's load average is given
  at the start and end: on a shared 2-core machine other work takes cores from the two workers (and
  with the kernel's autogroup scheduling every process of one session, both workers included, shares
  one session's slice), so the figure is a floor; rerun the bench on a quiet machine (``--parts
  speedup``). ``task_seconds_*`` sum the tasks' own times (their sum doubles when two workers share one
  core's worth of CPU), and ``schedule_bound_2_workers`` says what the plan's structure allows with free
  cores (from the one-worker run's task costs: :func:`schedule_bound`);
* ``kill``: two workers, one SIGKILLed in mid-task at a random moment (seeded by ``--seed``): the run
  completes and ``worker_kill_identical`` compares its products with the reference;
* ``client``: the ``btfstudio batch --scheduler local:2`` command SIGKILLed after a random share of its
  tasks, then run again: ``client_kill.finished_twice`` lists the tasks that finished twice (the
  journal counts them; none is the target) and its products are compared with the reference;
* ``costs``: per-task costs (seconds on one thread, peak memory growth, bytes read) of every task
  function, from the one-worker run, plus probes of the fits (lm, plm, plmc: ``--probe-views`` views
  of the first material on one thread), and the capacity table of ``docs/batch.md`` computed from them.

``--quick`` is a small variant for tests (2 materials, 5 × 5 images of 32², stages segment and lm).
"""
from __future__ import annotations

import json
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

STAGE = "batch"
HELP = "a plan of 3 virtual materials: in process vs 1 and 2 workers, a killed worker, a killed client"

PARTS = ("identity", "speedup", "kill", "client", "costs")


def add_arguments(p):
    p.add_argument("--materials", default="leather,fabric,wood", help="virtual material presets (comma-separated)")
    p.add_argument("--size", type=int, default=64, help="pixels per sample width (default 64)")
    p.add_argument("--directions", default="bonn81", help="view and light sampling (default bonn81)")
    p.add_argument("--stages", default="segment,mrf,render", help="plan stages (default segment,mrf,render)")
    p.add_argument("--parts", default=",".join(PARTS), help=f"parts of the bench (default {','.join(PARTS)})")
    p.add_argument("--probe-views", type=int, default=2, help="views fitted per fit kind for the cost probes")
    p.add_argument("--seed", type=int, default=0, help="seed of the kill moments")
    p.add_argument("--quick", action="store_true", help="a small plan (tests)")
    p.add_argument("--dir", default=None, help="scratch folder (default: a temp folder)")
    p.add_argument("--keep", action="store_true", help="keep the scratch folder")


def _load() -> float:
    try:
        return round(os.getloadavg()[0], 2)
    except OSError:
        return float("nan")


def plan_dict(materials, size, directions, stages) -> dict:
    sources = [{"name": m, "virtual": m, "size": size, "directions": directions, "seed": i}
               for i, m in enumerate(materials)]
    st = {}
    for s in stages:
        if s == "render":
            models = [m for m in stages if m in ("lm", "plm", "plmc", "mrf")]
            st["render"] = {"models": models or ["mrf"], "frames": [[0, 0, 45, 90], [60, 0, 45, 270]]}
        elif s == "mrf":
            st["mrf"] = {"range_tile": min(64, size // 2)}
        else:
            st[s] = {}
    if "render" in st and not any(m in st for m in st["render"]["models"]):
        st["mrf"] = {"range_tile": min(64, size // 2)}
    return {"sources": sources, "stages": st}


def warm_up() -> int:
    """Import every task's modules and load their numba kernels from the cache, on a tiny problem (run
    on each worker before the clock starts, and in process before the reference)."""
    import numpy as np
    from ..core.geometry import sampling
    from ..core.materials import make_material
    from ..core.materials.simulate import render_view
    from ..core.models.mrf.subspace import fit_subspace
    from ..core.models.reflectance.fitting import fit_view, settings_for
    from ..core.segment import kmeans, lab_cumulative_histograms
    s = sampling("rings:0/1,45/4")
    f = render_view(make_material("leather", 16, 0), s, s, 0)
    lab_cumulative_histograms(f, 16, return_mean_lab=True)
    kmeans(np.random.default_rng(0).random((16, 4)), 2)
    fit_subspace(f[0], "car2d", 2, orders=(1,), seed=0)
    fit_view(f, s.angles_deg, "lm", settings_for("lm", max_iter=2, init_sample=64))
    return os.getpid()


def _cluster(n):
    from distributed import Client, LocalCluster
    import logging
    cl = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                      silence_logs=logging.ERROR)
    c = Client(cl)
    c.run(warm_up)
    return cl, c


def _run(plan, client=None, killer_delay=None):
    from ..batch.digest import products_digest
    from ..batch.faults import WorkerKiller
    from ..batch.runner import BatchRun
    run = BatchRun(plan, client=client)
    killer = None
    if killer_delay is not None:
        killer = WorkerKiller(run, killer_delay)
        killer.start()
    t0 = time.perf_counter()
    report = run.run()
    seconds = time.perf_counter() - t0
    if killer is not None:
        killer.stop()
        killer.join()
    return {"seconds": seconds, "report": report, "digest": products_digest(report), "costs": run.costs,
            "killed": None if killer is None else killer.killed}


def _summary(r) -> dict:
    rep = r["report"]
    return {"seconds": round(r["seconds"], 2), "ok": rep["ok"], "tasks": rep["tasks"],
            "workers": rep["workers"], "threads_per_task": rep["threads_per_task"]}


def cost_table(costs) -> dict:
    """Per task function: count, mean/max seconds, peak memory growth, mean bytes read/written."""
    out = {}
    for c in costs:
        d = out.setdefault(c["fn"], {"count": 0, "seconds": [], "rss": [], "read": [], "written": [],
                                     "stage": c["stage"]})
        d["count"] += 1
        d["seconds"].append(c["seconds"])
        d["rss"].append(c.get("peak_rss_growth_mb") or 0.0)
        d["read"].append(c.get("bytes_read") or 0)
        d["written"].append(c.get("bytes_written") or 0)
    table = {}
    for fn, d in out.items():
        n = d["count"]
        table[fn] = {"stage": d["stage"], "count": n, "mean_s": round(sum(d["seconds"]) / n, 4),
                     "max_s": round(max(d["seconds"]), 4), "total_s": round(sum(d["seconds"]), 3),
                     "peak_rss_growth_mb_max": round(max(d["rss"]), 1),
                     "bytes_read_mean": int(sum(d["read"]) / n), "bytes_written_mean": int(sum(d["written"]) / n)}
    return table


def schedule_bound(costs, workers: int = 2) -> dict:
    """What the plan's structure allows on ``workers`` one-thread workers with free cores, from the task
    costs of the one-worker run: T1 (all task seconds), T∞ (the longest material's chain: its stages one
    after the other, each phase as long as its longest task), the ideal speedup T1 / max(T1/W, T∞) and
    the one greedy list scheduling guarantees, T1 / (T1/W + T∞) (Graham). Independent of the load."""
    t1 = sum(c["seconds"] for c in costs)
    chains: dict = {}
    for c in costs:
        m = c["task"].split("/", 1)[0]
        key = (c["stage"], c["fn"])
        chains.setdefault(m, {})
        chains[m][key] = max(chains[m].get(key, 0.0), c["seconds"])
    tinf = max((sum(v.values()) for v in chains.values()), default=0.0)
    w = max(1, int(workers))
    return {"t1_task_seconds": round(t1, 2), "t_inf_seconds": round(tinf, 2),
            "ideal_speedup": round(t1 / max(t1 / w, tinf), 3) if t1 else None,
            "list_scheduling_speedup_at_least": round(t1 / (t1 / w + tinf), 3) if t1 else None}


def _probe_fits(dataset, kinds, views) -> dict:
    """Seconds, memory and bytes of fit tasks on a few views (one thread), for the capacity table."""
    from ..batch.tasks import TaskSpec, execute
    from ..core.models.reflectance.fitting import settings_for
    work = Path(dataset).parent / "probe"
    out = {}
    for kind in kinds:
        res = []
        for v in range(views):
            spec = TaskSpec(id=f"probe/{kind}/view-{v:03d}", material="probe", stage=kind, key=f"view-{v}",
                            fn="fit_view_task", args={"dataset": dataset, "kind": kind, "settings": settings_for(kind),
                                                      "view": v},
                            part=str(work / kind / f"view-{v:03d}.npz"), workdir=str(work), threads=1)
            res.append(execute(spec))
        n = len(res)
        out[kind] = {"views_probed": n, "mean_s": round(sum(r["seconds"] for r in res) / n, 3),
                     "peak_rss_growth_mb_max": round(max(r["peak_rss_growth_mb"] for r in res), 1),
                     "bytes_read_mean": int(sum(r["bytes_read"] for r in res) / n)}
    return out


def capacity(per_material_s: float, size: int, images: int, materials: int, workers: int,
             efficiency: float = 1.0, ref_size: int = 64, ref_images: int = 6561) -> float:
    """Hours for ``materials`` materials of ``images`` images at ``size``² on ``workers`` one-thread
    workers, from the task-seconds of one material measured at ``ref_size``² with ``ref_images``
    images. The work of every task scales with its pixels (images × size²); ``efficiency`` is the
    measured parallel efficiency (speedup / workers)."""
    scale = (size / ref_size) ** 2 * (images / ref_images)
    return per_material_s * scale * materials / (workers * max(efficiency, 1e-6)) / 3600.0


def capacity_rows(per_stage_s: dict, efficiency: float, ref_size: int, ref_images: int) -> list[dict]:
    """The docs' capacity table: a database of N materials (bonn81 × bonn81) at 256² and 800², on W
    workers, from per-material task seconds measured at ``ref_size``² with ``ref_images`` images."""
    rows = []
    total = sum(per_stage_s.values())
    for n in (10, 50):
        for size in (256, 800):
            for w in (2, 16, 64, 256):
                rows.append({"materials": n, "size": size, "workers": w,
                             "hours": round(capacity(total, size, 6561, n, w, efficiency, ref_size, ref_images), 2)})
    return rows


def _client_kill(plan_d, workdir: Path, reference_digest, total_tasks: int, rng) -> dict:
    """Run the CLI with local:2, SIGKILL it after a random share of its tasks, run it again."""
    from ..batch.digest import compare, products_digest
    from ..batch.tasks import read_journal
    plan_file = workdir / "plan.toml"
    lines = ['workdir = "work"']
    for s in plan_d["sources"]:
        lines += ["[[sources]]"] + [f"{k} = {json.dumps(v)}" for k, v in s.items()]
    for st, o in plan_d["stages"].items():
        lines.append(f"[stages.{st}]")
        lines += [f"{k} = {json.dumps(v)}" for k, v in o.items()]
    workdir.mkdir(parents=True, exist_ok=True)
    plan_file.write_text("\n".join(lines) + "\n")
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    cmd = [sys.executable, "-m", "btfstudio", "batch", str(plan_file), "--scheduler", "local:2", "--json"]
    target = max(1, int(total_tasks * rng.uniform(0.2, 0.7)))
    p = subprocess.Popen(cmd, cwd=workdir, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                         start_new_session=True)
    t0 = time.monotonic()
    done = 0
    while p.poll() is None and time.monotonic() - t0 < 3600:
        done = sum(e["event"] == "done" for e in read_journal(workdir / "work"))
        if done >= target:
            break
        time.sleep(0.05)
    killed = p.poll() is None
    if killed:
        os.kill(p.pid, signal.SIGKILL)      # the client only; its workers notice and exit
    p.wait()
    time.sleep(2.0)
    out = subprocess.run(cmd, cwd=workdir, env=env, capture_output=True, text=True)
    try:
        report = json.loads(out.stdout.strip().splitlines()[-1])
    except (ValueError, IndexError):
        return {"error": out.stderr[-2000:], "killed": killed}
    runs = report["journal"]
    return {"killed": killed, "killed_after_tasks_done": done, "target": target, "tasks": report["tasks"]["tasks"],
            "rerun_ran": report["tasks"]["ran"], "rerun_done_before": report["tasks"]["done_before"],
            "completions": runs["completions"], "finished_twice": runs["finished_twice"],
            "interrupted_tasks": len(runs["interrupted"]), "ok": report["ok"],
            "identical": compare(reference_digest, products_digest(report))["identical"]}


def run(args) -> dict:
    from ..batch import plan_from_dict
    from ..batch.digest import compare
    parts = [p.strip() for p in args.parts.split(",") if p.strip()]
    bad = sorted(set(parts) - set(PARTS))
    if bad:
        from ..core.errors import InputError
        raise InputError("--parts", f"parts among {', '.join(PARTS)}", ", ".join(bad))
    if args.quick:
        materials, size, directions, stages = ["leather", "wood"], 32, "rings:0/1,45/4", ["segment", "lm"]
    else:
        materials = [m.strip() for m in args.materials.split(",") if m.strip()]
        size, directions = args.size, args.directions
        stages = [s.strip() for s in args.stages.split(",") if s.strip()]
    pd = plan_dict(materials, size, directions, stages)
    rng = random.Random(args.seed)
    scratch = Path(tempfile.mkdtemp(prefix="btf-bench-batch-", dir=args.dir))
    out = {"load_average_at_start": _load(), "materials": materials, "size": size,
           "directions": directions, "stages": ["source"] + list(pd["stages"]), "parts": parts,
           "baseline": "the same plan on one worker with one thread (local:1), started and warmed up before timing"}

    def plan(name):
        return plan_from_dict(dict(pd, workdir=str(scratch / name)))

    try:
        warm_up()
        ref = None
        if any(p in parts for p in ("identity", "kill", "client")):
            ref = _run(plan("in-process"))
            out["in_process"] = _summary(ref)
        one = two = None
        if "speedup" in parts or "costs" in parts:
            cl, c = _cluster(1)
            try:
                one = _run(plan("one-worker"), client=c)
            finally:
                c.close()
                cl.close()
            out["one_worker"] = _summary(one)
        if any(p in parts for p in ("speedup", "identity", "kill")):
            cl, c = _cluster(2)
            try:
                if "speedup" in parts or "identity" in parts:
                    out["load_average_before_two_workers"] = _load()
                    two = _run(plan("two-workers"), client=c)
                    out["two_workers"] = _summary(two)
                if "kill" in parts:
                    # a random moment inside the run: the two-worker time, else half the in-process time
                    t2 = two["seconds"] if two is not None else 0.5 * ref["seconds"]
                    kill = _run(plan("worker-kill"), client=c, killer_delay=rng.uniform(0.15, 0.7) * t2)
                    out["worker_kill"] = dict(_summary(kill), killed=kill["killed"])
                    cmp = compare(ref["digest"], kill["digest"])
                    out["worker_kill_identical"] = bool(cmp["identical"] and kill["killed"] is not None
                                                        and kill["report"]["ok"])
                    out["worker_kill_compare"] = {k: cmp[k] for k in ("files", "n_different", "different")}
            finally:
                c.close()
                cl.close()
        if ref is not None and two is not None:
            cmp = compare(ref["digest"], two["digest"])
            out["identical"] = bool(cmp["identical"])
            out["identity_compare"] = {k: cmp[k] for k in ("files", "n_different", "different", "only_a", "only_b")}
        if one is not None and two is not None:
            out["seconds_1_worker"] = round(one["seconds"], 2)
            out["seconds_2_workers"] = round(two["seconds"], 2)
            out["speedup_2_workers"] = round(one["seconds"] / two["seconds"], 3)
            out["speedup"] = out["speedup_2_workers"]
            out["target_speedup_2_workers"] = 1.7
            out["schedule_bound_2_workers"] = schedule_bound(one["costs"], 2)
            out["task_seconds_1_worker"] = round(sum(c["seconds"] for c in one["costs"]), 2)
            out["task_seconds_2_workers"] = round(sum(c["seconds"] for c in two["costs"]), 2)
            if ref is not None:
                out["seconds_in_process"] = round(ref["seconds"], 2)
        if "client" in parts:
            out["client_kill"] = _client_kill(pd, scratch / "client-kill", ref["digest"], ref["report"]["tasks"]["tasks"],
                                              rng)
        if "costs" in parts and one is not None:
            costs = cost_table(one["costs"])
            out["per_task_costs"] = costs
            n = len(materials)
            per_stage = {}
            for fn, d in costs.items():
                per_stage[d["stage"]] = per_stage.get(d["stage"], 0.0) + d["total_s"] / n
            first = one["report"]["materials"][materials[0]]["dataset"]
            from ..core.store import open_dataset
            with open_dataset(first) as ds0:
                V, images = ds0.n_views, ds0.n_views * ds0.n_lights
            kinds = [k for k in ("lm", "plm", "plmc") if k not in pd["stages"]]
            if args.probe_views > 0 and kinds:
                probes = _probe_fits(first, kinds, min(args.probe_views, V))
                out["fit_probes"] = probes
                for k, pr in probes.items():
                    per_stage[f"{k} (probed)"] = pr["mean_s"] * V
            out["per_material_task_seconds"] = {k: round(v, 2) for k, v in per_stage.items()}
            eff = out.get("speedup_2_workers", 2.0) / 2.0
            pipeline = {k: v for k, v in per_stage.items() if k in ("source", "segment", "mrf", "plm", "plm (probed)")}
            out["capacity"] = {"per_material_task_seconds_at_measured_size": round(sum(pipeline.values()), 1),
                               "stages_counted": sorted(pipeline), "parallel_efficiency": round(eff, 3),
                               "measured_at": {"size": size, "images": images},
                               "scaling": f"task work ∝ images × pixels; hours = materials × per-material seconds × "
                                          f"(size/{size})² × (images/{images}) / (workers × efficiency)",
                               "rows": capacity_rows(pipeline, eff, size, images)}
        out["load_average_at_end"] = _load()
        return out
    finally:
        if not args.keep:
            shutil.rmtree(scratch, ignore_errors=True)
        else:
            out["scratch"] = str(scratch)
