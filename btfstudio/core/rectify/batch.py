"""Batch rectification of a capture session into a BTF dataset, incremental and resumable.

Input: frame records (dicts with ``index``, ``theta_v``, ``phi_v``, ``theta_l``, ``phi_l``, ``file``
relative to the session folder; optional ``exposure_s``, ``gain``/``iso``, ``nominal_homography``), as
yielded by :func:`btfstudio.core.rectify.session.open_session` (path)``.frames()`` or read from a folder's
``journal.jsonl`` (:func:`btfstudio.core.rectify.sim.read_journal`). A record's ``truth`` is never used.

For each (view, light) slot the *latest* record wins (a re-taken frame replaces a flagged one). A frame is
decoded (:mod:`btfstudio.core.rectify.raw`), rectified (:func:`btfstudio.core.rectify.frame.rectify_frame`), divided by
``exposure_s * gain`` (values proportional to radiance) and written into its slot. A flagged frame is
never written; its slot stays empty (or keeps an earlier good frame) and it is listed.

Marker-less frames: the holder's dark frame is a square, so the Hough method alone cannot tell its four
rotations apart. A frame's orientation comes from the record's ``nominal_homography`` (the rig model of
the commanded pose; checked against the reference frame below); without one, it is resolved by correlating the four rotations of
the rectified image with the session's first rectified frame (``DATASET/rectify_reference.npy``, which
defines the dataset's orientation), and a frame whose best rotation is not clearly best is flagged
``orientation``.

State: ``DATASET/rectify_state.json`` (rewritten atomically every few frames) remembers every processed
record (file, size, mtime, result), so a second run, or a run during a capture (``follow``), processes
only new or changed frames. At the end of a run a derived product ``rectification`` stores the
homographies, residuals, flags and registration estimates per slot.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from .. import atomic
from ..errors import Cancelled, DatasetError, InputError
from ..geometry import Sampling, angular_distance, sph_to_vec_deg
from .holder import HolderSpec
from .raw import decode_frame, load_flat_field, normalise
from .frame import FLAG_NAMES, RectifyParams, rectify_frame
from ..store import create_dataset, is_dataset, open_dataset, provenance_step

__all__ = ["rectify_session", "rectify_records", "samplings_from_records", "session_records", "frame_overview",
           "inspect_frame", "STATE_FILE"]

STATE_FILE = "rectify_state.json"

#: The dataset's ``colour_space`` for each ``colour`` choice: linear camera RGB, as decoded (``raw``: the CFA
#: filters' responses) or multiplied by the as-shot white balance (``wb``); never a calibrated sRGB.
COLOUR_SPACES = {"raw": "linear-camera-raw", "wb": "linear-camera-wb"}


def samplings_from_records(records) -> tuple[Sampling, Sampling]:
    """View and light samplings made of the distinct directions found in the records (journal order)."""
    def uniq(key_t, key_p):
        seen, out = set(), []
        for r in records:
            k = (round(float(r[key_t]), 4), round(float(r[key_p]) % 360.0, 4))
            if k[0] == 0:
                k = (0.0, 0.0)
            if k not in seen:
                seen.add(k)
                out.append(k)
        return np.array(out, float).reshape(-1, 2)
    return Sampling.from_angles("views", uniq("theta_v", "phi_v")), Sampling.from_angles("lights", uniq("theta_l", "phi_l"))


def _slot(sampling: Sampling, theta, phi, tol_deg: float):
    i = int(sampling.nearest(theta, phi))
    d = float(np.degrees(angular_distance(sampling.vectors[i], sph_to_vec_deg(theta, phi))))
    return (i if d <= tol_deg else None), d


def _record_key(rec, root: Path) -> dict:
    f = root / rec["file"]
    try:
        st = f.stat()
        return {"file": rec["file"], "size": st.st_size, "mtime_ns": st.st_mtime_ns}
    except OSError:
        return {"file": rec["file"], "size": None, "mtime_ns": None}


def rectify_records(records, root, out, *, params: RectifyParams = RectifyParams(), spec: HolderSpec | None = None,
                    views: Sampling | None = None, lights: Sampling | None = None, material: str = "",
                    flat=None, dark=None, normalise_exposure: bool = True, demosaic: str = "bilinear",
                    colour: str = "wb", direction_tol_deg: float = 1.0, dtype: str = "float32",
                    keep_images: int = 0, progress=None, save_every: int = 8,
                    orientation_margin: float = 0.05, lens="session") -> dict:
    """Rectify frame records into the dataset ``out`` (created, or opened to continue).

    Parameters
    ----------
    records : iterable of dict
        Frame records (see the module docstring), in journal order.
    root : path-like
        The session folder (record ``file`` paths are relative to it).
    out : path-like
        Dataset folder. Created with ``views`` x ``lights`` (default: the directions in the records) at
        ``params.size``; an existing dataset is continued (its size and samplings must fit).
    params : RectifyParams
    spec : HolderSpec, optional
        Default: the ``holder`` in ``session.json`` (top level, ``camera`` or ``sim``), else
        :class:`HolderSpec` ().
    flat, dark : path or array, optional
        Flat-field and dark frames applied in raw space.
    normalise_exposure : bool
        Divide each rectified image by its exposure time x gain.
    demosaic, colour : see :func:`btfstudio.core.rectify.raw.read_raw`.
    direction_tol_deg : float
        A record's directions must be this close to a dataset direction.
    orientation_margin : float
        Marker-less frames without a homography hint: the holder's four-fold symmetry is resolved by
        correlating the four rotations with the first rectified frame; the best must beat the second by
        this much (normalised cross-correlation), else the frame is flagged ``orientation``.
    keep_images : int
        Return this many (raw, rectified) previews per status in the summary (for reports and the GUI).
    lens : LensModel, path, 'session' or None
        Lens distortion undone before the homography (:mod:`btfstudio.core.rectify.lens`): a model, a rig
        TOML/JSON file with a ``[lens]`` table, or 'session' (default): the ``[lens]`` table of the session's
        ``rig.toml`` when it has one. None: no undistortion.
    progress : Progress, optional

    Returns
    -------
    dict
        ``frames`` (records seen), ``processed`` (this run), ``skipped`` (unchanged since a previous run),
        ``written``, ``flagged`` (list of ``{index, file, view, light, flags}``), ``stats`` (error
        statistics over written frames), ``dataset``, ``state``.
    """
    root = Path(root)
    out = Path(out)
    records = [r for r in records if isinstance(r, dict) and "file" in r]
    ds, spec, state, todo, unplaced, skipped = prepare_rectification(
        records, root, out, params=params, spec=spec, views=views, lights=lights, material=material,
        normalise_exposure=normalise_exposure, dtype=dtype, direction_tol_deg=direction_tol_deg, colour=colour)
    state_path = out / STATE_FILE
    try:
        lens = resolve_lens(lens, root)
    except BaseException:
        ds.close()
        raise
    if flat is not None and not isinstance(flat, np.ndarray):
        flat = load_flat_field(flat, demosaic=demosaic, colour=colour)
    if dark is not None and not isinstance(dark, np.ndarray):
        dark = decode_frame(dark, demosaic=demosaic, colour=colour).image
    previews = {"ok": [], "flagged": []}
    reference = None
    ref_file = out / "rectify_reference.npy"
    if ref_file.exists():
        reference = np.load(ref_file)
    processed = 0
    t_start = time.perf_counter()
    try:
        for n, ((v, l), rec, k) in enumerate(todo):
            if progress is not None:
                progress.update(n, len(todo), f"frame {rec.get('index', '?')} (view {v}, light {l})")
            entry, image, res, img = rectify_record(rec, root, (v, l), k, params=params, spec=spec, flat=flat,
                                                    dark=dark, demosaic=demosaic, colour=colour,
                                                    normalise_exposure=normalise_exposure, reference=reference,
                                                    orientation_margin=orientation_margin, lens=lens)
            if image is not None:
                ds.write_image(v, l, image)
            if res is not None:
                if res.ok and reference is None:
                    reference = _orientation_thumb(res.image)
                if keep_images and len(previews["ok" if res.ok else "flagged"]) < keep_images:
                    previews["ok" if res.ok else "flagged"].append(
                        {"entry": entry, "raw": img, "rectified": res.image, "detection": res.detection})
            record_entry(state, rec, entry)
            processed += 1
            if processed % save_every == 0:
                ds.flush()
                atomic.write_json(state_path, state, durable=False)
    except Cancelled:
        ds.flush()
        atomic.write_json(state_path, state)
        ds.close()
        raise
    ds.flush()
    atomic.write_json(state_path, state)
    if reference is not None and not ref_file.exists():
        atomic.write_npy(ref_file, reference)
    if progress is not None:
        progress.update(len(todo), max(1, len(todo)), "done")

    summary = finish_rectification(ds, state, unplaced, processed, root, params, spec, lens)
    summary.update(frames=len(records), processed=processed, skipped=skipped,
                   seconds=time.perf_counter() - t_start, dataset=str(out), state=str(state_path))
    ds.close()
    if keep_images:
        summary["previews"] = previews
    return summary


def resolve_lens(lens, root):
    """The :class:`~.lens.LensModel` of a ``lens`` argument: a model, a rig TOML/JSON file with a ``[lens]``
    table, 'session' (the ``[lens]`` of the session's ``rig.toml`` when it has one) or None."""
    from .lens import LensModel, load_lens
    root = Path(root)
    if isinstance(lens, str) and lens == "session":
        return load_lens(root / "rig.toml") if (root / "rig.toml").exists() else None
    if lens is not None and not isinstance(lens, LensModel):
        src_lens = lens
        lens = load_lens(lens)
        if lens is None:
            raise InputError(src_lens, "a rig file with a [lens] table (btfstudio calibrate lens --rig)", "no [lens]")
    return lens


def prepare_rectification(records, root, out, *, params: RectifyParams, spec: HolderSpec | None = None,
                          views: Sampling | None = None, lights: Sampling | None = None, material: str = "",
                          normalise_exposure: bool = True, dtype: str = "float32",
                          direction_tol_deg: float = 1.0, colour: str = "wb"):
    """Open (or create) the dataset and work out what a run has to do.

    A new dataset records ``colour`` as its colour space (:data:`COLOUR_SPACES`) and, when ``material`` is
    empty, the session's material; continuing a dataset rectified in the other colour is refused.

    Returns ``(ds, spec, state, todo, unplaced, skipped)``: the dataset opened with mode 'a', the holder
    spec (from ``session.json`` when not given), the saved state, the frames to process as
    ``((view, light), record, key)`` in journal order (the latest record of each slot, new or changed
    since the state), the records outside the samplings, and the count of unchanged frames.
    """
    root = Path(root)
    out = Path(out)
    records = [r for r in records if isinstance(r, dict) and "file" in r]
    params.check()
    session_meta = {}
    sj = root / "session.json"
    if sj.exists():
        try:
            session_meta = json.loads(sj.read_text())
        except ValueError:
            session_meta = {}
    if spec is None:
        spec = HolderSpec()
        for d in (session_meta, session_meta.get("camera") or {}, session_meta.get("sim") or {}):
            if isinstance(d, dict) and isinstance(d.get("holder"), dict):
                spec = HolderSpec.from_dict(d["holder"])
                break
    if not material:   # the session knows what was measured
        sim = session_meta.get("sim") if isinstance(session_meta.get("sim"), dict) else {}
        material = str(session_meta.get("material") or sim.get("material") or "")

    # --- the dataset
    if is_dataset(out):
        ds = open_dataset(out, "a")
        if ds.height != params.size or ds.width != params.size:
            ds.close()
            raise DatasetError(out, f"a dataset of {params.size}x{params.size} px to continue",
                               f"{ds.height}x{ds.width}")
        want = COLOUR_SPACES.get(colour)
        if ds.colour_space in COLOUR_SPACES.values() and ds.colour_space != want and ds.written.any():
            have = ds.colour_space
            ds.close()
            raise DatasetError(out, f"a dataset in {want} (colour={colour!r}) to continue",
                               f"{have}: rectify with the colour it was started with, or into a new dataset")
    else:
        if views is None or lights is None:
            if not records:
                raise InputError(root, "at least one frame record to size the dataset", "an empty journal")
            v2, l2 = samplings_from_records(records)
            views = v2 if views is None else views
            lights = l2 if lights is None else lights
        ds = create_dataset(out, views, lights, params.size, params.size, dtype=dtype, material=material,
                            colour_space=COLOUR_SPACES.get(colour, "linear-rgb"),
                            units="relative radiance (raw / (exposure_s * gain))" if normalise_exposure
                            else "raw fraction of white level",
                            attrs={"rectification": {"holder": spec.to_dict(), "params": params.to_dict()}})
    state_path = out / STATE_FILE
    state = {"frames": {}, "slots": {}}
    if state_path.exists():
        try:
            state = json.loads(state_path.read_text())
        except ValueError:
            state = {"frames": {}, "slots": {}}
    state.setdefault("frames", {})
    state.setdefault("slots", {})

    # --- latest record per slot
    latest: dict = {}
    unplaced = []
    for rec in records:
        v, dv = _slot(ds.views, float(rec["theta_v"]), float(rec["phi_v"]), direction_tol_deg)
        l, dl = _slot(ds.lights, float(rec["theta_l"]), float(rec["phi_l"]), direction_tol_deg)
        if v is None or l is None:
            unplaced.append({"index": rec.get("index"), "file": rec["file"], "flags": ["not_in_sampling"],
                             "view": v, "light": l})
            continue
        latest[(v, l)] = rec
    todo = []
    skipped = 0
    for (v, l), rec in latest.items():
        k = _record_key(rec, root)
        prev = state["frames"].get(str(rec.get("index", rec["file"])))
        if prev is not None and prev.get("key") == k:
            skipped += 1
            continue
        todo.append(((v, l), rec, k))
    return ds, spec, state, todo, unplaced, skipped


def record_entry(state: dict, rec: dict, entry: dict) -> None:
    """Enter a processed frame into the rectification state (a flagged re-take does not replace a good
    earlier frame of its slot)."""
    v, l = entry["view"], entry["light"]
    state["frames"][str(rec.get("index", rec["file"]))] = entry
    slot = state["slots"].get(f"{v},{l}")
    if entry["ok"] or slot is None or not slot.get("ok"):
        state["slots"][f"{v},{l}"] = {kk: entry.get(kk) for kk in ("index", "file", "ok", "flags", "method", "H")}
    else:
        slot["later_flagged"] = {"index": entry["index"], "file": entry["file"], "flags": entry["flags"]}


def finish_rectification(ds, state: dict, unplaced: list, processed: int, root, params: RectifyParams,
                         spec: HolderSpec, lens=None) -> dict:
    """Summarise a run and, when it processed frames, store the ``rectification`` product (per-slot
    homographies, residuals, flags, the lens) and a provenance step. Returns the summary."""
    summary = _summarise(ds, state, unplaced)
    summary["lens"] = None if lens is None else {"source": lens.source, "rms_px": lens.to_dict()["rms_px"]}
    # derived product with the per-slot geometry and flags
    V, L = ds.n_views, ds.n_lights
    Hs = np.full((V, L, 3, 3), np.nan)
    resid = np.full((V, L), np.nan)
    reg = np.full((V, L), np.nan)
    flagbits = np.zeros((V, L), np.int32)
    for key, s in state["slots"].items():
        v, l = map(int, key.split(","))
        if s.get("H") is not None and s.get("ok"):
            Hs[v, l] = np.array(s["H"])
        fe = state["frames"].get(str(s.get("index")), {})
        st = fe.get("stats", {})
        resid[v, l] = st.get("residual_rmse_px", np.nan) if st.get("residual_rmse_px") is not None else np.nan
        reg[v, l] = st.get("registration_estimate_px", np.nan) if st.get("registration_estimate_px") is not None else np.nan
        for f in s.get("flags") or []:
            if f in FLAG_NAMES:
                flagbits[v, l] |= 1 << FLAG_NAMES.index(f)
            else:
                flagbits[v, l] |= 1 << len(FLAG_NAMES)
    if processed:
        summary["paths"] = {"rectification": None}
        d_rect = ds.save_derived("rectification", {"homography": Hs, "residual_rmse_px": resid,
                                          "registration_estimate_px": reg, "flags": flagbits},
                        attrs={"flag_bits": list(FLAG_NAMES) + ["other"], "flagged": summary["flagged"],
                               "stats": summary["stats"], "holder": spec.to_dict(), "params": params.to_dict(),
                               "lens": None if lens is None else lens.to_dict()},
                        provenance=provenance_step("rectify", params.to_dict(), [str(root)]))
        summary["paths"]["rectification"] = str(d_rect.path)
        ds.add_provenance(provenance_step("rectify", {**params.to_dict(), "processed": processed},
                                          [str(root)]))
    return summary


def rectify_record(rec, root, slot, key, *, params: RectifyParams, spec: HolderSpec, flat=None, dark=None,
                   demosaic: str = "bilinear", colour: str = "wb", normalise_exposure: bool = True,
                   reference=None, orientation_margin: float = 0.05, lens=None):
    """Decode and rectify one frame record into its (view, light) ``slot``: the unit of work of
    :func:`rectify_records` and of a batch task (a range of frames).

    ``reference`` is the orientation thumbnail of the first good frame (None while there is none: this
    frame then defines the orientation). ``flat`` and ``dark`` are arrays (or None); ``lens`` a
    :class:`~.lens.LensModel` or None (see :func:`resolve_lens`).

    Returns ``(entry, image, res, raw)``: the state entry of the frame, the image to write (already
    divided by exposure × gain; None when the frame is flagged or unreadable), the
    :class:`~.frame.FrameResult` (None when unreadable) and the decoded raw image.
    """
    v, l = slot
    path = Path(root) / rec["file"]
    entry = {"index": rec.get("index"), "file": rec["file"], "view": v, "light": l, "key": key}
    try:
        fr = decode_frame(path, demosaic=demosaic, colour=colour, exposure_s=rec.get("exposure_s"), gain=_gain(rec))
    except InputError as exc:
        entry.update(ok=False, flags=["unreadable"], error=str(exc))
        return entry, None, None, None
    img = fr.image
    if flat is not None or dark is not None:
        img = normalise(img, flat=flat, dark=dark, source=str(path))
    # orientation hint for the Hough method: the record's nominal homography (rig model of the commanded
    # pose). A marker fit of the same *view* is no hint: the rig may reach the same view with another
    # sample rotation (for another light).
    hint = None
    if rec.get("nominal_homography") is not None:
        hint = np.asarray(rec["nominal_homography"], float)
    res = rectify_frame(img, spec=spec, params=params, saturated=fr.saturated, hint_H=hint, lens=lens)
    if res.ok and res.method == "hough":
        if reference is None:
            res.stats["orientation"] = ("from the nominal homography" if hint is not None else
                                        "assumed upright (first marker-less frame: the reference)")
        else:
            resolve_orientation(res, img, reference, spec, params, min_margin=orientation_margin,
                                check_only=hint is not None)
    entry.update(ok=res.ok, flags=list(res.flags), method=res.method, H=None if res.H is None else res.H.tolist(),
                 stats={kk: (float(vv) if isinstance(vv, (float, np.floating)) else vv)
                        for kk, vv in res.stats.items()})
    image = None
    if res.ok:
        scale = 1.0
        if normalise_exposure:
            scale = float(fr.exposure_s or 1.0) * float(fr.gain or 1.0)
        image = res.image / np.float32(scale)
        entry["scale"] = scale
    return entry, image, res, img


def _orientation_thumb(image, size: int = 64) -> np.ndarray:
    """Zero-mean, unit-norm grey thumbnail of a rectified image (for orientation matching)."""
    import cv2
    g = np.asarray(image, np.float32)
    g = g.mean(axis=2) if g.ndim == 3 else g
    t = cv2.resize(g, (size, size), interpolation=cv2.INTER_AREA).astype(np.float64)
    t = np.log(np.maximum(t, 1e-6))         # shading-insensitive
    t -= t.mean()
    n = np.linalg.norm(t)
    return t / n if n > 0 else t


def _rot_mm(k: int) -> np.ndarray:
    c, s_ = [(1, 0), (0, 1), (-1, 0), (0, -1)][k % 4]
    return np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])


def resolve_orientation(res, image, reference, spec, params, min_margin: float = 0.05,
                        check_only: bool = False) -> int:
    """Pick the rotation (k x 90°) of a Hough result whose rectified image best matches ``reference``.

    Updates ``res`` in place (H, image, stats['orientation']); when the best rotation does not beat the
    second by ``min_margin`` the frame is flagged ``orientation`` and its image dropped. With
    ``check_only`` (the orientation came from a hint) the frame is flagged only when another rotation
    clearly beats the hinted one. Returns k.
    """
    from .frame import warp_sample
    scores = []
    for k in range(4):
        Hk = res.H @ _rot_mm(k)
        th = _orientation_thumb(warp_sample(image, Hk, 64, spec))
        scores.append(float(np.sum(th * reference)))
    order = np.argsort(scores)[::-1]
    k = int(order[0])
    res.stats["orientation_scores"] = scores
    if check_only:
        if k != 0 and scores[k] - scores[0] >= min_margin:
            res.ok = False
            res.flags.append("orientation")
            res.image = None
            res.stats["orientation"] = f"the hint disagrees with the reference frame (best rotation {90 * k}°)"
        else:
            res.stats["orientation"] = "from the nominal homography, consistent with the reference frame"
        return 0
    if scores[order[0]] - scores[order[1]] < min_margin:
        res.ok = False
        res.flags.append("orientation")
        res.image = None
        return k
    if k:
        res.H = res.H @ _rot_mm(k)
        res.image = warp_sample(image, res.H, params.size, spec, params.supersample, params.max_supersample,
                                params.margin_mm)
    res.stats["orientation"] = f"rotation {90 * k}° by correlation with the reference frame"
    return k


def _gain(rec) -> float | None:
    if rec.get("gain") is not None:
        return float(rec["gain"])
    if rec.get("iso") is not None:
        return float(rec["iso"]) / 100.0
    return None


def _summarise(ds, state, unplaced) -> dict:
    flagged = list(unplaced)
    res, reg, blur, meth = [], [], [], {}
    for key, s in sorted(state["slots"].items(), key=lambda kv: tuple(map(int, kv[0].split(",")))):
        v, l = map(int, key.split(","))
        fe = state["frames"].get(str(s.get("index")), {})
        if not s.get("ok"):
            flagged.append({"index": s.get("index"), "file": s.get("file"), "view": v, "light": l,
                            "flags": s.get("flags") or [], "error": fe.get("error")})
            continue
        st = fe.get("stats", {})
        meth[s.get("method")] = meth.get(s.get("method"), 0) + 1
        for arr, k in ((res, "residual_rmse_px"), (reg, "registration_estimate_px"), (blur, "blur_px")):
            x = st.get(k)
            if x is not None and np.isfinite(x):
                arr.append(float(x))
    def agg(a):
        return {"mean": float(np.mean(a)), "max": float(np.max(a)), "n": len(a)} if a else None
    return {"written": int(ds.written.sum()), "planned_slots": int(ds.written.size), "flagged": flagged,
            "stats": {"residual_rmse_px": agg(res), "registration_estimate_px": agg(reg), "blur_px": agg(blur),
                      "methods": meth}}


def rectify_session(session, out, *, follow: float = 0.0, poll_s: float = 1.0, progress=None, **kw) -> dict:
    """Rectify a capture session folder (``journal.jsonl`` + ``frames/``) into the dataset ``out``.

    ``session`` is a folder path or an object with ``.path`` and ``.frames()`` (a
    :class:`~btfstudio.core.rectify.session.CaptureSession`; its ``views`` and ``lights`` samplings are the
    dataset's unless given). With ``follow`` > 0 the journal is polled every ``poll_s`` seconds and new frames are
    rectified as they arrive, until no new frame came for ``follow`` seconds (rectification during a
    capture; re-taken frames replace flagged ones).
    """
    from .sim import read_journal

    if hasattr(session, "frames"):
        root = Path(session.path)
        get = lambda: list(session.frames())  # noqa: E731
    else:
        root = Path(session)
        if not root.is_dir():
            raise InputError(root, "a capture session folder", "no such folder")
        get = lambda: read_journal(root)  # noqa: E731
    plan = getattr(session, "plan", session)          # a CaptureSession has views/lights, an engine Plan too
    if getattr(plan, "views", None) is not None and getattr(plan, "lights", None) is not None:
        kw.setdefault("views", plan.views)
        kw.setdefault("lights", plan.lights)
    if "views" not in kw or "lights" not in kw:
        v, l = _session_samplings(root)
        kw.setdefault("views", v)
        kw.setdefault("lights", l)
    summary = rectify_records(get(), root, out, progress=progress, **kw)
    if follow > 0:
        last_new = time.monotonic()
        seen = summary["frames"]
        while time.monotonic() - last_new < follow:
            time.sleep(poll_s)
            recs = get()
            if len(recs) != seen:
                seen = len(recs)
                last_new = time.monotonic()
                s2 = rectify_records(recs, root, out, progress=progress, **kw)
                s2["processed"] += summary.get("processed", 0)
                summary = s2
    return summary


def _session_samplings(root: Path):
    """(views, lights) Samplings from session.json when it lists them, else (None, None)."""
    sj = root / "session.json"
    if not sj.exists():
        return None, None
    try:
        meta = json.loads(sj.read_text())
    except ValueError:
        return None, None
    from ..geometry import sampling as named
    cands = [meta, meta.get("plan") if isinstance(meta.get("plan"), dict) else {}]
    for m in cands:
        v, l = m.get("views"), m.get("lights")
        out = []
        for x, nm in ((v, "views"), (l, "lights")):
            if isinstance(x, str):
                try:
                    out.append(named(x))
                except Exception:
                    out.append(None)
            elif isinstance(x, list) and x and isinstance(x[0], (list, tuple)):
                out.append(Sampling.from_angles(nm, x))
            elif isinstance(x, dict) and "angles" in x:
                out.append(Sampling.from_angles(x.get("name", nm), x["angles"]))
            else:
                out.append(None)
        if out[0] is not None and out[1] is not None:
            return out[0], out[1]
    return None, None


def session_records(session) -> tuple[Path, list[dict]]:
    """(session folder, frame records) of a Session object or a session folder."""
    from .sim import read_journal
    if hasattr(session, "frames"):
        return Path(session.path), [r for r in session.frames() if "file" in r]
    root = Path(session)
    if not root.is_dir():
        raise InputError(root, "a capture session folder", "no such folder")
    return root, read_journal(root)


def frame_overview(records, out=None) -> list[dict]:
    """One row per record: index, file, angles and, when ``out`` holds a rectification state, its result
    (``status`` "ok" / "flagged" / "pending", flags, method, residual, predicted registration error)."""
    state = {}
    if out is not None and (Path(out) / STATE_FILE).exists():
        try:
            state = json.loads((Path(out) / STATE_FILE).read_text()).get("frames", {})
        except ValueError:
            state = {}
    rows = []
    for r in records:
        e = state.get(str(r.get("index", r["file"])))
        row = {"index": r.get("index"), "file": r["file"], "theta_v": r.get("theta_v"), "phi_v": r.get("phi_v"),
               "theta_l": r.get("theta_l"), "phi_l": r.get("phi_l"), "status": "pending", "flags": []}
        if e is not None:
            row.update(status="ok" if e.get("ok") else "flagged", flags=e.get("flags") or [],
                       method=e.get("method"), stats=e.get("stats", {}), error=e.get("error"))
        rows.append(row)
    return rows


def inspect_frame(root, record, *, params: RectifyParams = RectifyParams(), spec: HolderSpec | None = None,
                  demosaic: str = "bilinear", colour: str = "wb", hint_H=None, max_side: int = 960,
                  progress=None) -> dict:
    """Decode and rectify one frame for display: the raw picture with the detection drawn on it (uint8),
    the rectified image (float, or None when flagged), flags and statistics."""
    from .frame import draw_detection
    spec = spec or HolderSpec()
    path = Path(root) / record["file"]
    if progress is not None:
        progress.update(0, 2, f"decoding {path.name}")
    fr = decode_frame(path, demosaic=demosaic, colour=colour)
    if progress is not None:
        progress.update(1, 2, "rectifying")
    if hint_H is None and record.get("nominal_homography") is not None:
        hint_H = np.asarray(record["nominal_homography"], float)
    res = rectify_frame(fr.image, spec=spec, params=params, saturated=fr.saturated, hint_H=hint_H)
    return {"record": record, "ok": res.ok, "flags": res.flags, "method": res.method, "stats": res.stats,
            "raw_picture": draw_detection(fr.image, res.detection, spec, max_side=max_side),
            "rectified": res.image}
