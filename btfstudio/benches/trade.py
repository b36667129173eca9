"""``btfstudio bench trade [--stage S] [--quick] --json``: the speed/accuracy trade of every stage, measured.

For each stage (:mod:`btfstudio.core.trade.stages`: ``rectify``, ``photometric``, ``segment``,
``reflectance``, ``mrf``) the grid of its knobs runs on two or more presets (datasets simulated in ``--work``
and kept there), every point with wall time, CPU time, peak memory, stored bytes and its errors against the
ground truth; the numerical extremes (grazing to 89°, black, saturated, constant, near-singular) run on the
same grid (once per stage, with the first preset). Each dataset keeps its sweep as the derived product
``trade-<stage>`` (:func:`btfstudio.core.trade.sweep.sweep`): a run stopped by ``--budget`` (or killed)
resumes where it stopped, and a later run reuses every point already measured (``--fresh`` measures again).

The last stdout line (``--json``) holds, besides the shared vocabulary (:mod:`btfstudio.benches._common`):

``fronts``
    per stage and objective pair (``wall_s-<error>``, ``bytes-<error>``): the non-dominated settings (figures
    averaged over the stage's presets) with their settings, and the knee.
``plmc_on_front``, ``plmc_front_detail``
    per reflectance preset: whether a PLM-C point between 50:1 and 250:1 has no other codec of equal or smaller
    size with a lower MAE; if not, which codec beats the best such PLM-C point and by how much.
``reflectance_table``
    per preset, every codec's compression, MAE, ΔE and time, ``on_front`` marked.
``presets``
    the fast / balanced / best point of every ``--quality`` target on its time–error front
    (``--write-presets`` stores them in ``btfstudio/resources/trade/presets.json`` with the commit).
``extremes``
    per stage: finite / flagged / failed counts over the extreme inputs and ``silent_nonfinite`` (must be 0).
``material`` (``--stage material`` or ``all``)
    a whole bonn81 × bonn81 material (``--material-preset``, ``--material-size``²): ``fit lm``, ``fit plm
    --quality balanced`` and ``fit plm --quality best`` in the same run: ``plm_balanced_over_lm_time`` (wall
    time ratio) and ``plm_balanced_over_best_mae``; ``speedup`` is the default PLM's time over the balanced one
    where the default ran too (``--material-default``), else best's time over balanced's.
``reproduction``
    every fit preset run alone through the command line (``btfstudio fit KIND --quality Q DATASET``) on the
    first reflectance preset, beside the figures the sweep measured for it.
"""
from __future__ import annotations

import json
import os
import subprocess
import time
from pathlib import Path

STAGE = "trade"
HELP = "speed/accuracy fronts of every stage's knobs on the virtual materials; --quality presets from them"

ALL = ("rectify", "photometric", "segment", "reflectance", "mrf")

#: (size, views) of the material datasets per stage, quick and full
MATERIAL_DATA = {
    "quick": {"size": 32, "views": "rings:0/1,60/1"},
    "reflectance": {"size": 96, "views": "rings:0/1,60/1"},
    "photometric": {"size": 64, "views": "rings:0/1"},
    "mrf": {"size": 128, "views": "rings:0/1"},
    "rectify": {"size": 128, "views": "rings:0/1"},
}


def add_arguments(p):
    p.add_argument("--stage", default="all", choices=ALL + ("material", "all"),
                   help="stage to sweep (default all: every stage, then the whole-material figures)")
    p.add_argument("--quick", action="store_true", help="small grids and datasets (the 10-minute check)")
    p.add_argument("--presets", default=None, help="comma-separated presets (default: the stage's)")
    p.add_argument("--work", default=None,
                   help="folder for the datasets and their sweeps (default: ~/.cache/btfstudio/bench-trade[-quick])")
    p.add_argument("--fresh", action="store_true", help="measure every point again (ignore stored sweeps)")
    p.add_argument("--budget", type=float, default=None,
                   help="stop after about this many seconds (the sweep resumes at the next run)")
    p.add_argument("--no-extremes", action="store_true", help="skip the numerical extremes")
    p.add_argument("--out", default=None, help="folder for the plots, points and tables (e.g. docs/trade)")
    p.add_argument("--write-presets", action="store_true",
                   help="store the fronts' fast/balanced/best points in btfstudio/resources/trade/presets.json")
    p.add_argument("--reproduce", default="fit plm",
                   help="targets whose presets run alone through the command line after the sweep (comma-separated "
                        "among 'fit lm', 'fit plm', 'fit plmc'; 'none' to skip; default 'fit plm')")
    p.add_argument("--material-preset", default="leather")
    p.add_argument("--material-size", type=int, default=64)
    p.add_argument("--material-views", default="bonn81", help="view sampling of the whole material (bonn81)")
    p.add_argument("--material-default", action="store_true",
                   help="also time the default `fit plm` on the whole material")
    p.add_argument("--seed", type=int, default=0)


def commit_of_code() -> str | None:
    """The git commit of the running code (``+dirty`` when the tree has changes), or None."""
    root = Path(__file__).resolve().parent.parent.parent
    try:
        c = subprocess.run(["git", "rev-parse", "--short=10", "HEAD"], cwd=root, capture_output=True, text=True,
                           timeout=10)
        if c.returncode != 0:
            return None
        d = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root, capture_output=True,
                           text=True, timeout=10)
        return c.stdout.strip() + ("+dirty" if d.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return None


def _work(args) -> Path:
    if args.work:
        return Path(args.work)
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "btfstudio"
    return base / ("bench-trade-quick" if args.quick else "bench-trade")


def _dataset(stage, preset, work: Path, quick: bool, seed: int):
    """The dataset a stage sweeps for a preset (simulated once in ``work``, resumable), open for appending."""
    from ..core.store import is_dataset, open_dataset
    if stage.dataset is not None:
        path = work / f"{stage.name}-{preset}{'-quick' if quick else ''}.btfd"
        if not is_dataset(path) or not open_dataset(path).complete:
            import shutil
            shutil.rmtree(path, ignore_errors=True)
            stage.dataset(preset, path, quick, seed).close()
        return open_dataset(path, "a")
    from ..core.geometry import sampling
    from ..core.materials import simulate_dataset
    spec = MATERIAL_DATA["quick" if quick else stage.name]
    tag = spec["views"].replace("rings:", "r").replace("/", "-").replace(",", "_")
    path = work / f"{preset}-{spec['size']}-{tag}.btfd"
    if not (is_dataset(path) and open_dataset(path).complete):
        simulate_dataset(preset, spec["size"], sampling(spec["views"]), sampling("bonn81"), path, seed=seed).close()
    return open_dataset(path, "a")


def _plots(out: Path, stage, agg, fronts, presets_for_stage, table=None):
    from ..core.imageio import write_png8
    from ..core.trade.plot import front_plot
    files = []
    mark = set()
    for t in presets_for_stage.values():
        mark |= {q["label"] for q in t["qualities"].values()}
    for err in stage.errors:
        for x, xl in (("wall_s", "wall time per setting (s, mean over presets)"),
                      ("bytes", "stored bytes (mean over presets)")):
            img = front_plot(agg, x, err, title=f"{stage.name}: {x} vs {err} ({len(agg)} settings)",
                             xlabel=xl, ylabel=err, mark=mark)
            f = out / f"{stage.name}-{x}-{err}.png"
            write_png8(f, img)
            files.append(f.name)
    if table:
        for q, rows in table.items():
            pts = [dict(r, group=r["codec"], status="finite") for r in rows]
            img = front_plot(pts, "bytes", "mae", title=f"reflectance {q}: bytes vs MAE (front in red)",
                             xlabel="stored bytes", ylabel="MAE (8-bit)")
            f = out / f"reflectance-{q}-bytes-mae.png"
            write_png8(f, img)
            files.append(f.name)
    return files


def _table_md(table, flags, detail) -> str:
    lines = []
    for q, rows in table.items():
        lines.append(f"### {q} — PLM-C on the front between 50:1 and 250:1: **{'yes' if flags.get(q) else 'no'}**")
        d = detail.get(q, {})
        if d.get("beaten_by"):
            b = d["beaten_by"]
            lines.append(f"\nBest PLM-C in the window: {d['plmc']['label']} ({d['plmc']['compression']:.1f}:1, MAE "
                         f"{d['plmc']['mae']:.4f}); beaten by {b['label']} ({b['compression']:.1f}:1, MAE "
                         f"{b['mae']:.4f}): PLM-C's MAE is {b['mae_ratio']:.2f}× its.")
        lines.append("\n| codec | setting | compression | MAE | ΔE | wall s | front |")
        lines.append("| --- | --- | --- | --- | --- | --- | --- |")
        for r in rows:
            lines.append(f"| {r['codec']} | {r['label']} | {r['compression']:.1f} | {r['mae']:.4f} | "
                         f"{r['delta_e']:.2f} | {r['wall_s']:.2f} | {'**front**' if r['on_front'] else ''} |")
        lines.append("")
    return "\n".join(lines)


def _fit_cli(path, kind, quality=None, extra=()):
    """``btfstudio fit KIND PATH [--quality Q] --json`` in this process: the command line's own path."""
    from ..cli import build_parser
    argv = ["fit", kind, str(path), "--json", "--quiet"] + (["--quality", quality] if quality else []) + list(extra)
    parser = build_parser()
    args = parser.parse_args(argv)
    args._argv = argv
    t0 = time.perf_counter()
    res = args.func(args)
    res["wall_s"] = time.perf_counter() - t0
    return res


def _stored_fit(path, kind: str, settings: dict):
    """The MAE and seconds of a stored ``model-<kind>`` version of the dataset fitted with ``settings``."""
    from ..core.store import open_dataset
    with open_dataset(path) as ds:
        name = f"model-{kind}"
        for v in reversed(ds.derived_versions(name)):
            a = ds.load_derived(name, v).attrs
            if a.get("settings") == settings and "mae" in a:
                return {"mae": a["mae"], "version": v}
    return None


def _material(args, work: Path, presets_file):
    """Whole-material figures: ``fit lm`` and ``fit plm --quality balanced`` timed in the same run on one
    bonn81 x bonn81 dataset; ``fit plm --quality best`` for its MAE (stored as a model version, so a later run
    reuses it; its time is reported when it ran in this run)."""
    import shutil
    from ..core.geometry import sampling
    from ..core.materials import simulate_dataset
    from ..core.models.reflectance.fitting import settings_for
    from ..core.store import is_dataset, open_dataset
    from ..core.trade.presets import preset_options
    size, vs = (32, "rings:0/1,45/4") if args.quick else (args.material_size, args.material_views)
    tag = vs.replace("rings:", "r").replace("/", "-").replace(",", "_")
    path = work / f"material-{args.material_preset}-{size}-{tag}.btfd"
    t0 = time.perf_counter()
    if not (is_dataset(path) and open_dataset(path).complete):
        simulate_dataset(args.material_preset, size, sampling(vs), sampling("bonn81"), path, seed=args.seed).close()
    sim_s = time.perf_counter() - t0
    extra = [] if presets_file is None else ["--quality-file", str(presets_file)]
    out = {"preset": args.material_preset, "size": size, "views": vs, "lights": "bonn81", "dataset": str(path),
           "simulate_seconds": round(sim_s, 1)}
    with open_dataset(path) as ds:
        out["images"] = int(ds.n_views * ds.n_lights)
    runs = {}
    for kind, q in [("lm", None), ("plm", "balanced")] + ([("plm", None)] if args.material_default else []):
        la = _load()
        r = _fit_cli(path, kind, q, extra)
        runs[f"{kind}_{q or 'default'}"] = {"wall_s": round(r["wall_s"], 2), "mae": r["mae"],
                                            "compression": r.get("compression"), "load_average": la,
                                            "options": (r.get("quality") or {}).get("options"), "quality": q,
                                            "command": f"btfstudio fit {kind} {path}" + (f" --quality {q}" if q else "")
                                            + " --json"}
        if r.get("path"):
            shutil.rmtree(Path(r["path"]), ignore_errors=True)
    best_opts = preset_options("fit plm", "best", presets_file)
    st = settings_for("plm", seed=0, **best_opts)
    stored = _stored_fit(path, "plm", st)
    if stored is None:
        la = _load()
        r = _fit_cli(path, "plm", "best", extra)
        runs["plm_best"] = {"wall_s": round(r["wall_s"], 2), "mae": r["mae"], "load_average": la,
                            "options": best_opts, "quality": "best", "measured_in_this_run": True}
    else:
        runs["plm_best"] = {"mae": stored["mae"], "options": best_opts, "quality": "best",
                            "measured_in_this_run": False, "stored_version": stored["version"],
                            "note": "MAE of the stored fit with the same settings (deterministic); time not re-measured"}
    out["runs"] = runs
    lm, bal, best = runs["lm_default"], runs["plm_balanced"], runs["plm_best"]
    out["plm_balanced_over_lm_time"] = round(bal["wall_s"] / lm["wall_s"], 3)
    out["plm_balanced_over_best_mae"] = round(bal["mae"] / best["mae"], 4)
    out["targets"] = {"plm_balanced_over_lm_time": "<= 2.5", "plm_balanced_over_best_mae": "<= 1.1"}
    return out


def _load():
    from ._common import load_average
    return load_average()


def run(args) -> dict:
    from ..core.progress import terminal_progress
    from ..core.trade import fronts as FR
    from ..core.trade.presets import presets_path, write_presets
    from ..core.trade.stages import ORDER
    from ..core.trade.sweep import get_stage

    t_all = time.perf_counter()
    work = _work(args)
    work.mkdir(parents=True, exist_ok=True)
    stages = list(ORDER) if args.stage == "all" else ([] if args.stage == "material" else [args.stage])
    out_dir = Path(args.out) if args.out else None
    if out_dir:
        out_dir.mkdir(parents=True, exist_ok=True)
    commit = commit_of_code()
    res = {"quick": bool(args.quick), "work": str(work), "commit": commit, "stages": stages, "fronts": {},
           "presets": {}, "extremes": {}, "points": {}, "incomplete": [], "sweep_seconds": {}}
    all_points = {}
    progress = terminal_progress("bench trade", quiet=bool(getattr(args, "json", False)))
    for name in stages:
        stage = get_stage(name)
        presets = [p for p in (args.presets.split(",") if args.presets else
                               (stage.quick_presets if args.quick else stage.presets)) if p]
        pts, done = [], True
        t0 = time.perf_counter()
        for i, preset in enumerate(presets):
            left = None if args.budget is None else args.budget - (time.perf_counter() - t_all)
            if left is not None and left <= 0:
                done = False
                break
            ds = _dataset(stage, preset, work, args.quick, args.seed)
            try:
                r = FR_sweep(ds, stage, preset, args, extremes=(i == 0 and not args.no_extremes), budget=left,
                             progress=progress)
            finally:
                ds.close()
            pts += r["points"]
            if not r["complete"]:
                done = False
                break
        res["sweep_seconds"][name] = round(time.perf_counter() - t0, 1)
        all_points[name] = pts
        res["points"][name] = {"measured": len(pts), "presets": presets}
        if not done:
            res["incomplete"].append(name)
            continue
        agg = FR.aggregate(pts, stage, presets)
        res["fronts"][name] = dict(FR.stage_fronts(agg, stage), presets=presets, settings=len(agg),
                                   errors=list(stage.errors))
        qp = FR.quality_presets(agg, stage)
        res["presets"].update(qp)
        res["extremes"][name] = FR.extremes_summary(pts, stage)
        table = None
        if name == "reflectance":
            table = FR.reflectance_table(pts, presets)
            flags, detail = FR.plmc_on_front(table)
            res["reflectance_table"] = table
            res["plmc_on_front"] = flags
            res["plmc_front_detail"] = detail
            res["plmc_on_front_count"] = f"{sum(flags.values())} of {len(flags)}"
        if out_dir:
            res.setdefault("plots", []).extend(_plots(out_dir, stage, agg, res["fronts"][name], qp, table))
            if table:
                (out_dir / "reflectance-table.md").write_text(_table_md(table, res["plmc_on_front"],
                                                                       res["plmc_front_detail"]))
    if out_dir:
        with open(out_dir / "points.jsonl", "w") as fh:
            for name, pts in all_points.items():
                for p in pts:
                    fh.write(json.dumps(p, sort_keys=True, default=str) + "\n")
    presets_file = None
    if args.write_presets and res["presets"]:
        cmd = "btfstudio bench trade " + " ".join(a for a in _argv_tail(args))
        presets_file = write_presets(res["presets"], commit=commit, command=cmd, load_average=_load())
        res["presets_file"] = str(presets_file)
    elif res["presets"]:
        # the presets this run measured, for the reproduction and material runs (without touching the resource)
        import tempfile
        tmp = Path(tempfile.mkdtemp(prefix="trade-presets-")) / "presets.json"
        presets_file = write_presets(res["presets"], commit=commit, command="(this run)", load_average=_load(),
                                     path=tmp)
    if "reflectance" in res["fronts"] and args.reproduce != "none":
        res["reproduction"] = _reproduce(args, work, res["presets"], presets_file)
    if args.stage in ("material", "all") and not res["incomplete"]:
        res["material"] = _material(args, work, presets_file if presets_file is not None else
                                    (presets_path() if presets_path().exists() else None))
        m = res["material"]
        res["plm_balanced_over_lm_time"] = m["plm_balanced_over_lm_time"]
        res["plm_balanced_over_best_mae"] = m["plm_balanced_over_best_mae"]
        runs = m["runs"]
        ref = runs.get("plm_default") or (runs["plm_best"] if runs["plm_best"].get("wall_s") else None)
        res["baseline"] = ("fit lm on the same whole material in the same run (plm_balanced_over_lm_time); speedup: "
                           "the default (or best) fit plm's time over the balanced one's, when it ran in this run")
        from ._common import speedup
        res["speedup"] = speedup(ref["wall_s"], runs["plm_balanced"]["wall_s"]) if ref else None
    else:
        res["baseline"] = "every setting's errors against ground truth in the same run; times under the same load"
    res["seconds"] = round(time.perf_counter() - t_all, 1)
    if out_dir:
        from ..core import atomic
        atomic.write_json(out_dir / "trade.json", res)
    return res


def _argv_tail(args):
    out = [f"--stage {args.stage}"]
    if args.quick:
        out.append("--quick")
    if args.presets:
        out.append(f"--presets {args.presets}")
    out.append("--write-presets")
    return out


def FR_sweep(ds, stage, preset, args, *, extremes, budget, progress):
    from ..core.trade.sweep import sweep
    return sweep(ds, stage, preset, quick=args.quick, seed=args.seed, extremes=extremes, fresh=args.fresh,
                 budget_s=budget, progress=progress)


def _reproduce(args, work: Path, presets: dict, presets_file):
    """Each fit preset alone through the command line on the first reflectance preset's dataset."""
    from ..core.trade.sweep import get_stage
    stage = get_stage("reflectance")
    first = (args.presets.split(",") if args.presets else (stage.quick_presets if args.quick else stage.presets))[0]
    ds = _dataset(stage, first, work, args.quick, args.seed)
    path = ds.path
    ds.close()
    out = {"dataset": str(path), "preset": first, "runs": []}
    extra = [] if presets_file is None else ["--quality-file", str(presets_file)]
    for target in [t.strip() for t in args.reproduce.split(",")]:
        if target not in presets:
            continue
        kind = target.split()[1]
        for q in ("fast", "balanced", "best"):
            entry = presets[target]["qualities"].get(q)
            if entry is None:
                continue
            r = _fit_cli(path, kind, q, extra)
            import shutil
            if r.get("path"):
                shutil.rmtree(r["path"], ignore_errors=True)
            sweep_fig = entry["per_preset"].get(first, {})
            out["runs"].append({"target": target, "quality": q, "command": f"btfstudio fit {kind} --quality {q} "
                                f"{path} --json", "alone_wall_s": round(r["wall_s"], 3), "alone_mae": r["mae"],
                                "sweep_wall_s": sweep_fig.get("wall_s"), "sweep_mae": sweep_fig.get("mae"),
                                "mae_equal": abs(float(r["mae"]) - float(sweep_fig.get("mae", float("nan")))) < 1e-9,
                                "time_ratio": round(r["wall_s"] / sweep_fig["wall_s"], 3)
                                if sweep_fig.get("wall_s") else None})
    return out
