"""``btfstudio info MODEL``: describes stored model folders of any registered kind.

:mod:`btfstudio.commands.info` lists :func:`is_model_folder` / :func:`describe_model` among its describers,
for model version folders (``DATASET/derived/model-KIND/NNN``) and product folders (``DATASET/derived/model-KIND``). The kind is
read from ``meta.json`` and looked up in :mod:`btfstudio.core.models.registry`; the description is
the kind's loaded model ``info()`` (when it has one) plus the size on disk.
"""
from __future__ import annotations

import json
from pathlib import Path

__all__ = ["is_model_folder", "describe_model"]


def _version_dir(path) -> Path | None:
    p = Path(path)
    if (p / "meta.json").exists():
        return p
    if p.is_dir():
        versions = sorted(q for q in p.iterdir() if q.is_dir() and q.name.isdigit() and (q / "meta.json").exists())
        if versions:
            return versions[-1]
    return None


def _meta(d: Path) -> dict | None:
    try:
        return json.loads((d / "meta.json").read_text())
    except (OSError, ValueError):
        return None


def is_model_folder(path) -> bool:
    from .registry import kind_of_meta
    d = _version_dir(path)
    if d is None:
        return False
    meta = _meta(d)
    return meta is not None and kind_of_meta(meta) is not None


def describe_model(path) -> dict:
    from .registry import kind_of_meta
    from .reflectance.evaluate import disk_bytes
    d = _version_dir(path)
    meta = _meta(d)
    k = kind_of_meta(meta)
    info = {"path": str(d), "kind": k.name, "version": meta.get("version"), "created": meta.get("created"),
            "dataset": meta.get("dataset", {}).get("path"), "bytes": disk_bytes(d)}
    model = k.load(d)
    if hasattr(model, "info"):
        for key, v in model.info().items():
            info.setdefault(key, v)
    raw = meta.get("attrs", {}).get("raw_bytes")
    if raw:
        info["compression"] = raw / max(info["bytes"], 1)
    return info

