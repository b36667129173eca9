"""The sweep engine: every setting of a stage's grid on one dataset, measured, resumable, stored.

A stage (:class:`Stage`, one module per stage in this package) declares its grid of settings, how to
prepare a dataset's inputs once, how to measure one point (a setting on those inputs) and, for the numerical
extremes, which extreme inputs exist and how a setting runs on one. :func:`sweep` runs the grid on a dataset:

* each finished point is appended to a journal ``DATASET/derived/.partial-trade-<stage>/points.jsonl``
  (one JSON line, flushed and fsynced: a crash loses at most the point being measured, a torn last line is
  ignored), so an interrupted sweep, or one stopped by its time budget, resumes where it stopped;
* when every point is done the sweep is stored as a new version of the derived product ``trade-<stage>``
  (``attrs["points"]``, with the grid, the dataset description and the load average) and the journal is
  removed;
* a point whose key (stage, stage version, setting, input, dataset description) is in the latest stored
  version is not measured again unless ``fresh``: sweeps accumulate, and growing a grid measures only the new
  points.

Every point records ``wall_s``, ``cpu_s``, ``peak_mb``, ``bytes`` (what the stage would store), the stage's
errors (all minimised), ``status`` (``finite`` / ``flagged`` / ``failed``, see :mod:`.measure`), its flags,
and the load average when it ran.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from ..errors import InputError
from ..progress import report
from .measure import PointError, check_outputs, finite_metrics, metered, status_of

__all__ = ["Stage", "PointOutput", "sweep", "point_key", "read_journal", "stored_points", "STAGES", "get_stage",
           "describe_dataset"]

JOURNAL = "points.jsonl"


@dataclass
class PointOutput:
    """What a stage's point function returns: its metrics (errors, bytes...), the arrays/numbers it produced
    (checked for NaN/inf) and its own flags (why the result is degraded, if it says so)."""

    metrics: dict
    outputs: list = field(default_factory=list)
    flags: list = field(default_factory=list)


@dataclass
class Stage:
    """One stage's sweep. ``errors`` are metric keys, the first the primary one, all minimised."""

    name: str
    title: str
    errors: tuple
    error_labels: dict
    presets: tuple
    quick_presets: tuple
    grid: Callable            # grid(quick) -> list of settings dicts
    prepare: Callable         # prepare(ds, quick, seed) -> inputs
    point: Callable           # point(inputs, settings) -> PointOutput
    extremes: Callable        # extremes(quick, seed) -> {name: extreme input}
    extreme_point: Callable   # extreme_point(extreme input, settings) -> PointOutput
    label: Callable           # label(settings) -> short text
    group: Callable = lambda s: ""   # settings -> group whose front feeds one --quality target
    targets: dict = field(default_factory=dict)   # group -> the command whose --quality presets it measures
    fast_slack: float = 0.0
    version: int = 1
    dataset: Callable | None = None   # dataset(preset, path, quick, seed) -> the dataset the stage sweeps
    preset_ok: Callable = lambda s: True   # whether a setting may become a --quality preset


STAGES: dict[str, Stage] = {}


def register(stage: Stage) -> Stage:
    STAGES[stage.name] = stage
    return stage


def get_stage(name: str) -> Stage:
    from . import stages  # noqa: F401  (registers every stage)
    if name not in STAGES:
        raise InputError("trade stage", f"one of {sorted(STAGES)}", repr(name))
    return STAGES[name]


def describe_dataset(ds) -> dict:
    """What identifies the data of a dataset for point keys: its material, size, directions and, for
    simulated data, the simulation's settings (not the random dataset id, so that a dataset simulated
    again with the same settings keeps its measured points)."""
    sim = {}
    for rec in ds.provenance:
        if str(rec.get("step", "")).startswith(("simulate", "synthetic")):
            sim = {k: v for k, v in rec.get("params", {}).items() if k not in ("out", "path")}
            break
    return {"material": ds.material, "height": ds.height, "width": ds.width, "views": ds.views.angles_deg.tolist(),
            "lights": ds.lights.angles_deg.tolist(), "simulation": sim,
            "id": None if sim else ds.meta.get("id")}


def point_key(stage: Stage, settings: dict, input_name: str, data: dict, quick: bool) -> str:
    blob = json.dumps({"stage": stage.name, "version": stage.version, "settings": settings, "input": input_name,
                       "data": data, "quick": bool(quick)}, sort_keys=True, default=str)
    return hashlib.sha1(blob.encode()).hexdigest()[:20]


def read_journal(path) -> list[dict]:
    """The points of a journal file (a torn or garbled line is skipped)."""
    out = []
    p = Path(path)
    if not p.exists():
        return out
    with open(p, "r", encoding="utf-8", errors="replace") as fh:
        for line in fh:
            line = line.strip()
            if not line:
                continue
            try:
                rec = json.loads(line)
            except ValueError:
                continue
            if isinstance(rec, dict) and "key" in rec:
                out.append(rec)
    return out


def _append(path: Path, rec: dict) -> None:
    line = json.dumps(rec, sort_keys=True, default=_json_default) + "\n"
    with open(path, "a", encoding="utf-8") as fh:
        fh.write(line)
        fh.flush()
        os.fsync(fh.fileno())


def _json_default(o):
    import numpy as np
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def stored_points(ds, stage_name: str) -> list[dict]:
    """The points of the latest stored sweep ``trade-<stage>`` of a dataset (empty when none)."""
    name = f"trade-{stage_name}"
    if not ds.has_derived(name):
        return []
    return list(ds.load_derived(name).attrs.get("points", []))


def _load_average():
    try:
        return round(float(os.getloadavg()[0]), 2)
    except (OSError, AttributeError):
        return None


def measure_point(stage: Stage, run, settings: dict) -> dict:
    """Run ``run(settings)`` (a point function bound to its input) and turn it into a point record."""
    rec: dict = {}
    try:
        out, meter, msgs = metered(run, settings)
    except PointError as pe:
        rec.update(wall_s=pe.wall_s, cpu_s=pe.cpu_s, peak_mb=None, status=status_of(error=pe.exc),
                   flags=[f"{type(pe.exc).__name__}: {pe.exc}"[:300]], nonfinite=0)
        return rec
    chk = check_outputs(out.outputs, out.metrics)
    flags = list(out.flags) + [m[:300] for m in msgs]
    bad = finite_metrics(out.metrics)
    rec.update(meter)
    rec.update(out.metrics)
    rec.update(status=status_of(flags=flags, nonfinite=chk["nonfinite"] + len(bad)), flags=flags[:12],
               nonfinite=chk["nonfinite"] + len(bad), nonfinite_metrics=bad)
    return rec


_WARM: dict = {}


def _warm_up(stage: Stage, settings: dict, quick: bool, seed: int) -> None:
    """Run a setting once, unmeasured, on the stage's smallest extreme input ("constant"), so that a point's
    time does not include loading compiled kernels or first-call imports."""
    key = (stage.name, quick, seed)
    if key not in _WARM:
        try:
            _WARM[key] = stage.extremes(quick, seed).get("constant")
        except Exception:
            _WARM[key] = None
    x = _WARM[key]
    if x is None:
        return
    import warnings
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            stage.extreme_point(x, settings)
    except Exception:
        pass


def sweep(ds, stage, preset: str = "", *, quick: bool = False, seed: int = 0, settings=None, extremes: bool = True,
          data: bool = True, resume: bool = True, fresh: bool = False, budget_s: float | None = None,
          progress=None, save: bool = True) -> dict:
    """Measure ``stage``'s grid (or ``settings``, a list of settings dicts) on dataset ``ds`` (opened 'a').

    ``data`` measures the settings on the dataset's own inputs, ``extremes`` on the stage's extreme inputs.
    ``budget_s`` stops after the point that passes that many seconds (the journal keeps what is done; call
    again to resume). Returns ``{"points": [...], "complete": bool, "measured": n, "reused": n, "derived": path
    or None, "seconds": s}``.
    """
    if isinstance(stage, str):
        stage = get_stage(stage)
    grid = list(stage.grid(quick) if settings is None else settings)
    desc = describe_dataset(ds)
    work = ds.path / "derived" / f".partial-trade-{stage.name}"
    if work.exists() and (not resume or fresh):
        shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True, exist_ok=True)
    journal = work / JOURNAL
    done = {r["key"]: r for r in read_journal(journal)}
    previous = {} if fresh else {r["key"]: r for r in stored_points(ds, stage.name) if "key" in r}
    todo = []
    ext_inputs = stage.extremes(quick, seed) if extremes else {}
    inputs_names = (["data"] if data else []) + list(ext_inputs)
    for s in grid:
        for name in inputs_names:
            todo.append((s, name, point_key(stage, s, name, desc if name == "data" else {}, quick)))
    t0 = time.perf_counter()
    points, measured, reused = [], 0, 0
    prepared = None
    complete = True
    warmed = set()
    for n, (s, name, key) in enumerate(todo):
        if key in done:
            points.append(done[key])
            continue
        if key in previous:
            rec = dict(previous[key])
            _append(journal, rec)
            points.append(rec)
            reused += 1
            continue
        if budget_s is not None and measured and time.perf_counter() - t0 > budget_s:   # one point at least
            complete = False
            break
        report(progress, n, len(todo), f"{stage.name} {preset}: {stage.label(s)} [{name}]")
        if name == "data" and stage.label(s) not in warmed:
            _warm_up(stage, s, quick, seed)
            warmed.add(stage.label(s))
        if name == "data":
            if prepared is None:
                prepared = stage.prepare(ds, quick, seed)
            run = lambda st, _p=prepared: stage.point(_p, st)  # noqa: E731
        else:
            run = lambda st, _x=ext_inputs[name]: stage.extreme_point(_x, st)  # noqa: E731
        rec = measure_point(stage, run, s)
        rec.update(key=key, stage=stage.name, preset=preset if name == "data" else "", input=name,
                   settings=s, label=stage.label(s), group=stage.group(s), load_average=_load_average(),
                   time=time.strftime("%Y-%m-%dT%H:%M:%S"))
        _append(journal, rec)
        points.append(rec)
        measured += 1
    result = {"points": points, "complete": complete, "measured": measured, "reused": reused, "derived": None,
              "seconds": time.perf_counter() - t0, "journal": str(journal)}
    if complete and save:
        from ..store import provenance_step
        attrs = {"stage": stage.name, "preset": preset, "quick": bool(quick), "seed": seed, "data": desc,
                 "grid": grid, "extremes": list(ext_inputs), "points": points, "stage_version": stage.version}
        d = ds.save_derived(f"trade-{stage.name}", {}, attrs,
                            provenance_step(f"trade {stage.name}", {"quick": quick, "seed": seed,
                                                                    "settings": len(grid)}, inputs=[str(ds.path)]))
        shutil.rmtree(work, ignore_errors=True)
        result["derived"] = str(d.path)
    report(progress, len(todo), len(todo), f"{stage.name} {preset}: done" if complete else "budget reached")
    return result
