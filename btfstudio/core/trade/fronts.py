"""From measured points to what the trade bench reports: settings averaged over presets, the fronts per
stage and objective pair, the extremes' outcome, the reflectance table and whether PLM-C is on the front.

A *setting* is measured on several presets (datasets); :func:`aggregate` averages its figures over the presets
it was measured on (times, bytes, errors: arithmetic means; peak memory: the largest) and keeps only the
settings measured on every preset of the list, so that a front never mixes settings seen on different data.
Objective pairs are ``<x>-<error>`` with ``x`` in ``wall_s`` (time) and ``bytes`` (stored size); every error
of the stage gets both.
"""
from __future__ import annotations

import json
import math
from collections import defaultdict

from .front import finite_number, knee, pareto_front, quality_points

__all__ = ["aggregate", "stage_fronts", "extremes_summary", "reflectance_table", "plmc_on_front", "setting_id",
           "quality_presets", "compact"]

PLMC_WINDOW = (50.0, 250.0)
_MEAN_KEYS = ("wall_s", "cpu_s", "bytes", "compression")


def setting_id(settings: dict) -> str:
    return json.dumps(settings, sort_keys=True, default=str)


def aggregate(points, stage, presets=None) -> list[dict]:
    """One point per setting: the figures of its data points averaged over ``presets`` (default: every preset
    present); settings not measured (or failed) on one of them are left out."""
    data = [p for p in points if p.get("input") == "data"]
    presets = sorted({p["preset"] for p in data}) if presets is None else list(presets)
    by = defaultdict(dict)
    for p in data:
        if p["preset"] in presets:
            by[setting_id(p["settings"])][p["preset"]] = p
    out = []
    for sid, per in by.items():
        if any(q not in per for q in presets):
            continue
        pts = [per[q] for q in presets]
        if any(p.get("status") == "failed" for p in pts):
            continue
        a = {"settings": pts[0]["settings"], "label": pts[0]["label"], "group": pts[0].get("group", ""),
             "presets": presets, "status": "flagged" if any(p.get("status") == "flagged" for p in pts) else "finite",
             "per_preset": {q: {k: per[q].get(k) for k in ("wall_s", "bytes") + tuple(stage.errors)} for q in presets}}
        for k in _MEAN_KEYS + tuple(stage.errors):
            vals = [float(p[k]) for p in pts if finite_number(p.get(k))]
            a[k] = sum(vals) / len(vals) if len(vals) == len(pts) else float("nan")
        peaks = [float(p["peak_mb"]) for p in pts if finite_number(p.get("peak_mb"))]
        a["peak_mb"] = max(peaks) if peaks else None
        out.append(a)
    return sorted(out, key=lambda a: a["label"])


def compact(p: dict, keys) -> dict:
    out = {"label": p["label"], "settings": p["settings"], "group": p.get("group", "")}
    for k in keys:
        v = p.get(k)
        out[k] = round(float(v), 6) if finite_number(v) else v
    return out


def stage_fronts(agg: list, stage) -> dict:
    """``{"<x>-<error>": [front points...]}`` for x in wall_s, bytes and every error of the stage, plus
    ``knee`` per pair."""
    out = {}
    keys = ("wall_s", "cpu_s", "bytes", "peak_mb") + tuple(stage.errors)
    for err in stage.errors:
        for x in ("wall_s", "bytes"):
            f = pareto_front(agg, x, err)
            k = knee(f, x, err)
            out[f"{x}-{err}"] = {"front": [compact(p, keys) for p in f],
                                 "knee": None if k is None else k["label"]}
    return out


def extremes_summary(points, stage=None) -> dict:
    """Counts of finite / flagged / failed over the extreme inputs, the silent non-finite points (a NaN or inf
    that nothing flagged: must be 0), per extreme input the settings that failed on it and, with ``stage``,
    the primary error of every *unflagged* result on an extreme input (``unflagged``: finite answers the
    stage gave without a warning, so a large error there is a setting breaking silently)."""
    ext = [p for p in points if p.get("input") not in (None, "data")]
    out = {"points": len(ext), "finite": 0, "flagged": 0, "failed": 0, "silent_nonfinite": 0, "failed_on": {}}
    if stage is not None:
        out["unflagged"] = {}
    for p in ext:
        st = p.get("status", "failed")
        out[st] = out.get(st, 0) + 1
        if stage is not None and st == "finite":
            v = p.get(stage.errors[0])
            out["unflagged"].setdefault(p["input"], {})[p["label"]] = round(float(v), 6) if finite_number(v) else v
        if st == "failed":
            out["failed_on"].setdefault(p["input"], []).append(p["label"])
            if p.get("nonfinite") and not p.get("flags"):
                out["silent_nonfinite"] += 1
    data = [p for p in points if p.get("input") == "data"]
    out["data_points"] = {s: sum(1 for p in data if p.get("status") == s) for s in ("finite", "flagged", "failed")}
    out["data_silent_nonfinite"] = sum(1 for p in data if p.get("status") == "failed" and p.get("nonfinite")
                                       and not p.get("flags"))
    return out


def reflectance_table(points, presets) -> dict:
    """Per preset: every codec point with its compression, MAE, ΔE, time and whether it is on the bytes–MAE
    front of that preset."""
    out = {}
    for q in presets:
        pts = [p for p in points if p.get("input") == "data" and p.get("preset") == q
               and p.get("status") != "failed"]
        front = {id(p) for p in pareto_front(pts, "bytes", "mae")}
        rows = []
        for p in sorted(pts, key=lambda p: -float(p.get("compression") or 0)):
            rows.append({"codec": p["settings"]["codec"], "label": p["label"], "settings": p["settings"],
                         "compression": round(float(p["compression"]), 2), "bytes": int(p["bytes"]),
                         "mae": round(float(p["mae"]), 6), "delta_e": round(float(p["delta_e"]), 4),
                         "wall_s": round(float(p["wall_s"]), 3), "on_front": id(p) in front})
        out[q] = rows
    return out


def plmc_on_front(table: dict, window=PLMC_WINDOW) -> tuple[dict, dict]:
    """Per preset: whether some PLM-C point with compression in ``window`` has no other codec (not PLM-C) of
    equal or smaller size with a lower MAE; and the detail (the best such PLM-C point, and when it is beaten,
    which codec beats it and by how much: ``mae_ratio`` = PLM-C's MAE over the other's)."""
    flags, detail = {}, {}
    lo, hi = window
    for q, rows in table.items():
        cands = [r for r in rows if r["codec"] == "plmc" and lo <= r["compression"] <= hi]
        others = [r for r in rows if r["codec"] != "plmc"]
        best_ok, best_beaten = None, None
        for r in sorted(cands, key=lambda r: r["mae"]):
            rivals = [o for o in others if o["bytes"] <= r["bytes"] and o["mae"] < r["mae"]]
            if not rivals:
                best_ok = best_ok or r
            elif best_beaten is None:
                top = min(rivals, key=lambda o: o["mae"])
                best_beaten = (r, top)
        flags[q] = best_ok is not None
        if best_ok is not None:
            detail[q] = {"plmc": _short(best_ok), "beaten_by": None}
        elif best_beaten is not None:
            r, top = best_beaten
            detail[q] = {"plmc": _short(r), "beaten_by": dict(_short(top), mae_ratio=round(r["mae"] / top["mae"], 3))}
        else:
            detail[q] = {"plmc": None, "beaten_by": None, "note": f"no PLM-C point between {lo:g}:1 and {hi:g}:1"}
    return flags, detail


def _short(r):
    return {"label": r["label"], "codec": r["codec"], "compression": r["compression"], "mae": r["mae"]}


def quality_presets(agg: list, stage, commit=None) -> dict:
    """The fast / balanced / best points of every group of a stage that feeds a ``--quality`` target, on the
    (wall time, primary error) front of the settings averaged over the presets."""
    out = {}
    err = stage.errors[0]
    for group, target in stage.targets.items():
        pts = [p for p in agg if p.get("group") == group and stage.preset_ok(p["settings"])]
        q = quality_points(pts, "wall_s", err, fast_slack=stage.fast_slack)
        if not q:
            continue
        entry = {}
        for name, p in q.items():
            opts = {k: v for k, v in p["settings"].items() if k != "codec"}
            entry[name] = {"options": opts, "label": p["label"], "wall_s": round(float(p["wall_s"]), 4),
                           err: round(float(p[err]), 6), "bytes": p.get("bytes"),
                           "per_preset": p.get("per_preset", {}), "presets": p.get("presets", [])}
        out[target] = {"stage": stage.name, "error": err, "qualities": entry}
    return out


def mean_or_none(vals):
    vals = [float(v) for v in vals if finite_number(v)]
    return sum(vals) / len(vals) if vals else None


def log10(v):
    return math.log10(v) if v and v > 0 else None
