"""The probabilistic BTF model (thesis fig. 7.1, 7.2): subspaces, one MRF model per subspace,
range-map relighting, synthesis for any (view, light) at any size.

Fitting
-------
1. Subspaces come from the dataset's latest (reviewed) ``segmentation`` (thesis ch. 6, 7.1); the
   cluster index maps every measured (view, light) to a subspace, represented by its representative
   image. When the dataset has none, one is computed with the default settings and stored.
2. The range map is the dataset's latest ``range_map`` derived product (thesis 5.2.3, 7.2); when there
   is none it is estimated by photometric stereo of the head-on view and stored. Ground truth is never
   used. The model keeps only a few mutually seamless tiles of it (``range_tiles`` tiles of
   ``range_tile`` pixels, float16), cut with minimum-error boundaries (:mod:`btfstudio.core.models.tiling`,
   thesis 8.3.1 / 7.4.3), and lays them out (seeded) to any size at synthesis time.
3. Each subspace image gets its own model: ``car2d``, ``car3d`` or ``gmrf`` (the choice is per subspace,
   since the thesis chooses by visual inspection; :func:`fit_btf_model` takes one kind or a list). By
   default each model's synthesis is checked for the original's spectral peaks and orientation, and a
   subspace that no MRF reproduces is tiled instead (:func:`~.subspace.fit_subspace`); ``info()`` and the
   model's attrs (``tiled``, ``structure``) say which subspaces are tiled and why.

Sparse sets and single images (thesis 7.4.2)
---------------------------------------------
A dataset of a few images (at most :data:`SPARSE_IMAGES` written, e.g. one photograph brought in by
``btfstudio import image``) is not segmented by K-means: every written image is its own subspace, and every
(view, light) maps to the nearest written image. Where photometric stereo is impossible (fewer than three
written lights of the head-on view) the range map comes from shape from shading of the representative image
under its light (thesis 5.2.2; under a head-on light, which leaves SFS no shading gradient, from the
luminance taken as a height with the slope magnitudes SFS's reflectance map implies), high-passed (broad
relief from one image is drift), and the bump or displacement filter relights it for any new light. With fewer
than three view (or light) directions the interpolation weights are those of the nearest direction.

Model file
----------
A derived product ``model-<kind>`` of the dataset (``model-mrf`` for mixed kinds) whose arrays are only
parameters: ``params`` (all subspace models packed into one float32 vector, see
:meth:`SubspaceModel.pack`) with ``params_offsets``, ``index`` (the cluster
index, uint8), ``views``/``lights`` (float32 directions) and ``range_tiles`` (T, t, t float16); a model with
tiled subspaces adds ``texture_tiles`` (all their tiles, float16, (n, t, t, C) per subspace flattened) with
``texture_tiles_offsets`` and ``texture_tiles_shapes``. ``model_bytes`` is the size of the version folder on
disk.

Synthesis
---------
For a (view, light) pair the nine barycentric image weights (eq. 4.14) are mapped through the cluster
index to subspace weights; only subspaces with a non-zero weight are synthesised (cached per size and
seed, all from the same seed so the subspace fields stay registered, 7.3.6), blended, and relit with
the range map by the bump or displacement filter.
"""
from __future__ import annotations

import json
import time
import warnings
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from ...errors import DatasetError, InputError, NumericalWarning
from ...geometry import HemisphereTriangulation, sph_to_vec_deg
from ...progress import report
from ...lru import ArrayLRU
from ...options import resolve
from .options import DOMAINS, MATCHES, STRUCTURE_MODES, MRFOptions
from .relight import bump_filter, displacement_filter
from .subspace import KINDS, SubspaceModel, fit_subspace

# Synthesised subspace images kept per model: a 1024² float64 RGB image is 24 MiB, so about 21 of them.
SUBSPACE_CACHE_BYTES = 512 * 2**20
#: datasets with at most this many written images are modelled image by image (no K-means)
SPARSE_IMAGES = 20


class DirectionWeights:
    """Barycentric weights over a direction set (thesis eq. 4.11), or, for fewer than three directions or a
    degenerate (collinear) set, weight 1 on the nearest direction."""

    def __init__(self, angles_deg):
        a = np.asarray(angles_deg, np.float64).reshape(-1, 2)
        self.vectors = sph_to_vec_deg(a[:, 0], a[:, 1])
        self.tri = None
        if len(a) >= 3:
            try:
                self.tri = HemisphereTriangulation(self.vectors)
            except InputError:
                self.tri = None

    def weights(self, direction):
        if self.tri is not None:
            return self.tri.weights(direction)
        i = int(np.argmax(self.vectors @ np.asarray(direction, np.float64)))
        return np.array([i]), np.array([1.0])


@dataclass
class ProbabilisticBTFModel:
    kinds: list                 # per subspace
    subspaces: list             # SubspaceModel per subspace
    index: np.ndarray           # (V, L) cluster index
    views: np.ndarray           # (V, 2) degrees
    lights: np.ndarray          # (L, 2) degrees
    range_tiles: np.ndarray | None    # (T, t, t) seamless range-map tiles, pixel units
    attrs: dict = field(default_factory=dict)
    path: Path | None = None
    #: the options :func:`fit_btf_model` used (not stored; None for a loaded model): what
    #: :func:`save_btf_model` needs to refit a subspace whose kind was edited
    fit_options: MRFOptions | None = field(default=None, repr=False)
    _cache: ArrayLRU = field(default_factory=lambda: ArrayLRU(SUBSPACE_CACHE_BYTES), repr=False)

    @property
    def n_subspaces(self) -> int:
        return len(self.subspaces)

    @property
    def kind(self) -> str:
        ks = set(self.kinds)
        return ks.pop() if len(ks) == 1 else "mrf"

    # ---------------------------------------------------------------- synthesis
    def subspace_image(self, k: int, size, seed: int = 0) -> np.ndarray:
        """Synthesised image of subspace ``k`` at ``size`` (H, W), cached (read-only; the cache keeps at
        most ``SUBSPACE_CACHE_BYTES``, least recently used out). A subspace whose marginals are matched is
        never negative; one stored without (an older model) is clipped at zero."""
        key = (int(k), tuple(int(s) for s in size), int(seed))
        sub = self.subspaces[k]

        def make():
            y = sub.synthesize(size, seed=seed)
            return y if (sub.match != "none" or sub.tiled) else np.maximum(y, 0.0)
        return self._cache.get(key, make)

    @cached_property
    def _view_weights(self) -> DirectionWeights:
        return DirectionWeights(self.views)

    @cached_property
    def _light_weights(self) -> DirectionWeights:
        return DirectionWeights(self.lights)

    def subspace_weights(self, view_deg, light_deg) -> dict:
        """{subspace: weight} for a (view, light) pair (barycentric weights through the cluster index,
        eq. 4.14; the nearest direction where a set has fewer than three)."""
        vi, vw = self._view_weights.weights(sph_to_vec_deg(*view_deg))
        li, lw = self._light_weights.weights(sph_to_vec_deg(*light_deg))
        out: dict = {}
        for a, wa in zip(np.ravel(vi), np.ravel(vw)):
            for b, wb in zip(np.ravel(li), np.ravel(lw)):
                ww = float(wa) * float(wb)
                if ww > 0:
                    c = int(self.index[a, b])
                    out[c] = out.get(c, 0.0) + ww
        return out

    def range_map(self, size, seed: int = 0, tiles: int | None = None) -> np.ndarray | None:
        """The range map at ``size`` (H, W): a seeded arrangement of the stored tiles (at most ``tiles``)."""
        if self.range_tiles is None:
            return None
        T = self.range_tiles.astype(np.float64)
        if tiles is not None:
            T = T[: max(1, min(int(tiles), len(T)))]
        H, W = _size(size)
        t = T.shape[1]
        lay = np.random.default_rng(seed).integers(0, len(T), size=(-(-H // t), -(-W // t)))
        return np.concatenate([np.concatenate([T[k] for k in row], axis=1) for row in lay], axis=0)[:H, :W]

    def render(self, theta_l, phi_l, theta_v, phi_v, size=None, *, seed: int = 0, relight: str | None = None,
               strength: float | None = None, tiles: int | None = None) -> np.ndarray:
        """Synthesised BTF image (H, W, 3), linear, for the light and view directions in degrees.

        ``relight`` is 'bump', 'displacement' or 'none' (default: the model's); ``tiles`` limits the
        range-map tiles used for the enlargement (1–10)."""
        size = _size(size or self.attrs.get("train_size", 128))
        relight = relight or self.attrs.get("relight", "bump")
        strength = self.attrs.get("relight_strength", 1.0) if strength is None else strength
        img = np.zeros(size + (3,))
        for k, w in self.subspace_weights((theta_v, phi_v), (theta_l, phi_l)).items():
            s = self.subspace_image(k, size, seed)
            img += w * (s if s.shape[2] == 3 else np.repeat(s, 3, axis=2))
        if self.range_tiles is not None and relight != "none":
            h = self.range_map(size, seed, tiles)
            if relight == "displacement":
                img = displacement_filter(img, h, (theta_l, phi_l), (theta_v, phi_v), strength)
            else:
                img = bump_filter(img, h, (theta_l, phi_l), strength)
        # the subspace images are non-negative and the relighting only scales (shading ≥ 0) or resamples
        # them (bilinear), so nothing here can be negative; float rounding can leave -0.0 at most
        return np.maximum(img, 0.0).astype(np.float32)

    def info(self) -> dict:
        tiled = [k for k, s in enumerate(self.subspaces) if s.tiled]
        return {"kind": self.kind, "subspaces": self.n_subspaces, "kinds": list(self.kinds),
                "parameters": int(sum(s.n_parameters() for s in self.subspaces)),
                "regularised": [bool(s.regularised) for s in self.subspaces],
                "tiled": tiled, "tiled_why": {str(k): self.subspaces[k].fallback for k in tiled},
                "levels": [int(s.n_levels) for s in self.subspaces],
                "model_bytes": self.attrs.get("model_bytes"), "compression": self.attrs.get("compression"),
                "inputs": self.attrs.get("inputs")}

    def describe(self) -> list:
        """One line per subspace: its model, or its tiles and why it is tiled."""
        return [f"subspace {k}: {s.describe()}" for k, s in enumerate(self.subspaces)]

    # ---------------------------------------------------------------- storage
    def to_arrays(self) -> dict:
        packs = [s.pack() for s in self.subspaces]
        arrays = {"params": np.concatenate(packs).astype(np.float32),
                  "params_offsets": np.cumsum([0] + [len(p) for p in packs]).astype(np.int32),
                  "index": self.index.astype(np.uint8 if self.n_subspaces <= 255 else np.uint16),
                  "views": self.views.astype(np.float32), "lights": self.lights.astype(np.float32)}
        if self.range_tiles is not None:
            arrays["range_tiles"] = self.range_tiles.astype(np.float16)
        tiled = [s.tiles if s.tiled else np.zeros((0, 0, 0, 0), np.float32) for s in self.subspaces]
        if any(s.tiled for s in self.subspaces):
            arrays["texture_tiles"] = np.concatenate([t.ravel() for t in tiled]).astype(np.float16)
            arrays["texture_tiles_offsets"] = np.cumsum([0] + [t.size for t in tiled]).astype(np.int64)
            arrays["texture_tiles_shapes"] = np.array([t.shape for t in tiled], np.int32)
        return arrays

    @classmethod
    def from_arrays(cls, arrays: dict, attrs: dict, path=None) -> "ProbabilisticBTFModel":
        params = np.asarray(arrays["params"])
        offs = np.asarray(arrays["params_offsets"])
        tiles = [None] * (len(offs) - 1)
        if "texture_tiles" in arrays:
            tt = np.asarray(arrays["texture_tiles"])
            to = np.asarray(arrays["texture_tiles_offsets"])
            ts = np.asarray(arrays["texture_tiles_shapes"])
            tiles = [tt[to[k]:to[k + 1]].reshape(tuple(ts[k])).astype(np.float32) if to[k + 1] > to[k] else None
                     for k in range(len(offs) - 1)]
        subs = [SubspaceModel.unpack(params[offs[k]:offs[k + 1]], tiles=tiles[k]) for k in range(len(offs) - 1)]
        for k, why in (attrs.get("tiled_why") or {}).items():
            if int(k) < len(subs) and subs[int(k)].tiled:
                subs[int(k)].fallback = why
        rt = arrays.get("range_tiles")
        return cls(list(attrs["kinds"]), subs, np.asarray(arrays["index"]).astype(np.int64),
                   np.asarray(arrays["views"], np.float64), np.asarray(arrays["lights"], np.float64),
                   None if rt is None else np.asarray(rt, np.float32), dict(attrs), path)


def _size(size):
    if np.isscalar(size):
        return (int(size), int(size))
    return (int(size[0]), int(size[1]))


def raw_size_bytes(views: int, lights: int, height: int, width: int) -> int:
    """The 8-bit raw size Bonn distributes: views × lights × H × W × 3 bytes."""
    return int(views) * int(lights) * int(height) * int(width) * 3


def range_map_tiles(height, n_tiles: int = 4, tile: int = 64, *, method: str = "dp", seed: int = 0) -> np.ndarray:
    """``n_tiles`` mutually seamless (T, t, t) tiles of a range map, zero mean (thesis 8.3.1, 7.4.3)."""
    from ..tiling import make_tiles
    h = np.asarray(height, np.float64)
    t = int(min(tile, (3 * min(h.shape)) // 4))
    ts = make_tiles(h, n_tiles, tile_size=t, method=method, seed=seed)
    tiles = np.asarray(ts.apply(h), np.float64)
    return tiles - tiles.mean()


def _range_map(ds, version=None, progress=None):
    """The dataset's range map ``version`` (default: the latest) in pixel units, estimating and storing one
    when there is none: photometric stereo of the head-on view, or, where that view has fewer than three
    written lights, shape from shading of one image under its light (thesis 5.2.2, 7.4.2)."""
    from ... import rangemap as rm
    if not ds.has_derived("range_map"):
        v = int(ds.views.nearest(0.0, 0.0))
        if int(np.count_nonzero(ds.written[v])) >= 3:
            rm.range_map_from_dataset(ds, view=(0.0, 0.0), save=True, progress=progress)
        else:
            vv, ll = _sfs_image(ds)
            head_on = float(ds.lights.theta_deg[ll]) < 10.0
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", NumericalWarning)
                rm.sfs_from_dataset(ds, view=int(vv), light=int(ll), save=True, progress=progress,
                                    init="luminance" if head_on else None, max_iter=0 if head_on else 500)
    d = ds.load_derived("range_map", None if version is None else int(version))
    h = np.asarray(d["height"], np.float64)
    spacing = float(d.attrs.get("spacing", 1.0)) or 1.0
    if d.attrs.get("method") == "sfs":
        # shape from shading of one image drifts into broad relief no light would show; the mesostructure
        # the relighting needs is finer than an eighth of the image (a Gaussian high-pass, periodic)
        from scipy import ndimage
        h = h - ndimage.gaussian_filter(h, max(2.0, min(h.shape) / 8.0), mode="wrap")
    return h / spacing, d


def _sfs_image(ds):
    """The written image for shape from shading: the most head-on view, then the light nearest 45° (oblique
    enough to shade, far from grazing); a head-on light is used when it is all there is."""
    w = ds.written
    if not w.any():
        raise DatasetError(ds.path, "at least one written image", "none")
    vt = ds.views.theta_deg
    v = min((i for i in range(ds.n_views) if w[i].any()), key=lambda i: vt[i])
    lt = ds.lights.theta_deg
    l = min((j for j in range(ds.n_lights) if w[v, j] and lt[j] < 75.0), key=lambda j: abs(lt[j] - 45.0),
            default=int(np.flatnonzero(w[v])[0]))
    return v, l


def sparse_segmentation(ds):
    """One subspace per written image (a sparse set or a single image, thesis 7.4.2); every (view, light)
    maps to the written image nearest in view and light angle."""
    from ... import segment as sg
    w = ds.written
    reps = np.argwhere(w).astype(np.int32)
    if len(reps) == 0:
        raise DatasetError(ds.path, "at least one written image", "none")
    vv, lv = ds.views.vectors, ds.lights.vectors
    dv = np.arccos(np.clip(vv @ vv[reps[:, 0]].T, -1, 1))          # (V, D)
    dl = np.arccos(np.clip(lv @ lv[reps[:, 1]].T, -1, 1))          # (L, D)
    index = np.argmin(dv[:, None, :] + dl[None, :, :], axis=2).astype(np.int32)
    return sg.Segmentation(index=index, representatives=reps,
                           params={"method": "sparse: one subspace per written image (thesis 7.4.2)"},
                           attrs={"reviewed": False, "sparse": True})


def _segmentation(ds, version=None, progress=None):
    """The segmentation ``version`` (default: the latest reviewed one, else the latest), computing and
    storing one when there is none."""
    from ... import segment as sg
    if not ds.has_derived(sg.PRODUCT):
        if int(np.count_nonzero(ds.written)) <= SPARSE_IMAGES:
            sg.save_segmentation(ds, sparse_segmentation(ds))
        else:
            sg.segment_dataset(ds, save=True, progress=progress)
    return sg.load_segmentation(ds, sg.default_version(ds) if version is None else int(version))


def fit_btf_model(dataset, kind="car2d", *, options: MRFOptions | None = None, save: bool = True, progress=None,
                  segmentation_version: int | None = None, range_map_version: int | None = None,
                  **overrides) -> ProbabilisticBTFModel:
    """Fit the probabilistic BTF model to a dataset (a path or an open :class:`BTFDataset`).

    ``kind`` is one of ``car2d``, ``car3d``, ``gmrf`` or a list with one kind per subspace. ``options``
    (default ``MRFOptions()``) holds the settings (``n_levels``, ``orders``, ``psis``, ``gmrf_radius``,
    ``gmrf_method``, ``match``, ``domain``, ``structure`` for :func:`~.subspace.fit_subspace`; ``range_tile``,
    ``range_tiles``, ``tiling_method``, ``relight``, ``relight_strength``, ``seed``); ``overrides`` change
    single ones by name. The work is :func:`prepare_btf_model` (segmentation, range-map tiles), one
    :func:`fit_btf_subspace` per subspace (the batch runs them as separate tasks) and :func:`assemble_btf_model`.

    ``segmentation_version`` and ``range_map_version`` choose the stored inputs (default: the latest
    reviewed segmentation, else the latest; the latest range map). What was used is recorded in the
    model's ``attrs["inputs"]`` (``segmentation``: version, clusters, reviewed, reviewer; ``range_map``:
    version, method, lights, relief and ``flat``) and shown by ``btfstudio info``; a flat range map is
    used (it only turns relighting off in effect) with a :class:`NumericalWarning`.
    """
    from ...store import open_dataset
    o = _checked(resolve(MRFOptions, options, **overrides))
    own = not hasattr(dataset, "read_image")
    ds = open_dataset(dataset, "a") if own else dataset
    try:
        t0 = time.perf_counter()
        report(progress, 0, 1, "segmentation")
        prep = prepare_btf_model(ds, kind, options=o, progress=progress, segmentation_version=segmentation_version,
                                 range_map_version=range_map_version)
        D = len(prep["kinds"])
        subs = []
        for k in range(D):
            report(progress, 0.1 + 0.9 * k / D, 1, f"subspace {k + 1}/{D} ({prep['kinds'][k]})")
            subs.append(fit_btf_subspace(ds, prep, k, options=o))
        model = assemble_btf_model(ds, prep, subs, options=o, save=save, fit_seconds=time.perf_counter() - t0)
        report(progress, 1, 1, "done")
        return model
    finally:
        if own:
            ds.close()


def _checked(o: MRFOptions) -> MRFOptions:
    """``o``, after checking its domain, match and structure choices."""
    if o.domain not in DOMAINS or o.match not in MATCHES or o.structure not in STRUCTURE_MODES:
        raise InputError("MRF options", f"domain in {DOMAINS}, match in {MATCHES}, structure in {STRUCTURE_MODES}",
                         f"{o.domain!r}, {o.match!r}, {o.structure!r}")
    return o


def prepare_btf_model(ds, kind="car2d", *, options: MRFOptions | None = None, progress=None,
                      segmentation_version: int | None = None, range_map_version: int | None = None,
                      **overrides) -> dict:
    """What every subspace fit needs: the segmentation (computed and stored when the dataset has none),
    the kind of each subspace and the seamless range-map tiles (the range map is estimated and stored
    when there is none). Returns a dict of plain values and arrays: ``kinds``, ``representatives``
    (D, 2), ``segmentation_version``, ``tile`` (T, t, t or None) and ``range`` (the range-map
    reference recorded in the model's attributes). ``options`` and ``overrides`` as :func:`fit_btf_model`'s
    (the range-map tiles' ``range_tile``, ``range_tiles``, ``tiling_method`` and ``seed`` matter here), and so
    are ``segmentation_version`` and ``range_map_version``; ``inputs`` describes the two products used."""
    from ... import rangemap as rm
    from ... import segment as sg
    o = _checked(resolve(MRFOptions, options, **overrides))
    seg, seg_d = _segmentation(ds, segmentation_version)
    inputs = {"segmentation": sg.segmentation_inputs(seg_d)}
    D = seg.n_clusters
    kinds = [kind] * D if isinstance(kind, str) else list(kind)
    if len(kinds) != D:
        raise InputError("model kinds", f"one kind or {D} kinds (one per subspace)", f"{len(kinds)}")
    for k in kinds:
        if k not in KINDS:
            raise InputError("model kind", f"one of {KINDS}", repr(k))
    report(progress, 0.05, 1, "range map")
    try:
        height, rm_d = _range_map(ds, range_map_version)
        inputs["range_map"] = rm.range_map_inputs(rm_d)
        if inputs["range_map"]["flat"]:
            warnings.warn(f"{rm_d.path}: the range map v{rm_d.version} is flat (heights span "
                          f"{inputs['range_map']['height_ptp_px']:.3g} px): the model will not show relief",
                          NumericalWarning)
        tile = range_map_tiles(height, o.range_tiles, o.range_tile, method=o.tiling_method, seed=o.seed)
        rm_ref = {"range_map_version": rm_d.version, "range_tiles": int(len(tile)),
                  "range_tile": int(tile.shape[1])}
    except (DatasetError, InputError) as exc:
        if range_map_version is not None:   # the one asked for is unusable: say so, do not fall back
            raise
        warnings.warn(f"{ds.path}: no range map ({exc}); the model will not relight", NumericalWarning)
        tile, rm_ref = None, {"range_map_version": None, "range_map_error": str(exc)}
        inputs["range_map"] = None
    return {"kinds": kinds, "representatives": np.asarray(seg.representatives, np.int32),
            "segmentation_version": int(seg_d.version), "tile": tile, "range": rm_ref, "inputs": inputs}


def fit_btf_subspace(ds, prep: dict, k: int, *, options: MRFOptions | None = None, **overrides) -> SubspaceModel:
    """Fit the model of subspace ``k`` to its representative image (one image read); ``prep`` from
    :func:`prepare_btf_model`, ``options`` (``n_levels``, ``orders``, ``psis``, ``gmrf_radius``, ``seed``
    and the fitting settings matter here) and ``overrides`` as :func:`fit_btf_model`'s."""
    return _fit_one(ds, prep["representatives"][k], prep["kinds"][k], k,
                    _checked(resolve(MRFOptions, options, **overrides)))


def assemble_btf_model(ds, prep: dict, subspaces, *, options: MRFOptions | None = None, save: bool = True,
                       fit_seconds: float = 0.0, **overrides) -> ProbabilisticBTFModel:
    """The model of the fitted ``subspaces`` (:class:`SubspaceModel` s, in subspace order), stored as a new
    version of ``model-<kind>`` when ``save``; ``options`` and ``overrides`` as :func:`fit_btf_model`'s."""
    from ... import segment as sg
    o = resolve(MRFOptions, options, **overrides)
    subs = list(subspaces)
    seg, _ = sg.load_segmentation(ds, prep["segmentation_version"])
    kinds = list(prep["kinds"])
    D = len(kinds)
    notes = [f"subspace {k}: {n}" for k, s in enumerate(subs) for n in s.notes]
    tiled = {str(k): s.fallback for k, s in enumerate(subs) if s.tiled}
    attrs = {"kind": kinds[0] if len(set(kinds)) == 1 else "mrf", "kinds": kinds, "subspaces": D,
             "n_levels": o.n_levels, "levels": [int(s.n_levels) for s in subs], "orders": list(o.orders),
             "psis": list(o.psis), "gmrf_method": o.gmrf_method, "domain": o.domain, "match": o.match,
             "structure_mode": o.structure, "tiled": sorted(int(k) for k in tiled), "tiled_why": tiled,
             "structure": [_structure_summary(s.structure) for s in subs],
             "sparse": bool(seg.attrs.get("sparse", False)), "relight": o.relight,
             "relight_strength": o.relight_strength, "train_size": [ds.height, ds.width],
             "segmentation_version": int(prep["segmentation_version"]), **prep["range"],
             "inputs": prep.get("inputs"), "notes": notes,
             "representatives": np.asarray(prep["representatives"]).tolist(), "fit_seconds": round(fit_seconds, 3),
             "raw_bytes_8bit": raw_size_bytes(ds.n_views, ds.n_lights, ds.height, ds.width)}
    model = ProbabilisticBTFModel(kinds, subs, seg.index.astype(np.int64), ds.views.angles_deg,
                                  ds.lights.angles_deg, prep["tile"], attrs, fit_options=o)
    if save:
        _store(ds, model, o.seed)
    return model


def _structure_summary(chk: dict) -> dict:
    """The structure check of a subspace's fit, as stored in the model's attrs."""
    if not chk:
        return {}
    keys = ("ok", "peaks_ok", "orientation_ok", "original_peaks", "peak_errors_bins", "original_orientation_deg",
            "synthesis_orientation_deg", "orientation_error_deg", "anisotropy", "oriented", "reasons", "scan")
    out = {k: chk[k] for k in keys if k in chk}
    if "mrf" in chk:
        out["mrf"] = {k: chk["mrf"][k] for k in keys if k in chk["mrf"]}
    return out


def _fit_one(ds, representative, kind: str, k: int, o: MRFOptions) -> SubspaceModel:
    """The model of subspace ``k``: ``kind`` fitted to its representative image (seed + k)."""
    v, l = (int(x) for x in representative)
    img = ds.read_image(v, l)
    return fit_subspace(img, kind, o.n_levels, orders=tuple(o.orders), psis=tuple(o.psis), gmrf_radius=o.gmrf_radius,
                        gmrf_method=o.gmrf_method, domain=o.domain, match=o.match, structure=o.structure,
                        seed=o.seed + k)


def _store(ds, model: ProbabilisticBTFModel, seed: int) -> None:
    """Store ``model`` as a new version of ``model-<kind>`` (provenance, exact size on disk); sets its path."""
    from ...store import provenance_step
    attrs = model.attrs
    name = f"model-{attrs['kind']}"
    prov = [provenance_step(f"fit {attrs['kind']}", {k: attrs.get(k) for k in ("kinds", "n_levels", "orders",
                            "psis", "gmrf_method", "domain", "match", "structure_mode", "relight")}
                            | {"seed": seed}, inputs=[str(ds.path)] + _input_refs(attrs))]
    d = ds.save_derived(name, model.to_arrays(), attrs, prov)
    _record_model_bytes(d.path, attrs)
    model.path = d.path


def _input_refs(attrs: dict) -> list:
    """The derived products a model was fitted from, as provenance input strings ("segmentation v3")."""
    inp = attrs.get("inputs") or {}
    return [f"{name} v{d['version']}" for name, d in inp.items() if isinstance(d, dict) and "version" in d]


def save_btf_model(dataset, model: ProbabilisticBTFModel, kinds=None, *, progress=None) -> ProbabilisticBTFModel:
    """Store a fitted (preview) model as a new version of the dataset's ``model-<kind>``; returns the stored model.

    ``kinds`` (one per subspace, default: the model's) may differ from the model's for some subspaces (the
    kinds edited after the preview): only those subspaces are fitted again, with the settings of the fit
    that made ``model`` (:attr:`ProbabilisticBTFModel.fit_options`), and the others are stored as they are,
    which is what fitting the whole model again with these kinds gives (the fit is deterministic), without
    redoing it. ``model`` itself is not changed. A model without fit settings (loaded from disk) can be
    stored only with its own kinds.
    """
    from ...store import open_dataset
    kinds = list(model.kinds) if kinds is None else ([kinds] * model.n_subspaces if isinstance(kinds, str)
                                                     else list(kinds))
    if len(kinds) != model.n_subspaces:
        raise InputError("model kinds", f"one kind or {model.n_subspaces} kinds (one per subspace)", f"{len(kinds)}")
    for k in kinds:
        if k not in KINDS:
            raise InputError("model kind", f"one of {KINDS}", repr(k))
    changed = [k for k in range(model.n_subspaces) if kinds[k] != model.kinds[k]]
    settings = model.fit_options
    if changed and settings is None:
        raise InputError("model kinds", "the kinds of the fitted model (a loaded model has no fit settings to "
                         "refit a subspace with)", f"kinds changed for subspaces {changed}")
    own = not hasattr(dataset, "read_image")
    ds = open_dataset(dataset, "a") if own else dataset
    try:
        reps = model.attrs.get("representatives") or []
        subs = list(model.subspaces)
        notes = [n for n in model.attrs.get("notes", []) if int(n.split(":", 1)[0].split()[-1]) not in changed]
        for i, k in enumerate(changed):
            report(progress, i, len(changed), f"subspace {k + 1} ({kinds[k]})")
            subs[k] = _fit_one(ds, reps[k], kinds[k], k, settings)
            notes += [f"subspace {k}: {n}" for n in subs[k].notes]
        notes.sort(key=lambda n: int(n.split(":", 1)[0].split()[-1]))
        attrs = dict(model.attrs)
        attrs.update({"kind": kinds[0] if len(set(kinds)) == 1 else "mrf", "kinds": kinds, "notes": notes})
        tiled = {str(k): s.fallback for k, s in enumerate(subs) if s.tiled}
        attrs.update({"tiled": sorted(int(k) for k in tiled), "tiled_why": tiled,
                      "levels": [int(s.n_levels) for s in subs]})
        if changed:
            attrs["structure"] = [_structure_summary(s.structure) if (k in changed or not model.attrs.get("structure"))
                                  else model.attrs["structure"][k] for k, s in enumerate(subs)]
        attrs.pop("model_bytes", None)
        attrs.pop("compression", None)
        out = ProbabilisticBTFModel(kinds, subs, model.index, model.views, model.lights, model.range_tiles, attrs,
                                    fit_options=settings)
        if not changed:
            out._cache = model._cache          # the same subspace models: their syntheses stay valid
        _store(ds, out, settings.seed if settings is not None else 0)
        report(progress, 1, 1, "stored")
        return out
    finally:
        if own:
            ds.close()


def synthesize_subspaces(model: ProbabilisticBTFModel, size, seed: int = 0, relight: bool = False,
                         progress=None) -> list:
    """Synthesis of every subspace of ``model`` at ``size`` (the Models panel's gallery).

    Without ``relight`` the smooth subspace images (:meth:`ProbabilisticBTFModel.subspace_image`, RGB); with
    it the full render for each representative's (view, light) with the model's range-map filter.
    """
    out = []
    reps = model.attrs.get("representatives") or []
    D = model.n_subspaces
    for k in range(D):
        report(progress, k, D, f"synthesis of subspace {k + 1}/{D}")
        if relight and k < len(reps):
            v, l = (int(x) for x in reps[k])
            tv, pv = model.views[v]
            tl, pl = model.lights[l]
            out.append(model.render(tl, pl, tv, pv, size, seed=seed))
        else:
            s = model.subspace_image(k, tuple(size), seed)
            out.append(s if s.shape[2] == 3 else np.repeat(s, 3, axis=2))
    report(progress, D, D, "done")
    return out


def _record_model_bytes(folder: Path, attrs: dict) -> None:
    """Record the folder's size on disk in its own meta.json (``model_bytes``, ``compression``), exactly.

    meta.json records the size that includes meta.json itself, so the number is a fixed point: the size
    after writing must equal the size written.  The digits of ``compression`` can make plain iteration
    oscillate by a byte or two, so once the size stops growing meta.json is padded with trailing
    whitespace (still valid JSON) up to the recorded size.
    """
    from ...atomic import json_default, write_text
    mf = folder / "meta.json"
    meta = json.loads(mf.read_text())
    others = sum(f.stat().st_size for f in folder.iterdir() if f.is_file() and f.name != "meta.json")
    target = others + mf.stat().st_size
    for _ in range(16):
        attrs.update({"model_bytes": int(target), "compression": attrs["raw_bytes_8bit"] / target})
        meta["attrs"] = attrs
        text = json.dumps(meta, indent=1, default=json_default) + "\n"
        size = others + len(text.encode())
        if size <= target:
            write_text(mf, text + " " * (target - size))
            return
        target = size
    raise RuntimeError(f"{mf}: model size did not reach a fixed point")


def load_btf_model(path) -> ProbabilisticBTFModel:
    """Load a model from its version folder (``DATASET/derived/model-car2d/001``)."""
    p = Path(path)
    mf = p / "meta.json"
    if not mf.exists():
        raise InputError(p, "a model folder with meta.json", "no meta.json")
    meta = json.loads(mf.read_text())
    attrs = meta.get("attrs", {})
    if "kinds" not in attrs or "params" not in meta.get("arrays", []):
        raise InputError(mf, "a probabilistic (MRF) BTF model", f"kind {attrs.get('kind')!r}")
    arrays = {n: np.load(p / f"{n}.npy", allow_pickle=False) for n in meta["arrays"]}
    return ProbabilisticBTFModel.from_arrays(arrays, attrs, p)
