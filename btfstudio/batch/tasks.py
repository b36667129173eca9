"""Batch tasks: small, idempotent units of work, each writing one part atomically.

A task is a :class:`TaskSpec` (plain data, pickled to a dask worker or run in process) naming a
function of :data:`TASKS`, its arguments and its **part**: the one file it writes, atomically (temp
name then rename), when it has finished. The part's existence is the task's completion:

* a task whose part exists is never run again (:func:`execute` checks it on the worker too, so a task
  that a restarted client submits again, or that dask reschedules after it finished, returns at once);
* a task run again after a crash writes the same bytes: parts hold only results (no times, hosts or
  process ids; ``.npz`` parts through :func:`btfstudio.core.atomic.write_npz`);
* tasks that fill images of a dataset (simulation by view, rectification by frame range) write only
  their own images' bytes (store mode 'p': disjoint byte ranges, never the write mask or
  ``btf.json``), and their part records what they wrote; the stage's last task marks them.

Every run of a task is recorded in the **task journal** ``WORKDIR/journal/<host>-<pid>.jsonl`` (one
file per process: no two writers share a file, on one machine or many): a ``start`` line, then ``done``
(with seconds, peak resident memory growth, bytes read and written) or ``error``; a task found done
writes ``skip``. :func:`journal_counts` counts them, which is how "no finished task runs twice" is
checked after a client or worker was killed.

What a task reads is stated by its ``bytes_read`` (the dataset bytes it touched).
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import os
import socket
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core import atomic
from ..core.errors import BTFStudioError, DatasetError, InputError


@dataclass(frozen=True)
class TaskSpec:
    """One task: ``fn`` (a name in :data:`TASKS`) applied to ``args``, completing by writing ``part``."""

    id: str                 # "<material>/<stage>/<key>": also the dask key
    material: str
    stage: str              # the plan's stage column ('source', 'segment', 'plm', ...)
    key: str
    fn: str
    args: dict = field(default_factory=dict)
    part: str = ""
    workdir: str = ""
    threads: int = 0        # numba/BLAS threads (0: leave as they are)

    @property
    def part_path(self) -> Path:
        return Path(self.part)

    @property
    def done(self) -> bool:
        return Path(self.part).exists()


# --------------------------------------------------------------------------- journal
_JOURNAL_LOCK = threading.Lock()


def journal_file(workdir) -> Path:
    return Path(workdir) / "journal" / f"{socket.gethostname()}-{os.getpid()}.jsonl"


def journal(workdir, event: str, task: str, **info) -> None:
    """Append one event line to this process's journal file (flushed and fsynced: it must survive a
    SIGKILL of the process right after)."""
    f = journal_file(workdir)
    f.parent.mkdir(parents=True, exist_ok=True)
    line = json.dumps({"event": event, "task": task, "time": time.time(), "pid": os.getpid(),
                       "host": socket.gethostname(), **info}, default=atomic.json_default) + "\n"
    with _JOURNAL_LOCK:
        with open(f, "a", encoding="utf-8") as fh:
            fh.write(line)
            fh.flush()
            os.fsync(fh.fileno())


def read_journal(workdir) -> list[dict]:
    """All journal events of a work folder (a torn last line of a killed process is skipped)."""
    out = []
    d = Path(workdir) / "journal"
    if not d.is_dir():
        return out
    for f in sorted(d.glob("*.jsonl")):
        for line in f.read_text(encoding="utf-8", errors="replace").splitlines():
            try:
                out.append(json.loads(line))
            except ValueError:
                continue
    out.sort(key=lambda e: e.get("time", 0))
    return out


def journal_counts(workdir) -> dict:
    """Per task id: how many times it started, finished (``done``), failed and was found done (``skip``)."""
    counts: dict = {}
    for e in read_journal(workdir):
        c = counts.setdefault(e["task"], {"start": 0, "done": 0, "error": 0, "skip": 0})
        if e["event"] in c:
            c[e["event"]] += 1
    return counts


# --------------------------------------------------------------------------- threads and memory
_BLAS_LIMIT: list = []      # [threadpool_limits object, n]: the process-wide BLAS/OpenMP limit in force


@contextlib.contextmanager
def thread_limits(n: int):
    """Numba threads limited to ``n`` for the duration (numba's setting is per thread), and BLAS/OpenMP
    threads limited to ``n`` for the process from now on (set once per value: threadpoolctl's
    inspection of the loaded libraries costs milliseconds). ``n`` 0: both unchanged."""
    if not n:
        yield
        return
    import numba
    if not _BLAS_LIMIT or _BLAS_LIMIT[1] != int(n):
        from threadpoolctl import threadpool_limits
        _BLAS_LIMIT[:] = [threadpool_limits(limits=int(n)), int(n)]
    old = numba.get_num_threads()
    numba.set_num_threads(max(1, min(int(n), numba.config.NUMBA_NUM_THREADS)))
    try:
        yield
    finally:
        numba.set_num_threads(old)


class _PeakRSS:
    """Peak resident-memory growth of this process while the block runs (sampled every 20 ms)."""

    def __init__(self, interval: float = 0.02):
        self.interval = interval
        self.peak = 0
        self._stop = threading.Event()

    def _rss(self) -> int:
        try:
            import psutil
            return psutil.Process().memory_info().rss
        except Exception:
            return 0

    def __enter__(self):
        self.base = self._rss()
        self.peak = self.base
        self._t = threading.Thread(target=self._run, daemon=True, name="batch-rss")
        self._t.start()
        return self

    def _run(self):
        while not self._stop.wait(self.interval):
            self.peak = max(self.peak, self._rss())

    def __exit__(self, *exc):
        self._stop.set()
        self._t.join()
        self.peak = max(self.peak, self._rss())

    @property
    def growth_mb(self) -> float:
        return max(0, self.peak - self.base) / 2**20


def execute(spec: TaskSpec) -> dict:
    """Run one task (on a worker or in process) unless its part exists; returns a small summary.

    The summary: ``id``, ``status`` ('ran' or 'done-before'), ``seconds``, ``peak_rss_growth_mb``,
    ``bytes_read``, ``bytes_written``, ``host``, ``pid``. Errors propagate (a
    :class:`~btfstudio.core.errors.BTFStudioError` names the file at fault) after an ``error`` line is
    journalled.
    """
    base = {"id": spec.id, "host": socket.gethostname(), "pid": os.getpid()}
    if spec.done:
        journal(spec.workdir, "skip", spec.id)
        return {**base, "status": "done-before", "seconds": 0.0}
    fn = TASKS.get(spec.fn)
    if fn is None:
        raise InputError(spec.id, f"a task function among {', '.join(sorted(TASKS))}", repr(spec.fn))
    journal(spec.workdir, "start", spec.id)
    t0 = time.perf_counter()
    try:
        with thread_limits(spec.threads), _PeakRSS() as mem:
            info = fn(spec, **spec.args) or {}
    except BaseException as exc:
        journal(spec.workdir, "error", spec.id, error=f"{type(exc).__name__}: {exc}")
        raise
    if not spec.done:
        raise RuntimeError(f"task {spec.id} finished without writing its part {spec.part}")
    out = {**base, "status": "ran", "seconds": time.perf_counter() - t0, "peak_rss_growth_mb": mem.growth_mb,
           "bytes_read": int(info.get("bytes_read", 0)), "bytes_written": int(info.get("bytes_written", 0))}
    journal(spec.workdir, "done", spec.id, seconds=out["seconds"], peak_rss_growth_mb=out["peak_rss_growth_mb"],
            bytes_read=out["bytes_read"], bytes_written=out["bytes_written"])
    return out


# --------------------------------------------------------------------------- parts
def write_json_part(spec: TaskSpec, obj: dict) -> None:
    atomic.write_json(spec.part_path, obj)


def write_npz_part(spec: TaskSpec, arrays: dict, meta: dict | None = None) -> None:
    arrays = dict(arrays)
    if meta is not None:
        arrays["_meta"] = np.array(json.dumps(meta, sort_keys=True, default=atomic.json_default))
    atomic.write_npz(spec.part_path, arrays)


def read_part(path) -> dict:
    """A part's content: a JSON part as a dict; an ``.npz`` part as a dict of arrays, with its
    ``_meta`` JSON (if any) decoded under ``"meta"``."""
    p = Path(path)
    if not p.exists():
        raise DatasetError(p, "a finished batch part", "no such file")
    if p.suffix == ".json":
        return json.loads(p.read_text())
    with np.load(p, allow_pickle=False) as z:
        out = {k: z[k] for k in z.files}
    if "_meta" in out:
        out["meta"] = json.loads(str(out.pop("_meta")))
    return out


def save_once(spec: TaskSpec, ds, product: str, save) -> object:
    """Call ``save()`` (which stores a new version of the derived ``product`` of ``ds``) at most once for
    this task, and return that version (:class:`~btfstudio.core.store.Derived`).

    The version number is claimed in ``<part>.claim`` before saving; a rerun after a crash between the
    store and the part finds the claimed version and reuses it instead of storing a duplicate."""
    claim = Path(spec.part + ".claim")
    if claim.exists():
        try:
            v = int(claim.read_text().strip())
        except ValueError:
            v = None
        if v is not None and v in ds.derived_versions(product):
            return ds.load_derived(product, v)
    versions = ds.derived_versions(product)
    atomic.write_text(claim, str(versions[-1] + 1 if versions else 1))
    save()
    return ds.load_derived(product)


def _field_sha1(a) -> str:
    return hashlib.sha1(np.ascontiguousarray(a).tobytes()).hexdigest()


# --------------------------------------------------------------------------- source tasks
def simulate_setup(spec, *, dataset, preset, size, views, lights, seed, options):
    """Create the dataset of a virtual material and its ground truth (or reopen an unfinished one)."""
    from ..core.materials.simulate import open_simulation
    opts = {k: v for k, v in options.items() if k != "dtype"}
    ds, mat, vs, ls = open_simulation(preset, size, views, lights, dataset, seed,
                                      dtype=options.get("dtype", "float32"), **opts)
    ds.close()
    write_json_part(spec, {"dataset": dataset, "views": len(vs), "lights": len(ls), "size": int(mat.size)})
    return {"bytes_written": ds.file_bytes}


_MATERIALS: dict = {}


def _material(preset, size, seed):
    """The virtual material, made once per process (a worker renders many views of the same material;
    making it costs more than rendering a view of 81 lights at 64²). The last four are kept."""
    from ..core.materials import make_material
    key = (preset, int(size), int(seed))
    if key not in _MATERIALS:
        while len(_MATERIALS) >= 4:
            _MATERIALS.pop(next(iter(_MATERIALS)))
        _MATERIALS[key] = make_material(preset, size, seed)
    return _MATERIALS[key]


def simulate_view(spec, *, dataset, preset, size, views, lights, seed, options, view):
    """Render all lights of one view and write them as the view's block (one pwrite)."""
    from ..core.materials.simulate import render_view
    from ..core.store import open_dataset
    mat = _material(preset, size, seed)
    opts = {k: v for k, v in options.items() if k != "dtype"}
    field_ = render_view(mat, views, lights, view, **opts)
    ds = open_dataset(dataset, "p")
    try:
        ds.write_reflectance_field(view, field_)
    finally:
        ds.close()
    write_json_part(spec, {"view": view, "images": int(len(field_)), "sha1": _field_sha1(field_.astype(ds.dtype))})
    return {"bytes_written": ds._view_bytes}


def mark_dataset(spec, *, dataset, provenance=None):
    """Mark every image of the dataset written (after the view or frame tasks wrote their bytes)."""
    from ..core.store import open_dataset, provenance_step
    with open_dataset(dataset, "a") as ds:
        ds.mark_written(np.ones((ds.n_views, ds.n_lights), bool))
        if provenance:
            ds.add_provenance(provenance_step(provenance, {"tasks": "batch"}))
        n = int(ds.written.sum())
    write_json_part(spec, {"dataset": dataset, "written": n})
    return {}


def check_dataset(spec, *, dataset):
    """Open an existing dataset and check it is whole (the first stage of a dataset source)."""
    from ..core.store import open_dataset
    ds = open_dataset(dataset)
    if not ds.complete:
        missing = int(ds.written.size - ds.written.sum())
        raise DatasetError(ds.path, "a complete dataset (every image written)", f"{missing} image(s) missing")
    raw = ds.path / "images.raw"
    with open(raw, "rb") as fh:   # readable to its end (a truncated or unreadable file fails here)
        fh.seek(max(0, ds.file_bytes - 1))
        if len(fh.read(1)) != 1:
            raise DatasetError(raw, f"{ds.file_bytes} readable bytes", "a short file")
    write_json_part(spec, {"dataset": str(ds.path), "views": ds.n_views, "lights": ds.n_lights,
                           "height": ds.height, "width": ds.width})
    return {"bytes_read": 1}


def import_source(spec, *, src, dataset, format=None, options=None):
    """Import an exchange-format source (UTIA folder, UBO2003 zip, UBO2014 file) into a dataset."""
    from ..core import formats
    kind = format or formats.detect(src)
    if kind is None:
        raise InputError(src, "a UTIA folder, UBO2003 zip or UBO2014 .btf file", "no format detected")
    res = formats.import_dataset(kind, src, dataset, **(options or {}))
    write_json_part(spec, {"dataset": dataset, "format": kind, "views": res.get("views"),
                           "lights": res.get("lights")})
    return {"bytes_written": int(res.get("bytes", 0) or 0)}


# --------------------------------------------------------------------------- rectification
def _rectify_setup(options):
    from ..core.rectify.options import RectifyParams
    rp = {k: options[k] for k in RectifyParams.__dataclass_fields__ if k in options}
    return RectifyParams(**rp).check()


def rectify_plan(spec, *, session, dataset, options):
    """Create the dataset, list the frames to rectify (latest per slot) and find the orientation
    reference (the first good frame: it defines the dataset's orientation for marker-less frames)."""
    from ..core.geometry import sampling
    from ..core.rectify.batch import _orientation_thumb, _session_samplings, prepare_rectification, rectify_record
    from ..core.rectify.sim import read_journal as read_session
    params = _rectify_setup(options)
    records = [r for r in read_session(session) if isinstance(r, dict) and "file" in r]
    views = sampling(options["views"]) if options.get("views") else None
    lights = sampling(options["lights"]) if options.get("lights") else None
    if views is None or lights is None:
        v2, l2 = _session_samplings(Path(session))
        views, lights = views or v2, lights or l2
    ds, hspec, state, todo, unplaced, skipped = prepare_rectification(
        records, session, dataset, params=params, views=views, lights=lights,
        material=options.get("material", ""), normalise_exposure=options.get("normalise_exposure", True),
        dtype=options.get("dtype", "float32"), direction_tol_deg=options.get("direction_tol_deg", 1.0),
        colour=options.get("colour", "wb"))
    ds.close()
    flat, dark = _flat_dark(options)
    lens = _lens(options, session)
    reference, ref_pos = None, len(todo)
    ref_file = Path(dataset) / "rectify_reference.npy"
    if ref_file.exists():
        reference, ref_pos = np.load(ref_file), -1
    else:
        for i, ((v, l), rec, key) in enumerate(todo):
            entry, image, res, _ = rectify_record(rec, session, (v, l), key, params=params, spec=hspec, flat=flat,
                                                  dark=dark, demosaic=options.get("demosaic", "bilinear"),
                                                  colour=options.get("colour", "wb"),
                                                  normalise_exposure=options.get("normalise_exposure", True),
                                                  lens=lens)
            if res is not None and res.ok:
                reference, ref_pos = _orientation_thumb(res.image), i
                break
    meta = {"todo": [[v, l, rec, key] for (v, l), rec, key in todo], "unplaced": unplaced, "skipped": skipped,
            "reference_position": ref_pos, "holder": hspec.to_dict()}
    arrays = {} if reference is None else {"reference": reference}
    write_npz_part(spec, arrays, meta)
    return {}


def _lens(options, session):
    from ..core.rectify.batch import resolve_lens
    lens = options.get("lens", "session")
    return resolve_lens(None if lens == "none" else lens, session)


def _flat_dark(options):
    from ..core.rectify.raw import decode_frame, load_flat_field
    demosaic, colour = options.get("demosaic", "bilinear"), options.get("colour", "wb")
    flat = load_flat_field(options["flat"], demosaic=demosaic, colour=colour) if options.get("flat") else None
    dark = decode_frame(options["dark"], demosaic=demosaic, colour=colour).image if options.get("dark") else None
    return flat, dark


def rectify_frames(spec, *, session, dataset, options, plan_part, start, stop):
    """Rectify frames [start, stop) of the plan's list; write their images (mode 'p') and their entries."""
    from ..core.rectify.batch import rectify_record
    from ..core.rectify.holder import HolderSpec
    from ..core.store import open_dataset
    plan = read_part(plan_part)
    meta = plan["meta"]
    reference = plan.get("reference")
    ref_pos = int(meta["reference_position"])
    params = _rectify_setup(options)
    hspec = HolderSpec.from_dict(meta["holder"])
    flat, dark = _flat_dark(options)
    lens = _lens(options, session)
    entries, read = [], 0
    ds = open_dataset(dataset, "p")
    try:
        for i in range(start, stop):
            v, l, rec, key = meta["todo"][i]
            read += int(key.get("size") or 0)
            entry, image, res, _ = rectify_record(
                rec, session, (v, l), key, params=params, spec=hspec, flat=flat, dark=dark,
                demosaic=options.get("demosaic", "bilinear"), colour=options.get("colour", "wb"),
                normalise_exposure=options.get("normalise_exposure", True),
                reference=reference if i > ref_pos else None,
                orientation_margin=options.get("orientation_margin", 0.05), lens=lens)
            if image is not None:
                ds.write_image(v, l, image)
            entry.get("stats", {}).pop("seconds", None)    # the part holds results only (the journal has times)
            entries.append(entry)
    finally:
        ds.close()
    write_json_part(spec, {"start": start, "stop": stop, "entries": entries})
    return {"bytes_read": read, "bytes_written": sum(e.get("ok", False) for e in entries) * ds.image_bytes}


def rectify_finish(spec, *, session, dataset, options, plan_part, frame_parts):
    """Enter every frame into the state, mark the written images, store the ``rectification`` product."""
    from ..core.rectify.batch import STATE_FILE, finish_rectification, record_entry
    from ..core.rectify.holder import HolderSpec
    from ..core.store import open_dataset
    plan = read_part(plan_part)
    meta = plan["meta"]
    params = _rectify_setup(options)
    state_path = Path(dataset) / STATE_FILE
    state = {"frames": {}, "slots": {}}
    if state_path.exists():
        state = json.loads(state_path.read_text())
    with open_dataset(dataset, "a") as ds:
        mask = np.zeros((ds.n_views, ds.n_lights), bool)
        processed = 0
        for fp in frame_parts:
            part = read_part(fp)
            for (v, l, rec, key), entry in zip(meta["todo"][part["start"]:part["stop"]], part["entries"]):
                record_entry(state, rec, entry)
                if entry.get("ok"):
                    mask[v, l] = True
                processed += 1
        ds.mark_written(mask)
        atomic.write_json(state_path, state)
        ref_file = Path(dataset) / "rectify_reference.npy"
        if "reference" in plan and not ref_file.exists():
            atomic.write_npy(ref_file, plan["reference"])
        if processed:
            d = save_once(spec, ds, "rectification", lambda: finish_rectification(
                ds, state, meta["unplaced"], processed, session, params, HolderSpec.from_dict(meta["holder"]),
                _lens(options, session)))
            flagged = len(d.attrs.get("flagged", []))
        else:
            flagged = 0
        written = int(ds.written.sum())
        planned = int(ds.written.size)
    write_json_part(spec, {"written": written, "planned_slots": planned, "flagged": flagged, "processed": processed})
    return {}


# --------------------------------------------------------------------------- segmentation
def segment_scale(spec, *, dataset):
    """The exposure factor of the Lab conversion (reads up to 32 images)."""
    from ..core.segment import estimate_scale
    from ..core.store import open_dataset
    ds = open_dataset(dataset)
    write_json_part(spec, {"scale": float(estimate_scale(ds))})
    return {"bytes_read": min(32, ds.n_views * ds.n_lights) * ds.image_bytes}


def segment_block(spec, *, dataset, views, options, scale):
    """Features (Lab cumulative histograms, mean Lab, PCA window) of the images of a block of views."""
    from ..core.masks import resolve_mask
    from ..core.segment import DEFAULT_RANGES, feature_block
    from ..core.store import open_dataset
    ds = open_dataset(dataset)
    mask, _ = resolve_mask(ds, options.get("mask", "dataset"))
    arrays = feature_block(ds, views, bins=int(options["bins"]), ranges=options.get("ranges") or DEFAULT_RANGES,
                           window=options.get("window"), step=int(options["step"]), scale=float(scale),
                           pca_window=options.get("pca_window"), mask=mask)
    write_npz_part(spec, arrays)
    return {"bytes_read": len(views) * ds._view_bytes}


_SEGMENT_ONLY = ("clusters", "pca_window", "energy", "eigen_power", "auto_method", "k_min", "k_max", "max_size",
                 "variance_fraction", "seed", "n_init", "max_iter")


def _segment_options(options: dict):
    """The :class:`~btfstudio.core.segment.options.SegmentOptions` of the clustering from a segment stage's options."""
    from ..core.segment.options import SegmentOptions
    return SegmentOptions(**{k: options[k] for k in _SEGMENT_ONLY if k in options})


def segment_cluster(spec, *, dataset, options, scale, block_parts):
    """Stack the blocks' features, estimate D, cluster (K-means) and store the ``segmentation``."""
    from ..core.masks import resolve_mask
    from ..core.segment import DEFAULT_RANGES, features_from_blocks, segment_features
    from ..core.store import open_dataset
    with open_dataset(dataset, "a") as ds:
        mask, mask_source = resolve_mask(ds, options.get("mask", "dataset"))
        blocks = [read_part(p) for p in block_parts]
        df = features_from_blocks(blocks, (ds.n_views, ds.n_lights), (ds.height, ds.width),
                                  bins=int(options["bins"]), ranges=options.get("ranges") or DEFAULT_RANGES,
                                  window=options.get("window"), step=int(options["step"]), scale=float(scale),
                                  source=str(ds.path))
        d = save_once(spec, ds, "segmentation", lambda: segment_features(
            ds, df, _segment_options(options), save=True, mask_source=mask_source,
            mask_pixels=None if mask is None else int(mask.sum())))
    a = d.attrs
    write_json_part(spec, {"version": d.version, "path": str(d.path), "clusters": a.get("clusters"),
                           "clusters_pca": a.get("clusters_pca"), "clusters_split": a.get("clusters_split")})
    return {}


# --------------------------------------------------------------------------- reflectance fits
def _fit_settings(settings):
    return {k: v for k, v in settings.items() if k != "mask"}


def fit_view_task(spec, *, dataset, kind, settings, view):
    """Fit one reflectance field (LM, PLM or PLM-C); the part holds the view's arrays and MAE curves."""
    from ..core.masks import resolve_mask
    from ..core.models.reflectance.fitting import fit_dataset_view
    from ..core.store import open_dataset
    ds = open_dataset(dataset)
    mask, _ = resolve_mask(ds, settings.get("mask", "dataset"))
    res = fit_dataset_view(ds, view, kind, _fit_settings(settings), mask)
    res.pop("lm_seconds", None)            # the one entry that depends on the machine
    write_npz_part(spec, res)
    return {"bytes_read": ds._view_bytes}


def fit_save(spec, *, dataset, kind, settings, views, view_parts):
    """Stack the views' parts into the model and store it as a new version of ``model-<kind>``."""
    from ..core.masks import resolve_mask
    from ..core.models.reflectance.fitting import assemble_model
    from ..core.store import open_dataset
    per_view = {int(v): read_part(p) for v, p in zip(views, view_parts)}
    with open_dataset(dataset, "a") as ds:
        mask, mask_source = resolve_mask(ds, settings.get("mask", "dataset"))
        d = save_once(spec, ds, f"model-{kind}", lambda: assemble_model(
            ds, kind, [int(v) for v in views], per_view, _fit_settings(settings), save=True, mask=mask,
            mask_source=mask_source))
    write_json_part(spec, {"path": str(d.path), "version": d.version, "mae": d.attrs["mae"],
                           "mae_lm": d.attrs["mae_lm"]})
    return {}


# --------------------------------------------------------------------------- MRF
def _mrf_kind(options):
    return options.get("kinds") or options["kind"]


def _mrf_options(options: dict):
    """The :class:`~btfstudio.core.models.mrf.options.MRFOptions` of an mrf stage's options (lists as tuples)."""
    from dataclasses import fields
    from ..core.models.mrf.options import MRFOptions
    return MRFOptions(**{f.name: tuple(options[f.name]) if isinstance(options[f.name], list) else options[f.name]
                         for f in fields(MRFOptions) if f.name in options})


def mrf_prepare(spec, *, dataset, options):
    """Segmentation (made when the dataset has none), range map (estimated when none) and its tiles."""
    from ..core.models.mrf.model import prepare_btf_model
    from ..core.store import open_dataset
    with open_dataset(dataset, "a") as ds:
        prep = prepare_btf_model(ds, _mrf_kind(options), options=_mrf_options(options))
    arrays = {"representatives": prep["representatives"]}
    if prep["tile"] is not None:
        arrays["tile"] = prep["tile"]
    write_npz_part(spec, arrays, {"kinds": prep["kinds"], "segmentation_version": prep["segmentation_version"],
                                  "range": prep["range"]})
    return {}


def _prep_from_part(part) -> dict:
    m = part["meta"]
    return {"kinds": m["kinds"], "representatives": part["representatives"],
            "segmentation_version": m["segmentation_version"], "tile": part.get("tile"), "range": m["range"]}


def mrf_subspace(spec, *, dataset, options, prep_part, subspace):
    """Fit the MRF model of one subspace to its representative image."""
    from ..core.models.mrf.model import fit_btf_subspace
    from ..core.store import open_dataset
    ds = open_dataset(dataset)
    prep = _prep_from_part(read_part(prep_part))
    s = fit_btf_subspace(ds, prep, subspace, options=_mrf_options(options))
    arrays = {"pack": s.pack()}
    if s.tiles is not None:
        arrays["tiles"] = s.tiles
    write_npz_part(spec, arrays, {"notes": list(s.notes), "fallback": s.fallback, "structure": s.structure})
    return {"bytes_read": ds.image_bytes}


def mrf_save(spec, *, dataset, options, prep_part, subspace_parts):
    """Assemble the subspace models with the cluster index and range tiles; store ``model-<kind>``."""
    from ..core.models.mrf.model import assemble_btf_model
    from ..core.models.mrf.subspace import SubspaceModel
    from ..core.store import open_dataset
    prep = _prep_from_part(read_part(prep_part))
    subs = []
    for p in subspace_parts:
        part = read_part(p)
        s = SubspaceModel.unpack(part["pack"], part.get("tiles"))
        meta = part["meta"]
        s.notes = list(meta["notes"])
        s.fallback = meta.get("fallback", "")
        s.structure = meta.get("structure") or {}
        subs.append(s)
    kinds = prep["kinds"]
    product = f"model-{kinds[0] if len(set(kinds)) == 1 else 'mrf'}"
    with open_dataset(dataset, "a") as ds:
        d = save_once(spec, ds, product, lambda: assemble_btf_model(ds, prep, subs, options=_mrf_options(options),
                                                                    save=True))
    write_json_part(spec, {"path": str(d.path), "version": d.version, "kind": d.attrs["kind"],
                           "subspaces": d.attrs["subspaces"]})
    return {}


# --------------------------------------------------------------------------- renders
def render_frame(spec, *, model_dir, frame, size, seed, tiles, exposure, png):
    """Render one frame (θv, φv, θl, φl) of a stored model: a PNG beside the part (linear float32 .npy)."""
    from ..core import imageio
    from ..core.models.registry import kind_of_meta
    meta = json.loads((Path(model_dir) / "meta.json").read_text())
    k = kind_of_meta(meta)
    if k is None:
        raise InputError(model_dir, "a model of a registered kind", repr(meta.get("attrs", {}).get("kind")))
    tv, pv, tl, pl = (float(x) for x in frame)
    img = np.asarray(k.load(model_dir).render(tl, pl, tv, pv, size=size, tiles=int(tiles), seed=int(seed)),
                     np.float32)
    Path(png).parent.mkdir(parents=True, exist_ok=True)
    imageio.write_png_srgb(png, img, exposure=float(exposure))
    atomic.write_npy(spec.part_path, img)
    return {"bytes_written": img.nbytes}


#: Task functions by name (what a TaskSpec's ``fn`` may be).
TASKS = {f.__name__: f for f in (simulate_setup, simulate_view, mark_dataset, check_dataset, import_source,
                                 rectify_plan, rectify_frames, rectify_finish, segment_scale, segment_block,
                                 segment_cluster, fit_view_task, fit_save, mrf_prepare, mrf_subspace, mrf_save,
                                 render_frame)}


def error_text(exc: BaseException) -> str:
    """A task error as one line: our errors as they are (they name the file), others with their type."""
    if isinstance(exc, BTFStudioError):
        return f"{type(exc).__name__}: {exc}"
    return f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
