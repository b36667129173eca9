"""Reflectance BTF models (LM, PLM, PLM-C) in memory and on disk.

Storage
-------
A fitted model is a derived product of its dataset, ``derived/model-<kind>/NNN/`` (see
:meth:`~btfstudio.core.store.BTFDataset.save_derived`), holding ``meta.json`` (attributes: kind,
view and light directions in degrees, ``white``, polynomial degree, MAE per reflectance field,
fit settings; provenance) and one ``.npy`` per array:

========  =====================================  ============================================
kind      arrays                                 meaning
========  =====================================  ============================================
lm        params (V, H, W, 3, 5) float32         (ρ, Dx, Dy, Dz, n) per view, pixel, channel
plm       params, coef (V, L, 3, K) float32      + Chebyshev mapping coefficients per image
plmc      index (V, H, W) uint8/uint16,          cluster index per view and pixel (shared by the
          table (V, M, 3, 5), coef (V, L, 3, K)  channels, ``index_mode='rgb'``) or (V, H, W, 3)
                                                 per channel (``'channel'``, the thesis); cluster
                                                 parameter tables and mappings (float16 default)
========  =====================================  ============================================

A version folder can also be used on its own (copy it anywhere): :func:`load_model` accepts a
version folder, a product folder (latest version), or a dataset folder plus a kind.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ...errors import InputError
from ...geometry import HemisphereTriangulation, sph_to_vec_deg
from .lafortune import lafortune_eval
from .plm import apply_mappings_field

__all__ = ["ReflectanceModel", "load_model", "find_model_dir"]


@dataclass
class ReflectanceModel:
    """A fitted LM / PLM / PLM-C model of a BTF dataset.

    Attributes
    ----------
    kind : 'lm', 'plm' or 'plmc'
    views, lights : (V, 2), (L, 2) directions in degrees.
    arrays : dict of the stored arrays (see the module docstring).
    attrs : dict of attributes (``white``, ``degree``, ``mae``...).
    """

    kind: str
    views: np.ndarray
    lights: np.ndarray
    arrays: dict
    attrs: dict = field(default_factory=dict)
    path: Path | None = None

    # ----------------------------------------------------------------- parameters
    @property
    def white(self) -> float:
        return float(self.attrs.get("white", 1.0))

    @property
    def n_views(self) -> int:
        return len(self.views)

    @property
    def n_lights(self) -> int:
        return len(self.lights)

    @property
    def shape(self) -> tuple[int, int]:
        if "params" in self.arrays:
            return tuple(self.arrays["params"].shape[1:3])
        return tuple(self.arrays["index"].shape[1:3])

    def view_params(self, v: int) -> np.ndarray:
        """LM parameters (H, W, 3, 5) float32 of view ``v`` (looked up through the clusters for PLM-C)."""
        if "params" in self.arrays:
            return np.asarray(self.arrays["params"][v], np.float32)
        idx = np.asarray(self.arrays["index"][v]).astype(np.int64)
        table = np.asarray(self.arrays["table"][v], np.float32)  # (M, 3, 5)
        if idx.ndim == 2:  # one index shared by the channels
            return table[idx]  # (H, W, 3, 5)
        return np.stack([table[idx[..., c], c] for c in range(table.shape[1])], axis=2)

    def coef(self, v: int):
        """Mapping coefficients (L, 3, K) of view ``v``, or None for LM."""
        c = self.arrays.get("coef")
        return None if c is None else np.asarray(c[v], np.float64)

    # ----------------------------------------------------------------- images at sampled directions
    def lm_images(self, v: int, lights=None) -> np.ndarray:
        """LM images (L', H, W, 3) of view ``v`` at light indices ``lights`` (default all)."""
        li = np.arange(self.n_lights) if lights is None else np.atleast_1d(lights)
        return lafortune_eval(self.view_params(v), self.lights[li])

    def field(self, v: int, lights=None) -> np.ndarray:
        """Model images (L', H, W, 3) linear of view ``v`` at sampled light indices (default all)."""
        li = np.arange(self.n_lights) if lights is None else np.atleast_1d(lights)
        lm = self.lm_images(v, li)
        c = self.coef(v)
        if c is None:
            return lm
        return apply_mappings_field(lm, c[li], white=self.white)

    def image(self, v: int, l: int) -> np.ndarray:
        return self.field(v, [l])[0]

    # ----------------------------------------------------------------- synthesis (thesis 8.2.5)
    @property
    def view_triangulation(self) -> HemisphereTriangulation:
        if not hasattr(self, "_vt"):
            self._vt = HemisphereTriangulation(sph_to_vec_deg(self.views[:, 0], self.views[:, 1]))
        return self._vt

    @property
    def light_triangulation(self) -> HemisphereTriangulation:
        if not hasattr(self, "_lt"):
            self._lt = HemisphereTriangulation(sph_to_vec_deg(self.lights[:, 0], self.lights[:, 1]))
        return self._lt

    def _view_weights(self, theta_v, phi_v):
        """Barycentric weights of the three nearest views; with fewer than three views (or a
        degenerate set) the nearest view alone."""
        q = sph_to_vec_deg(theta_v, phi_v)[None]
        try:
            return self.view_triangulation.weights(q)
        except InputError:
            d = sph_to_vec_deg(self.views[:, 0], self.views[:, 1]) @ q[0]
            return np.array([[int(np.argmax(d)), 0, 0]]), np.array([[1.0, 0.0, 0.0]])

    def render_view(self, v: int, theta_l: float, phi_l: float) -> np.ndarray:
        """View ``v`` at any light: LM at the light, mapping interpolated between the 3 nearest lights."""
        light = sph_to_vec_deg(theta_l, phi_l)
        lm = lafortune_eval(self.view_params(v), light[None])[0]
        cw = self.mapping_at(v, light)
        if cw is None:
            return lm
        return apply_mappings_field(lm[None], cw[None], white=self.white)[0]

    def mapping_at(self, v: int, light):
        """Mapping coefficients (3, K) of view ``v`` at any light (a unit vector): the barycentric blend of
        the three nearest lights' mappings (they are linear in the coefficients); None for LM."""
        c = self.coef(v)
        if c is None:
            return None
        li, lw = self.light_triangulation.weights(np.asarray(light, float)[None])
        return np.tensordot(lw[0], c[li[0]], axes=(0, 0))

    def render(self, theta_l: float, phi_l: float, theta_v: float, phi_v: float) -> np.ndarray:
        """An image (H, W, 3) linear for any (θl, φl, θv, φv) in degrees.

        The three nearest views (barycentric weights, :class:`HemisphereTriangulation`) are each
        evaluated at the light (:meth:`render_view`) and blended with their weights (thesis 8.2.5,
        three-image interpolation). Directions outside the sampled caps are clamped (geometry.py).
        """
        vi, vw = self._view_weights(theta_v, phi_v)
        out = None
        for k in range(3):
            if vw[0, k] <= 0:
                continue
            img = self.render_view(int(vi[0, k]), theta_l, phi_l) * np.float32(vw[0, k])
            out = img if out is None else out + img
        return out.astype(np.float32)

    # ----------------------------------------------------------------- summary
    def info(self) -> dict:
        H, W = self.shape
        d = {"kind": self.kind, "views": self.n_views, "lights": self.n_lights, "height": H, "width": W,
             "arrays": {k: [list(np.shape(a)), str(np.asarray(a).dtype)] for k, a in self.arrays.items()}}
        for k in ("mae", "bytes", "compression", "raw_bytes"):
            if k in self.attrs:
                d[k] = self.attrs[k]
        if self.path is not None:
            d["path"] = str(self.path)
        return d


def find_model_dir(path, kind: str | None = None) -> Path:
    """The version folder of a model: ``path`` itself, the latest version of a product folder, or
    the latest ``model-<kind>`` (default: plmc, plm, lm in that order of preference) of a dataset."""
    p = Path(path)
    if (p / "meta.json").exists():
        return p
    if p.is_dir():
        versions = sorted(q for q in p.iterdir() if q.is_dir() and q.name.isdigit() and (q / "meta.json").exists())
        if versions:
            return versions[-1]
        if (p / "btf.json").exists():
            from ..registry import model_kinds
            kinds = [kind] if kind else [k for k in ("plmc", "plm", "lm")] + \
                [k for k in model_kinds() if k not in ("plmc", "plm", "lm")]
            for k in kinds:
                d = p / "derived" / f"model-{k}"
                if d.is_dir():
                    try:
                        return find_model_dir(d)
                    except InputError:
                        continue
            raise InputError(p, f"a dataset holding a fitted model{' ' + repr(kind) if kind else ''}",
                             "no model-* derived product")
    raise InputError(p, "a model folder (derived/model-KIND/NNN), a model product folder or a dataset",
                     "no such folder" if not p.exists() else "none of these")


def load_model(path, kind: str | None = None) -> ReflectanceModel:
    """Load a reflectance model from a version folder, a product folder, or a dataset (+ kind)."""
    d = find_model_dir(path, kind)
    try:
        meta = json.loads((d / "meta.json").read_text())
    except (OSError, ValueError) as exc:
        raise InputError(d / "meta.json", "a model metadata file", f"unreadable ({exc})") from exc
    attrs = meta.get("attrs", {})
    k = attrs.get("kind")
    if k not in ("lm", "plm", "plmc"):
        raise InputError(d, "a reflectance model (kind lm, plm or plmc)", f"kind {k!r}")
    arrays = {}
    for name in meta.get("arrays", []):
        f = d / f"{name}.npy"
        try:
            arrays[name] = np.load(f, mmap_mode="r", allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise InputError(f, "a NumPy array file", f"unreadable ({exc})") from exc
    need = {"lm": ("params",), "plm": ("params", "coef"), "plmc": ("index", "table", "coef")}[k]
    missing = [n for n in need if n not in arrays]
    if missing:
        raise InputError(d, f"arrays {need}", f"missing {missing}")
    return ReflectanceModel(k, np.asarray(attrs["views"], float), np.asarray(attrs["lights"], float),
                            arrays, attrs, d)
