"""Content digests of a batch's products, to say whether two runs made the same bytes.

:func:`products_digest` hashes, for every material of a run, every file of its dataset folder (the
images, the write mask, every derived product), its parts and its renders:

* binary files (``.raw``, ``.npy``, ``.npz``, ``.png``) by their bytes (SHA-1);
* JSON files after removing what records *when* and *where* rather than *what*: time stamps
  (``created``, ``time``), durations (``*seconds*``), the dataset's random ``id``, the on-disk size of a
  model folder (``model_bytes``, ``compression``, ``bytes``: they include the length of ``meta.json``,
  which holds the durations), and the work folder's path (replaced by ``<workdir>``). Everything
  else (parameters, attributes, MAE, flags, provenance steps and their parameters) must be equal.

Hidden folders (``.segment_cache``, ``.partial-model-*``), the journal and the run reports are left
out: they record the run, not its products.
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

_BINARY = (".raw", ".npy", ".npz", ".png", ".exr")
_VOLATILE = {"created", "time", "id", "model_bytes", "compression", "bytes", "fit_seconds", "seconds_features",
             "seconds_clustering", "seconds", "software"}


def _clean(obj, workdir: str):
    if isinstance(obj, dict):
        return {k: _clean(v, workdir) for k, v in obj.items() if k not in _VOLATILE and "seconds" not in k}
    if isinstance(obj, list):
        return [_clean(v, workdir) for v in obj]
    if isinstance(obj, str) and workdir:
        return obj.replace(workdir, "<workdir>")
    return obj


def file_digest(path: Path, workdir: str = "") -> str:
    p = Path(path)
    if p.suffix == ".json":
        try:
            obj = json.loads(p.read_text())
        except ValueError:
            return hashlib.sha1(p.read_bytes()).hexdigest()
        return hashlib.sha1(json.dumps(_clean(obj, workdir), sort_keys=True).encode()).hexdigest()
    h = hashlib.sha1()
    with open(p, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 22), b""):
            h.update(chunk)
    return h.hexdigest()


def tree_digest(root, workdir: str = "", skip_hidden: bool = True) -> dict:
    """{relative path: digest} of every file under ``root``."""
    root = Path(root)
    out = {}
    if not root.exists():
        return out
    for f in sorted(root.rglob("*")):
        if not f.is_file():
            continue
        rel = f.relative_to(root)
        if skip_hidden and any(part.startswith(".") for part in rel.parts):
            continue
        if rel.parts[0] in ("journal",) or f.suffix in (".claim", ".tmp"):
            continue
        out[str(rel)] = file_digest(f, workdir)
    return out


def products_digest(report: dict) -> dict:
    """{material: {relative path: digest}} for the datasets, parts and renders of a run's report."""
    workdir = str(Path(report["workdir"]).resolve())
    out = {}
    for name, m in report["materials"].items():
        d = {}
        ds = m.get("dataset")
        if ds:
            d.update({f"dataset/{k}": v for k, v in tree_digest(ds, workdir).items()})
        root = Path(workdir) / name
        for sub in ("parts", "renders"):
            d.update({f"{sub}/{k}": v for k, v in tree_digest(root / sub, workdir).items()})
        out[name] = d
    return out


def compare(a: dict, b: dict) -> dict:
    """Where two :func:`products_digest` results differ: ``identical``, ``files`` compared, and the paths
    ``only_a``, ``only_b`` and ``different`` (at most 20 of each)."""
    only_a, only_b, diff, n = [], [], [], 0
    for m in sorted(set(a) | set(b)):
        da, db = a.get(m, {}), b.get(m, {})
        for k in sorted(set(da) | set(db)):
            n += 1
            if k not in db:
                only_a.append(f"{m}/{k}")
            elif k not in da:
                only_b.append(f"{m}/{k}")
            elif da[k] != db[k]:
                diff.append(f"{m}/{k}")
    return {"identical": not (only_a or only_b or diff), "files": n, "only_a": only_a[:20], "only_b": only_b[:20],
            "different": diff[:20], "n_different": len(diff) + len(only_a) + len(only_b)}
