"""Sources: the appearances a mesh can wear, each evaluated per fragment on the GPU and per pixel on the CPU.

Every source turns the per-fragment data of the scene (local view and light directions, uv in mm, level
of detail) into linear radiance. The GL side is a ``shade(Frag)`` function in ``btfstudio/shaders``;
the CPU side (:meth:`Source.shade_cpu`) evaluates the same quantity from the core functions
(:func:`~btfstudio.core.geometry.pair_weights`, the reflectance models' Lafortune lobes and Chebyshev
mappings, the MRF model's cluster index and relighting) at the fragment data read back from GL, and is
the reference the tests hold the GL images to.

========  =====================================================  ==========================================
source    what                                                   nominal fetches per fragment (integer)
========  =====================================================  ==========================================
plain     the dataset's head-on image, no BTF                    1
original  measured images, tiled (thesis 8.3.1), 3 × 3 blend     4 lookup (4) + 9 images = 13
lm        one-lobe Lafortune per view, 3 views                   4 lookup (4) + 3 × 4 parameter pages = 16
plm/plmc  + mapping polynomials of the 3 nearest lights          16 + 3 × 3 mapping tables = 25
mrf       subspace images via the cluster index, relit           4 (4) + 3 index (3) + 9 images + 3 relief = 19
========  =====================================================  ==========================================

(the lookup walk adds a few fetches for fragments within a lookup texel of a cell boundary, ~1 %).

Physical scale: a source knows the width of its sample in mm (``sample_mm``: the dataset's
``attrs['sample_mm']``, a rectified dataset's holder ``sample_mm``, or 50 mm), hence its texels per mm.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..core.errors import InputError
from ..core.geometry import HemisphereTriangulation, pair_weights, sph_to_vec, sph_to_vec_deg
from .lookup import MAX_WALK, DirectionLookup
from .scene import Material
from .textures import Atlas, gaussian_chain, mip_levels_for, sample_nearest_rows

__all__ = ["Source", "PlainSource", "OriginalSource", "ReflectanceSource", "MRFSource", "FetchSource",
           "open_source", "sample_width_mm", "DEFAULT_SAMPLE_MM", "dataset_of_model"]

DEFAULT_SAMPLE_MM = 50.0
#: above this many bytes of float32 textures a source uses half floats ('auto' precision)
F32_BUDGET = 256 * 2**20
MAP_SAMPLES = 256


def sample_width_mm(ds) -> float:
    """Width of a dataset's sample in mm: ``attrs['sample_mm']``, else a rectified dataset's holder
    sample (plus its margins), else :data:`DEFAULT_SAMPLE_MM`."""
    a = getattr(ds, "attrs", {}) or {}
    if a.get("sample_mm"):
        return float(a["sample_mm"])
    rect = a.get("rectification") or {}
    holder = rect.get("holder") or {}
    if holder.get("sample_mm"):
        margin = float((rect.get("params") or {}).get("margin_mm", 0.0) or 0.0)
        return float(holder["sample_mm"]) + 2 * margin
    return DEFAULT_SAMPLE_MM


def dataset_of_model(path) -> Path | None:
    """The dataset folder a model version folder lives in (``DATASET/derived/NAME/NNN``), if any."""
    p = Path(path).resolve()
    try:
        q = Path(json.loads((p / "meta.json").read_text())["dataset"]["path"])
        if (q / "btf.json").exists():
            return q
    except (OSError, ValueError, KeyError, TypeError):
        pass
    q = p.parents[2] if len(p.parents) > 2 else None
    return q if q is not None and (q / "btf.json").exists() else None


def _check_dataset(src, dataset) -> None:
    """A model source compared against ``dataset`` must be a model of that dataset's sample size."""
    if dataset is None:
        return
    from ..core.store import open_dataset
    with open_dataset(dataset) as ds:
        want = (ds.height, ds.width)
        dpath = ds.path
    if tuple(src.sample_shape) != want:
        own = f" (fitted to {src.dataset})" if src.dataset is not None else ""
        raise InputError(src.path or f"{src.kind} model", f"a model of {dpath}'s size {want[0]}x{want[1]}",
                         f"a model of {src.sample_shape[0]}x{src.sample_shape[1]}{own}")
    src.dataset = Path(dpath)


def _precision(precision: str, nbytes_f32: int) -> str:
    if precision == "auto":
        return "f4" if nbytes_f32 <= F32_BUDGET else "f2"
    if precision in ("f4", "f32", "float32"):
        return "f4"
    if precision in ("f2", "f16", "float16", "half"):
        return "f2"
    raise InputError("precision", "'auto', 'f32' or 'f16'", repr(precision))


def _to_gl(img) -> np.ndarray:
    """Image (H, W, C) in image orientation to GL orientation (row 0 at the bottom)."""
    return np.ascontiguousarray(np.asarray(img)[::-1])


def _triangulation(dirs_deg, what) -> HemisphereTriangulation:
    try:
        return HemisphereTriangulation(sph_to_vec_deg(np.asarray(dirs_deg)[:, 0], np.asarray(dirs_deg)[:, 1]))
    except InputError as exc:
        raise InputError(what, "at least three directions spanning the hemisphere (for interpolation)", exc.found) from exc


def _lookup(tri, what) -> DirectionLookup:
    try:
        return DirectionLookup(tri)
    except InputError as exc:
        raise InputError(what, exc.expected, exc.found) from exc


class Source:
    """Base class. Subclasses set :attr:`kind`, :attr:`glsl`, :attr:`fetches` and implement
    :meth:`_upload`, :meth:`bind` and :meth:`shade_cpu`. :attr:`fetch_mix` splits the nominal fetches
    into filtered texture fetches and integer lookups (texelFetch), for the fetch-matched baseline."""

    kind = "source"
    glsl = ""
    fetches = 0
    int_fetches = 0

    @property
    def fetch_mix(self) -> dict:
        return {"texture": self.fetches - self.int_fetches, "integer": self.int_fetches}
    uses_lookup = False
    displacement = False

    def __init__(self):
        self._gl = None
        self.path = None
        self.sample_shape = None          # (H, W) pixels of the sample the source was made from
        self.dataset = None               # dataset folder it belongs to, when known

    @property
    def defines(self) -> dict:
        return {}

    def program_key(self) -> tuple:
        return (self.glsl, tuple(sorted(self.defines.items())))

    # GL
    def upload(self, ctx) -> None:
        if self._gl is None or self._gl.get("ctx") is not ctx:
            self.release()
            self._gl = {"ctx": ctx}
            self._upload(ctx)

    def release(self) -> None:
        if self._gl:
            for k, v in self._gl.items():
                if k != "ctx" and hasattr(v, "release"):
                    v.release()
        self._gl = None

    def _upload(self, ctx) -> None:
        raise NotImplementedError

    def bind(self, prog, unit: int, set_uniform) -> int:
        raise NotImplementedError

    def shade_cpu(self, fd, sel) -> np.ndarray:
        """Linear radiance (n, 3) (before the light factor) at the covered pixels ``sel`` of ``fd``."""
        raise NotImplementedError

    def describe(self) -> dict:
        return {"kind": self.kind, "path": None if self.path is None else str(self.path),
                "fetches": self.fetches, "sample_shape": self.sample_shape}

    # shared by the sources: atlas uniforms, lookups
    @staticmethod
    def _bind_atlas(prog, set_uniform, name, atlas, tex, unit, tpm=None):
        tex.use(location=unit)
        set_uniform(prog, name + "_tex", unit)
        u = atlas.uniforms()
        set_uniform(prog, name + "_g0", u["g0"])
        set_uniform(prog, name + "_g1", u["g1"])
        set_uniform(prog, name + "_maxlod", u["maxlod"])
        if tpm is not None:
            set_uniform(prog, name + "_tpm", float(tpm))
        return unit + 1


def _lookup_textures(ctx, gl, view_lut, light_lut):
    for pre, lut in (("v", view_lut), ("l", light_lut)):
        for k, t in lut.textures(ctx).items():
            gl[pre + k] = t


def _bind_lookups(prog, set_uniform, gl, view_lut, light_lut, unit):
    for pre, lut in (("v", view_lut), ("l", light_lut)):
        for k in ("lut0", "lut1", "cells"):
            gl[pre + k].use(location=unit)
            set_uniform(prog, pre + k, unit)
            unit += 1
        set_uniform(prog, pre + "lut_n", lut.size)
    set_uniform(prog, "max_walk", MAX_WALK)
    return unit


def _st(fd, sel, tpm):
    return np.stack([fd.u[sel], fd.v[sel]], 1) * tpm


def _lod(fd, sel, tpm):
    return fd.lod_mm[sel] + np.log2(tpm)


# --------------------------------------------------------------------------- original (measured BTF)

def _dataset_cut_planes(ds, n: int = 4) -> np.ndarray:
    """Planes deciding the tiling cuts of a dataset: encoded images of a few (view, light) pairs
    (head-on and the most oblique views, the light nearest 45°), as for the reflectance models."""
    from ..core.models.reflectance.plm import encode
    vt = ds.views.theta_deg
    views = [int(np.argmin(vt))] + [int(v) for v in np.argsort(-vt)[:max(0, n - 1)]]
    li = int(np.argmin(np.abs(ds.lights.theta_deg - 45)))
    imgs = [encode(np.nan_to_num(ds.read_image(v, li)), 1.0) for v in dict.fromkeys(views)]
    return np.concatenate(imgs, axis=-1)


class OriginalSource(Source):
    """The measured (or rectified) dataset, enlarged by minimum-error tiles and blended per fragment.

    Parameters
    ----------
    dataset : path of a ``.btfd`` dataset (or an open :class:`~btfstudio.core.store.BTFDataset`).
    tiles : number of tiles cut (1–10; 0 = no tiling: the image repeats as measured, not seamless).
    grid : tiles per side of the enlarged periodic page (``grid × grid`` tiles, seeded arrangement).
    seed : seed of the tile cutting and arrangement.
    precision : 'auto' (float32 up to 256 MiB, else half), 'f32' or 'f16'.
    max_levels : mip levels beyond the base (limited by the page size).
    sample_mm : the sample's width in mm (default: from the dataset).
    """

    kind = "original"
    glsl = "src_original.glsl"
    fetches = 13
    int_fetches = 4
    uses_lookup = True

    def __init__(self, dataset, *, tiles: int = 4, grid: int = 2, seed: int = 0, precision: str = "auto",
                 max_levels: int = 4, sample_mm: float | None = None):
        super().__init__()
        from ..core.store import open_dataset
        own = not hasattr(dataset, "read_image")
        ds = open_dataset(dataset) if own else dataset
        try:
            self.path = Path(ds.path)
            self.dataset = self.path
            H, W = ds.height, ds.width
            self.sample_shape = (H, W)
            if not ds.complete:
                missing = int((~ds.written).sum())
                raise InputError(ds.path, "a complete dataset (every view × light image written)",
                                 f"{missing} missing images")
            self.views = ds.views.angles_deg
            self.lights = ds.lights.angles_deg
            self.view_tri = _triangulation(self.views, f"{ds.path} views")
            self.light_tri = _triangulation(self.lights, f"{ds.path} lights")
            self.sample_mm = float(sample_mm or sample_width_mm(ds))
            self.tpm = W / self.sample_mm
            imgs = np.stack([np.nan_to_num(ds.read_reflectance_field(v)) for v in range(ds.n_views)])  # (V, L, H, W, 3)
            if int(tiles) > 0:
                from ..core.models.tiling import make_tiles
                ts = make_tiles(_dataset_cut_planes(ds), int(tiles), seed=seed)
                side = ts.tile_size * max(1, int(grid))
                A, B, Wt = ts.index_maps(side, side, seed)
                flat = imgs.reshape(imgs.shape[0], imgs.shape[1], -1, 3)
                imgs = flat[:, :, A] * (1 - Wt[..., None]) + flat[:, :, B] * Wt[..., None]
            self.page_shape = imgs.shape[2:4]
        finally:
            if own:
                ds.close()
        V, L = imgs.shape[:2]
        self.n_views, self.n_lights = V, L
        levels = mip_levels_for(*self.page_shape, max_levels)
        dt = _precision(precision, V * L * imgs.shape[2] * imgs.shape[3] * 16)
        self.atlas = Atlas([gaussian_chain(_to_gl(imgs[v, l]), levels) for v in range(V) for l in range(L)], levels, dt)
        self.view_lut = _lookup(self.view_tri, f"{self.path} views")
        self.light_lut = _lookup(self.light_tri, f"{self.path} lights")

    def _upload(self, ctx):
        self._gl["img"] = self.atlas.upload(ctx)
        _lookup_textures(ctx, self._gl, self.view_lut, self.light_lut)

    def bind(self, prog, unit, set_uniform):
        unit = _bind_lookups(prog, set_uniform, self._gl, self.view_lut, self.light_lut, unit)
        unit = self._bind_atlas(prog, set_uniform, "img", self.atlas, self._gl["img"], unit, self.tpm)
        set_uniform(prog, "n_lights", self.n_lights)
        return unit

    def shade_cpu(self, fd, sel):
        vi, li, w = pair_weights(self.view_tri, self.light_tri, fd.view_vectors(sel), fd.light_vectors(sel))
        st, lod = _st(fd, sel, self.tpm), _lod(fd, sel, self.tpm)
        out = np.zeros((len(st), 3))
        for k in range(9):
            page = vi[:, k] * self.n_lights + li[:, k]
            out += w[:, k:k + 1] * self.atlas.sample(page, st, lod)[:, :3]
        return out


class PlainSource(Source):
    """One texture fetch per fragment: the dataset's head-on image (view and light nearest θ = 0),
    mip-mapped, no direction dependence. With ``fetches`` > 1 and ``like`` a source, the fetch-matched
    baseline of that source (:func:`FetchSource`)."""

    kind = "plain"
    glsl = "src_plain.glsl"

    def __init__(self, dataset=None, *, fetches: int = 1, image=None, sample_mm: float | None = None,
                 max_levels: int = 4, precision: str = "auto", like: Source | None = None):
        super().__init__()
        self.tex_fetches = int(fetches)
        if self.tex_fetches < 1:
            raise InputError("fetches", "at least one texture fetch", str(fetches))
        self.stride = 0.0
        self.int_fetches = 0
        if like is not None:   # the source's own atlas, fetches spread over its pages
            mix = like.fetch_mix
            self.tex_fetches, self.int_fetches = int(mix["texture"]), int(mix["integer"])
            self.fetches = self.tex_fetches + self.int_fetches
            self.atlas, self.tpm, self.sample_mm = like.atlas, like.tpm, like.sample_mm
            self.sample_shape, self.path, self.dataset = like.sample_shape, like.path, like.dataset
            n = like.atlas.n_pages
            self.stride = float(max(1, n // max(1, self.tex_fetches)) if n > 1 else 0)
            return
        self.fetches = self.tex_fetches
        if image is None:
            if dataset is None:
                y, x = np.mgrid[0:64, 0:64]
                image = np.where(((x // 8) + (y // 8)) % 2 == 0, 0.7, 0.2)[..., None].repeat(3, 2)
                self.sample_mm = float(sample_mm or DEFAULT_SAMPLE_MM)
            else:
                from ..core.store import open_dataset
                own = not hasattr(dataset, "read_image")
                ds = open_dataset(dataset) if own else dataset
                try:
                    v = int(np.argmin(ds.views.theta_deg))
                    l = int(np.argmin(ds.lights.theta_deg))
                    image = np.nan_to_num(ds.read_image(v, l))
                    self.path = self.dataset = Path(ds.path)
                    self.sample_mm = float(sample_mm or sample_width_mm(ds))
                finally:
                    if own:
                        ds.close()
        else:
            self.sample_mm = float(sample_mm or DEFAULT_SAMPLE_MM)
        image = np.asarray(image, np.float64)
        self.sample_shape = image.shape[:2]
        self.tpm = image.shape[1] / self.sample_mm
        levels = mip_levels_for(*image.shape[:2], max_levels)
        self.atlas = Atlas([gaussian_chain(_to_gl(image), levels)], levels, _precision(precision, image.size * 6))

    @property
    def defines(self):
        return {"FETCHES": self.tex_fetches, "IFETCHES": self.int_fetches}

    def _upload(self, ctx):
        import moderngl
        self._gl["tex0"] = self.atlas.upload(ctx)
        if self.int_fetches:
            rnd = np.random.default_rng(0).integers(0, 2**31, (512, 512, 4)).astype(np.uint32)
            t = ctx.texture((512, 512), 4, rnd.tobytes(), dtype="u4")
            t.filter = (moderngl.NEAREST, moderngl.NEAREST)
            self._gl["itex"] = t

    def bind(self, prog, unit, set_uniform):
        if self.int_fetches:
            self._gl["itex"].use(location=unit)
            set_uniform(prog, "itex", unit)
            unit += 1
        set_uniform(prog, "page_stride", self.stride)
        set_uniform(prog, "n_pages", float(self.atlas.n_pages))
        return self._bind_atlas(prog, set_uniform, "tex0", self.atlas, self._gl["tex0"], unit, self.tpm)

    def shade_cpu(self, fd, sel):
        st, lod = _st(fd, sel, self.tpm), _lod(fd, sel, self.tpm)
        out = np.zeros((len(st), 3))
        for k in range(self.tex_fetches):
            page = np.full(len(st), int((k * self.stride) % self.atlas.n_pages))
            out += self.atlas.sample(page, st + [7.0 * k, 3.0 * k], lod)[:, :3]
        return out / self.tex_fetches


def FetchSource(n: int, like: Source | None = None) -> PlainSource:
    """The fetch-matched baseline: a trivial shader making as many fetches per fragment as ``like`` does
    (its :attr:`~Source.fetch_mix`: filtered fetches from the source's own atlas, spread over its pages so
    that memory traffic is alike, and integer ``texelFetch`` lookups from a 512² table), with no
    arithmetic beyond the addressing; ``n`` filtered fetches of a 64² checker without ``like``."""
    return PlainSource(None, fetches=n, like=like)


# --------------------------------------------------------------------------- reflectance models

def _model_tiles(model, tiles, seed):
    """Hard-cut tiles (no blending of parameters) of a reflectance model's planes."""
    from ..core.models.reflectance.synth import cut_planes
    from ..core.models.tiling import make_tiles
    return make_tiles(cut_planes(model), int(tiles), seed=seed, blend=0.0)


class ReflectanceSource(Source):
    """LM, PLM or PLM-C evaluated per fragment (the light and view of every fragment, thesis 8.2.5).

    PLM-C is evaluated through its clusters' parameters per pixel (``view_params``), so it shares the
    PLM shader; its mapping tables are its own.
    """

    glsl = "src_reflectance.glsl"
    uses_lookup = True

    def __init__(self, model, *, tiles: int = 4, grid: int = 2, seed: int = 0, precision: str = "auto",
                 max_levels: int = 4, sample_mm: float | None = None, dataset=None):
        super().__init__()
        from ..core.models.reflectance.model import ReflectanceModel, load_model
        m = model if isinstance(model, ReflectanceModel) else load_model(model)
        self.model = m
        self.kind = m.kind
        self.path = None if m.path is None else Path(m.path)
        self.dataset = None if self.path is None else dataset_of_model(self.path)
        H, W = m.shape
        self.sample_shape = (int(H), int(W))
        _check_dataset(self, dataset)
        if sample_mm is None and self.dataset is not None:
            from ..core.store import open_dataset
            with open_dataset(self.dataset) as ds:
                sample_mm = sample_width_mm(ds)
        self.sample_mm = float(sample_mm or DEFAULT_SAMPLE_MM)
        self.tpm = W / self.sample_mm
        self.white = m.white
        self.view_tri = _triangulation(m.views, f"{self.path or 'model'} views")
        self.light_tri = _triangulation(m.lights, f"{self.path or 'model'} lights")
        V = m.n_views
        planes = [np.asarray(m.view_params(v), np.float64) for v in range(V)]  # (H, W, 3, 5)
        if int(tiles) > 0:
            ts = _model_tiles(m, tiles, seed)
            side = ts.tile_size * max(1, int(grid))
            A, _, _ = ts.index_maps(side, side, seed)
            planes = [p.reshape(-1, 3, 5)[A] for p in planes]
        self.page_shape = planes[0].shape[:2]
        levels = mip_levels_for(*self.page_shape, max_levels)
        pages = []
        for P in planes:
            rho, D, n = P[..., 0], P[..., 1:4], P[..., 4]
            pages += [np.concatenate([rho, n[..., 0:1]], -1), np.concatenate([D[:, :, 0], n[..., 1:2]], -1),
                      np.concatenate([D[:, :, 1], n[..., 2:3]], -1),
                      np.concatenate([D[:, :, 2], np.zeros(D.shape[:2] + (1,))], -1)]
        dt = _precision(precision, len(pages) * planes[0].shape[0] * planes[0].shape[1] * 16)
        self.atlas = Atlas([gaussian_chain(_to_gl(p), levels) for p in pages], levels, dt)
        self.view_lut = _lookup(self.view_tri, f"{self.path} views")
        self.light_lut = _lookup(self.light_tri, f"{self.path} lights")
        self.mapped = m.coef(0) is not None
        self.fetches = 4 + 3 * 4 + (9 if self.mapped else 0)
        self.int_fetches = 4
        if self.mapped:
            self._build_tables()

    def _build_tables(self):
        """Mapping tables: rows (view, light cell, channel), MAP_SAMPLES encoded values, rgba = the cell's
        three lights' polynomial (unclipped) and their identity flags (bit j: light j is the identity)."""
        from ..core.models.reflectance.plm import is_identity
        from numpy.polynomial import chebyshev as Cb
        m = self.model
        cells = self.light_lut.cell_vertices   # (n_cells, 3)
        nc = len(cells)
        x = np.linspace(0.0, 1.0, MAP_SAMPLES)
        rows = np.zeros((m.n_views, nc, 3, MAP_SAMPLES, 4), np.float64)
        for v in range(m.n_views):
            coef = m.coef(v)                                   # (L, 3, K)
            vals = Cb.chebval(2 * x - 1, np.moveaxis(coef, -1, 0))  # (L, 3, S)
            ident = is_identity(coef)                          # (L, 3)
            vals = np.where(ident[..., None], x[None, None, :], vals)
            for j in range(3):
                rows[v, :, :, :, j] = vals[cells[:, j]]
                rows[v, :, :, :, 3] += ident[cells[:, j]][..., None] * (1 << j)
        rows = rows.reshape(-1, MAP_SAMPLES, 4)
        self.map_rows = rows.astype(np.float32)
        self.n_lcells = nc

    @property
    def defines(self):
        return {"MAPPED": 1} if self.mapped else {}

    def _upload(self, ctx):
        import moderngl
        self._gl["par"] = self.atlas.upload(ctx)
        _lookup_textures(ctx, self._gl, self.view_lut, self.light_lut)
        if self.mapped:
            R = len(self.map_rows)
            max_size = int(ctx.info.get("GL_MAX_TEXTURE_SIZE", 16384))
            cols = max(1, min(max_size // MAP_SAMPLES, -(-R // max_size) if R > max_size else 1))
            while -(-R // cols) > max_size:
                cols += 1
            h = -(-R // cols)
            img = np.zeros((h, cols * MAP_SAMPLES, 4), np.float32)
            for r in range(R):
                img[r // cols, (r % cols) * MAP_SAMPLES:(r % cols + 1) * MAP_SAMPLES] = self.map_rows[r]
            tex = ctx.texture((cols * MAP_SAMPLES, h), 4, img.tobytes(), dtype="f4")
            tex.filter = (moderngl.LINEAR, moderngl.LINEAR)
            tex.repeat_x = tex.repeat_y = False
            self._gl["map"] = tex
            self._map_layout = (cols, cols * MAP_SAMPLES, h)

    def bind(self, prog, unit, set_uniform):
        unit = _bind_lookups(prog, set_uniform, self._gl, self.view_lut, self.light_lut, unit)
        unit = self._bind_atlas(prog, set_uniform, "par", self.atlas, self._gl["par"], unit, self.tpm)
        set_uniform(prog, "white", float(self.white))
        if self.mapped:
            self._gl["map"].use(location=unit)
            set_uniform(prog, "map_tex", unit)
            cols, w, h = self._map_layout
            set_uniform(prog, "map_cols", cols)
            set_uniform(prog, "map_n", MAP_SAMPLES)
            set_uniform(prog, "map_inv", (1.0 / w, 1.0 / h))
            set_uniform(prog, "n_lcells", self.n_lcells)
            unit += 1
        return unit

    def shade_cpu(self, fd, sel):
        from ..core.models.reflectance.plm import apply_mapping, decode, encode, is_identity
        L = fd.light_vectors(sel)
        vi, vw = self.view_tri.weights(fd.view_vectors(sel))
        st, lod = _st(fd, sel, self.tpm), _lod(fd, sel, self.tpm)
        if self.mapped:
            li, lw = self.light_tri.weights(L)
        out = np.zeros((len(st), 3))
        for k in range(3):
            v = vi[:, k]
            pages = [self.atlas.sample(v * 4 + j, st, lod) for j in range(4)]
            rho = pages[0][:, :3]
            n = np.stack([pages[0][:, 3], pages[1][:, 3], pages[2][:, 3]], 1)
            D = np.stack([pages[1][:, :3], pages[2][:, :3], pages[3][:, :3]], 1)   # (n, 3 channels, 3)
            s = np.einsum("ncj,nj->nc", D, L)
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                y = np.where(s > 1e-9, rho * np.exp(np.minimum(n * np.log(np.where(s > 1e-9, s, 1.0)), 80.0)), 0.0)
            if self.mapped:
                y = self._map_cpu(v, li, lw, y)
            out += vw[:, k:k + 1] * y
        return out

    def _map_cpu(self, v, li, lw, y):
        """The mapping of eq. 8.13 at each pixel's light: blended Chebyshev coefficients (mapping_at),
        clipped and decoded; the identity when every weighted light's mapping is the identity."""
        from ..core.models.reflectance.plm import apply_mapping, decode, encode, is_identity
        coef = np.asarray(self.model.arrays["coef"], np.float64)            # (V, L, 3, K)
        c = coef[v[:, None], li]                                              # (n, 3 lights, 3, K)
        cw = np.einsum("nj,njck->nck", lw, c)
        ident = is_identity(c)                                                # (n, 3, 3)
        all_ident = np.all(ident | (lw[:, :, None] <= 0), axis=1)            # (n, 3 channels)
        s = encode(y, self.white)
        mapped = decode(apply_mapping(cw, s), self.white)
        return np.where(all_ident, y, mapped)


# --------------------------------------------------------------------------- the probabilistic (MRF) model

RELIGHT = {"none": 0, "bump": 1, "parallax": 2, "displacement": 1}


class MRFSource(Source):
    """The probabilistic BTF model (thesis ch. 7): subspace images synthesised once at ``size`` (periodic),
    looked up through the cluster index for the fragment's nine (view, light) pairs, relit by the tiled
    range map: ``relight`` 'parallax' (parallax + bump, thesis 7.5.3, the default), 'bump', 'displacement'
    (vertices displaced along the normal by the range map, 4.3.2, plus bump shading) or 'none'.
    """

    kind = "mrf"
    glsl = "src_mrf.glsl"
    uses_lookup = True

    def __init__(self, model, *, size: int | None = None, seed: int = 0, relight: str = "parallax",
                 strength: float | None = None, ambient: float = 0.15, precision: str = "auto",
                 max_levels: int = 4, sample_mm: float | None = None, dataset=None):
        super().__init__()
        from ..core.models.mrf.model import ProbabilisticBTFModel, load_btf_model
        from ..core.models.mrf.relight import height_normals
        m = model if isinstance(model, ProbabilisticBTFModel) else load_btf_model(model)
        if relight not in RELIGHT:
            raise InputError("relight", f"one of {sorted(RELIGHT)}", repr(relight))
        self.model = m
        self.path = None if m.path is None else Path(m.path)
        self.dataset = None if self.path is None else dataset_of_model(self.path)
        th, tw = (int(x) for x in m.attrs.get("train_size", (128, 128)))
        self.sample_shape = (th, tw)
        _check_dataset(self, dataset)
        if sample_mm is None and self.dataset is not None:
            from ..core.store import open_dataset
            with open_dataset(self.dataset) as ds:
                sample_mm = sample_width_mm(ds)
        self.sample_mm = float(sample_mm or DEFAULT_SAMPLE_MM)
        self.tpm = tw / self.sample_mm
        if size is None:
            t = int(m.range_tiles.shape[1]) if m.range_tiles is not None else 64
            size = t * 2
            while size < max(th, tw):
                size += t
        size = int(size)
        self.size = size
        self.relight = relight if m.range_tiles is not None else "none"
        self.strength = float(m.attrs.get("relight_strength", 1.0) if strength is None else strength)
        self.ambient = float(ambient)
        self.view_tri = _triangulation(m.views, f"{self.path or 'model'} views")
        self.light_tri = _triangulation(m.lights, f"{self.path or 'model'} lights")
        levels = mip_levels_for(size, size, max_levels)
        subs = [np.asarray(m.subspace_image(k, (size, size), seed), np.float64) for k in range(m.n_subspaces)]
        subs = [s if s.shape[2] == 3 else np.repeat(s, 3, axis=2) for s in subs]
        dt = _precision(precision, (len(subs) + 1) * size * size * 16)
        self.atlas = Atlas([gaussian_chain(_to_gl(s), levels) for s in subs], levels, dt)
        if m.range_tiles is not None:
            h = np.asarray(m.range_map((size, size), seed), np.float64) * self.strength
            nrm = height_normals(h)   # image orientation, (x right, y up, z out)
            relief = np.concatenate([nrm, h[..., None]], -1)
            self.h_mean = float(h.mean())
        else:
            relief = np.concatenate([np.zeros((size, size, 2)), np.ones((size, size, 1)), np.zeros((size, size, 1))], -1)
            self.h_mean = 0.0
        self.relief = Atlas([gaussian_chain(_to_gl(relief), levels)], levels, "f4")
        self.normals0 = self.relief.chains[0][0][..., :3].reshape(-1, 3).astype(np.float64)
        self.view_lut = _lookup(self.view_tri, f"{self.path} views")
        self.light_lut = _lookup(self.light_tri, f"{self.path} lights")
        # cluster index per (view, light cell): the cell's three lights
        idx = np.asarray(m.index, np.int64)
        if idx.max() >= 1024:
            raise InputError(self.path or "model", "at most 1024 subspaces", str(int(idx.max()) + 1))
        cv = self.light_lut.cell_vertices
        c = idx[:, cv]                                            # (V, cells, 3)
        self.cidx = (c[..., 0] | (c[..., 1] << 10) | (c[..., 2] << 20)).astype(np.uint32)
        # mean shading per light over the projected disc (the bump filter's normalisation)
        self.norm_n = 256
        g = -np.pi / 2 + (np.arange(self.norm_n) + 0.5) * np.pi / self.norm_n
        X, Y = np.meshgrid(g, g)
        th_ = np.minimum(np.hypot(X, Y), np.pi / 2)
        ph_ = np.arctan2(Y, X)
        self.norm_table = self._mean_shading(sph_to_vec(th_.ravel(), ph_.ravel())).reshape(self.norm_n, self.norm_n)
        self.fetches = 4 + 3 + 9 + {"none": 0, "bump": 2, "parallax": 3, "displacement": 2}[self.relight]
        self.int_fetches = 4 + 3
        self.displacement = self.relight == "displacement"

    def _mean_shading(self, l) -> np.ndarray:
        """mean over the range map of ambient + max(0, n·l), for light vectors l (n, 3)."""
        out = np.empty(len(l))
        for i in range(0, len(l), 256):
            out[i:i + 256] = (self.ambient + np.maximum(self.normals0 @ l[i:i + 256].T, 0.0)).mean(0)
        return out

    @property
    def defines(self):
        return {"DISPLACE": 1} if self.displacement else {}

    def _upload(self, ctx):
        import moderngl
        self._gl["sub"] = self.atlas.upload(ctx)
        self._gl["rel"] = self.relief.upload(ctx)
        _lookup_textures(ctx, self._gl, self.view_lut, self.light_lut)
        V, nc = self.cidx.shape
        t = ctx.texture((nc, V), 1, np.ascontiguousarray(self.cidx).tobytes(), dtype="u4")
        t.filter = (moderngl.NEAREST, moderngl.NEAREST)
        self._gl["cidx"] = t
        nt = ctx.texture((self.norm_n, self.norm_n), 1, self.norm_table.astype(np.float32).tobytes(), dtype="f4")
        nt.filter = (moderngl.LINEAR, moderngl.LINEAR)
        nt.repeat_x = nt.repeat_y = False
        self._gl["norm"] = nt

    def bind(self, prog, unit, set_uniform):
        unit = _bind_lookups(prog, set_uniform, self._gl, self.view_lut, self.light_lut, unit)
        unit = self._bind_atlas(prog, set_uniform, "sub", self.atlas, self._gl["sub"], unit, self.tpm)
        unit = self._bind_atlas(prog, set_uniform, "rel", self.relief, self._gl["rel"], unit)
        for name in ("cidx", "norm"):
            self._gl[name].use(location=unit)
            set_uniform(prog, name + "_tex", unit)
            unit += 1
        set_uniform(prog, "ambient", self.ambient)
        set_uniform(prog, "relight", RELIGHT[self.relight])
        set_uniform(prog, "h_mean", self.h_mean)
        if self.displacement:
            set_uniform(prog, "relief_tex", unit - 3)
            u = self.relief.uniforms()
            set_uniform(prog, "relief_g0", u["g0"])
            set_uniform(prog, "relief_g1", u["g1"])
            set_uniform(prog, "relief_maxlod", u["maxlod"])
            set_uniform(prog, "relief_texels_per_mm", self.tpm)
            set_uniform(prog, "displace_mm", 1.0 / self.tpm)
        return unit

    def shade_cpu(self, fd, sel):
        Vv, Lv = fd.view_vectors(sel), fd.light_vectors(sel)
        vi, li, w = pair_weights(self.view_tri, self.light_tri, Vv, Lv)
        st, lod = _st(fd, sel, self.tpm), _lod(fd, sel, self.tpm)
        n = len(st)
        if self.relight == "parallax":
            h = self.relief.sample(np.zeros(n, np.int64), st, lod)[:, 3]
            r = np.hypot(Vv[:, 0], Vv[:, 1])
            tv = np.minimum(np.arctan2(r, Vv[:, 2]), np.radians(80.0))
            with np.errstate(invalid="ignore", divide="ignore"):
                k = np.where(r > 0, np.tan(tv) * (h - self.h_mean) / np.where(r > 0, r, 1.0), 0.0)
            st = st + k[:, None] * Vv[:, :2]
        D = self.model.n_subspaces
        wsub = np.zeros((n, D))
        cl = np.asarray(self.model.index, np.int64)[vi, li]          # (n, 9)
        for k in range(9):
            np.add.at(wsub, (np.arange(n), cl[:, k]), w[:, k])
        out = np.zeros((n, 3))
        for c in np.flatnonzero(wsub.max(0) > 0):
            rows = wsub[:, c] > 0
            out[rows] += wsub[rows, c:c + 1] * self.atlas.sample(np.full(int(rows.sum()), c), st[rows], lod[rows])[:, :3]
        if self.relight != "none":
            nr = self.relief.sample(np.zeros(n, np.int64), st, lod)[:, :3]
            ln = np.linalg.norm(nr, axis=1, keepdims=True)
            nr = np.where(ln > 0, nr / np.where(ln > 0, ln, 1.0), [0.0, 0.0, 1.0])
            S = self._mean_shading(Lv)
            out *= ((self.ambient + np.maximum(np.sum(nr * Lv, 1), 0.0)) / S)[:, None]
        return out


# --------------------------------------------------------------------------- factory

def _kind_of(path: Path) -> str | None:
    try:
        meta = json.loads((path / "meta.json").read_text())
    except (OSError, ValueError):
        return None
    a = meta.get("attrs", {})
    if "kinds" in a:
        return "mrf"
    return a.get("kind")


def open_source(material: Material, base=None) -> Source:
    """The :class:`Source` of a scene material. ``path`` is a dataset (original, plain, or a model kind:
    the dataset's latest model of that kind) or a model folder."""
    opts = dict(material.options)
    kind = material.source
    path = None if material.path is None else Path(material.path)
    if path is not None and base is not None and not path.is_absolute():
        path = Path(base) / path
    if kind == "plain":
        return PlainSource(path, **opts)
    if path is None:
        raise InputError(f"material {kind!r}", "a dataset or model path", "none")
    if not path.exists():
        raise InputError(path, f"a dataset or {kind} model folder", "no such folder")
    if kind == "original":
        if not (path / "btf.json").exists():
            raise InputError(path, "a BTF dataset folder (btf.json) for the original source",
                             "a model folder" if (path / "meta.json").exists() else "no btf.json")
        return OriginalSource(path, **opts)
    model_dir = _model_dir(path, kind)
    found = _kind_of(model_dir)
    if kind == "mrf":
        if found != "mrf":
            raise InputError(model_dir, "a probabilistic (MRF) BTF model", f"kind {found!r}")
        return MRFSource(model_dir, **opts)
    if found != kind:
        raise InputError(model_dir, f"a {kind} model", f"kind {found!r}")
    return ReflectanceSource(model_dir, **opts)


def _model_dir(path: Path, kind: str) -> Path:
    """A model version folder for ``kind`` from a version folder, a product folder or a dataset."""
    if (path / "meta.json").exists():
        return path
    if (path / "btf.json").exists():
        derived = path / "derived"
        names = [f"model-{kind}"] if kind != "mrf" else \
            [f"model-{k}" for k in ("car2d", "car3d", "gmrf", "mrf")]
        cands = []
        for nm in names:
            d = derived / nm
            if d.is_dir():
                vs = sorted(q for q in d.iterdir() if q.is_dir() and q.name.isdigit() and (q / "meta.json").exists())
                if vs:
                    cands.append(vs[-1])
        if not cands:
            raise InputError(path, f"a dataset holding a fitted {kind} model (derived/{names[0]})", "none")
        return max(cands, key=lambda q: q.stat().st_mtime)
    versions = sorted(q for q in path.iterdir() if q.is_dir() and q.name.isdigit() and (q / "meta.json").exists()) \
        if path.is_dir() else []
    if versions:
        return versions[-1]
    raise InputError(path, f"a {kind} model folder, model product folder or dataset", "none of these")
