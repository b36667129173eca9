"""The speed/accuracy trade of every stage, measured (``btfstudio bench trade``, the Trade panel).

* :mod:`.front` — non-dominated fronts, the knee, the fast/balanced/best choice;
* :mod:`.measure` — wall/CPU time and peak memory of a point; finite / flagged / failed;
* :mod:`.sweep` — a stage's grid on a dataset, resumable, stored as the derived product ``trade-<stage>``;
* :mod:`.stages` — the stages (rectify, photometric, segment, reflectance, mrf): grids, errors against ground
  truth, numerical extremes;
* :mod:`.fronts` — settings averaged over presets, fronts per objective pair, the reflectance table,
  ``plmc_on_front``, the quality presets;
* :mod:`.presets` — the ``--quality`` resource file;
* :mod:`.plot` — pictures of the fronts.

This module holds the entry points of the panel's jobs and readers of stored results.
"""
from __future__ import annotations

from pathlib import Path

__all__ = ["sweep_dataset_path", "dataset_points", "load_results", "stage_names", "points_view"]


def stage_names() -> list[str]:
    from .stages import ORDER
    return list(ORDER)


def sweep_dataset_path(path, stage: str, *, quick: bool = True, seed: int = 0, fresh: bool = False,
                       extremes: bool = True, progress=None) -> dict:
    """Open the dataset at ``path`` for appending and sweep ``stage`` on it (a background-job entry point);
    returns :func:`.sweep.sweep`'s result. The dataset must carry what the stage measures against (ground truth
    for ``photometric``, known groups for ``segment``)."""
    from ..store import open_dataset
    from .sweep import sweep
    with open_dataset(path, "a") as ds:
        return sweep(ds, stage, ds.material or Path(path).stem, quick=quick, seed=seed, fresh=fresh,
                     extremes=extremes, progress=progress)


def dataset_points(ds) -> dict:
    """``{stage: points}`` of the sweeps stored in a dataset (``trade-<stage>``, latest versions)."""
    from .sweep import stored_points
    out = {}
    for name in ds.derived_names():
        if name.startswith("trade-"):
            out[name[len("trade-"):]] = stored_points(ds, name[len("trade-"):])
    return out


def load_results(path) -> dict:
    """``{stage: points}`` from a bench results folder or file: ``points.jsonl`` (every point, as
    ``bench trade --out`` writes it) or a folder holding one."""
    from ..errors import InputError
    from .sweep import read_journal
    p = Path(path)
    if p.is_dir():
        p = p / "points.jsonl"
    if not p.exists():
        raise InputError(p, "a trade points file (points.jsonl from `btfstudio bench trade --out DIR`)", "no file")
    pts = read_journal(p)
    if not pts:
        raise InputError(p, "trade points (one JSON object per line with a 'key')", "none")
    out: dict = {}
    for q in pts:
        out.setdefault(q.get("stage", "?"), []).append(q)
    return out


def points_view(points, stage_name: str, preset: str | None = None) -> list[dict]:
    """The points the Trade panel plots: with ``preset`` the data points measured on it, else every setting
    averaged over the presets it was measured on (:func:`.fronts.aggregate`)."""
    from .fronts import aggregate
    from .sweep import get_stage
    stage = get_stage(stage_name)
    data = [p for p in points if p.get("input") == "data"]
    if preset:
        return [p for p in data if p.get("preset") == preset]
    return aggregate(data, stage)
