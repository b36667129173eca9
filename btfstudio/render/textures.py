"""Mip-mapped texture atlases shared by the GL sources and their CPU reference.

A source's images (dataset images, subspace images, parameter planes, relief maps) are *pages* of one
2D atlas texture. Each page is periodic (the tiled enlargement and the MRF synthesis are toroidal), so
the shader wraps the texture coordinate into the page and samples with an explicit level of detail
(``textureLod``): the page carries a wrap-around border of ``2**levels`` texels at level 0 (one texel
at the coarsest level), so bilinear filtering at any level reads exactly what ``GL_REPEAT`` on a texture
of its own would read. Why an atlas and not a texture array: moderngl cannot upload individual mip
levels of an array, and a bonn81 dataset (6561 images) exceeds the 2048 layers many drivers allow.

Mip levels are the source's own **Gaussian pyramid** (thesis 4.1.1, 7.3.3): level k + 1 is
:func:`btfstudio.core.models.pyramid.reduce` of level k (the 5-tap kernel, α = 0.4, periodic),
not the driver's box filter. :func:`sample` is the CPU reference of the shader's ``atlas_lod``:
bilinear filtering with wrap-around per level and linear blending between levels
(``GL_LINEAR_MIPMAP_LINEAR``), the GL conventions for texel centres and level selection.

Arrays here are in *GL orientation*: row 0 is the bottom row (texture v = 0), since texture v
increases upwards like the sample's +y.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.errors import InputError
from ..core.models.pyramid import reduce

__all__ = ["mip_levels_for", "gaussian_chain", "Atlas", "sample", "sample_nearest_rows"]


def mip_levels_for(height: int, width: int, max_levels: int = 4) -> int:
    """The number of extra mip levels (0…max_levels) a page of height × width can have: each level
    must halve both sides exactly and keep at least 2 texels."""
    k = 0
    h, w = int(height), int(width)
    while k < max_levels and h % 2 == 0 and w % 2 == 0 and h >= 4 and w >= 4:
        h //= 2
        w //= 2
        k += 1
    return k


def gaussian_chain(img, levels: int) -> list:
    """[level 0, …, level ``levels``]: the image (H, W, C) and its Gaussian reductions (float64)."""
    a = np.asarray(img, np.float64)
    if a.ndim == 2:
        a = a[..., None]
    out = [a]
    for _ in range(int(levels)):
        out.append(np.asarray(reduce(out[-1]), np.float64).reshape((out[-1].shape[0] // 2, out[-1].shape[1] // 2)
                                                                    + a.shape[2:]))
    return out


@dataclass
class Atlas:
    """Pages of equal size (H, W, C≤4) with their mip chains, laid out in one texture.

    ``pages`` is a list of chains (see :func:`gaussian_chain`), all with ``levels + 1`` entries.
    ``dtype`` 'f2' (half float) or 'f4' (float32): the values the CPU reference samples are the
    uploaded ones (:attr:`chains` holds them after rounding to that precision).
    """

    chains: list
    levels: int
    dtype: str = "f4"

    def __post_init__(self):
        if not self.chains:
            raise InputError("texture atlas", "at least one page", "none")
        h, w, c = self.chains[0][0].shape
        if c > 4:
            raise InputError("texture atlas", "pages with at most 4 channels", f"{c}")
        np_dt = np.float16 if self.dtype == "f2" else np.float32
        self.chains = [[np.asarray(l, np_dt).astype(np.float32) for l in ch] for ch in self.chains]
        self.page_h, self.page_w, self.channels = h, w, c
        self.pad = 2 ** int(self.levels)
        self.pitch = (w + 2 * self.pad, h + 2 * self.pad)
        n = len(self.chains)
        cols = max(1, int(np.ceil(np.sqrt(n * self.pitch[1] / self.pitch[0]))))
        self.cols = min(cols, n)
        self.rows = -(-n // self.cols)
        self.size = (self.cols * self.pitch[0], self.rows * self.pitch[1])

    @property
    def n_pages(self) -> int:
        return len(self.chains)

    @property
    def nbytes(self) -> int:
        return int(self.size[0] * self.size[1] * 4 * (2 if self.dtype == "f2" else 4) * 4 / 3)

    def level_image(self, k: int) -> np.ndarray:
        """The atlas at level k (rows × cols of wrap-padded pages), (H_k, W_k, 4) float32."""
        s = 2 ** k
        W, H = self.size[0] // s, self.size[1] // s
        out = np.zeros((H, W, 4), np.float32)
        pad = self.pad // s
        pw, ph = self.pitch[0] // s, self.pitch[1] // s
        for i, ch in enumerate(self.chains):
            r, c = divmod(i, self.cols)
            lv = ch[k]
            padded = np.pad(lv, ((pad, pad), (pad, pad), (0, 0)), mode="wrap")
            out[r * ph:(r + 1) * ph, c * pw:(c + 1) * pw, :lv.shape[2]] = padded
        return out

    def upload(self, ctx):
        """A moderngl texture holding every level (LINEAR_MIPMAP_LINEAR, levels 0…``levels``)."""
        import moderngl
        max_size = int(ctx.info.get("GL_MAX_TEXTURE_SIZE", 16384))
        if max(self.size) > max_size:
            raise InputError("texture atlas", f"at most {max_size} texels a side (GL_MAX_TEXTURE_SIZE of "
                             f"{ctx.info.get('GL_RENDERER', 'this context')})", f"{self.size[0]}x{self.size[1]} "
                             f"for {self.n_pages} pages of {self.page_w}x{self.page_h}")
        np_dt = np.float16 if self.dtype == "f2" else np.float32
        tex = ctx.texture(self.size, 4, self.level_image(0).astype(np_dt).tobytes(), dtype=self.dtype)
        if self.levels > 0:
            tex.build_mipmaps(0, self.levels)
            for k in range(1, self.levels + 1):
                tex.write(self.level_image(k).astype(np_dt).tobytes(), level=k)
            tex.filter = (moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)
        else:
            tex.filter = (moderngl.LINEAR, moderngl.LINEAR)
        tex.repeat_x = tex.repeat_y = False
        return tex

    def uniforms(self) -> dict:
        """Values of the shader's atlas parameters (see ``atlas.glsl``)."""
        return {"g0": (float(self.cols), float(self.pitch[0]), float(self.pitch[1]), float(self.pad)),
                "g1": (float(self.page_w), float(self.page_h), 1.0 / self.size[0], 1.0 / self.size[1]),
                "maxlod": float(self.levels)}

    def sample(self, page, st, lod) -> np.ndarray:
        """CPU reference of ``atlas_lod``: (N, C) values of pages ``page`` (N,) at content texel
        coordinates ``st`` (N, 2) (x, y; continuous, wrapped) and levels of detail ``lod`` (N,)."""
        page = np.asarray(page, np.int64)
        st = np.asarray(st, np.float64)
        lod = np.clip(np.asarray(lod, np.float64), 0.0, float(self.levels))
        out = np.zeros((len(st), self.channels))
        for p in np.unique(page):
            sel = page == p
            out[sel] = sample(self.chains[p], st[sel], lod[sel])
        return out


def _bilinear_wrap(img, x, y):
    """GL_LINEAR with GL_REPEAT at continuous texel coordinates (x, y) of img (H, W, C)."""
    H, W = img.shape[:2]
    xs, ys = x - 0.5, y - 0.5
    x0, y0 = np.floor(xs), np.floor(ys)
    fx, fy = (xs - x0)[:, None], (ys - y0)[:, None]
    x0 = x0.astype(np.int64) % W
    y0 = y0.astype(np.int64) % H
    x1, y1 = (x0 + 1) % W, (y0 + 1) % H
    return ((1 - fy) * ((1 - fx) * img[y0, x0] + fx * img[y0, x1]) + fy * ((1 - fx) * img[y1, x0] + fx * img[y1, x1]))


def sample(chain, st, lod) -> np.ndarray:
    """Trilinear sampling of one mip chain (GL_LINEAR_MIPMAP_LINEAR, GL_REPEAT) at level-0 texel
    coordinates ``st`` (N, 2) and levels ``lod`` (N,) already clamped to [0, len(chain) − 1]."""
    st = np.asarray(st, np.float64)
    lod = np.asarray(lod, np.float64)
    out = np.zeros((len(st), chain[0].shape[2]))
    top = len(chain) - 1
    d0 = np.floor(lod).astype(np.int64)
    frac = lod - d0
    for k in np.unique(d0):
        sel = d0 == k
        s = 2.0 ** k
        a = _bilinear_wrap(chain[k], st[sel, 0] / s, st[sel, 1] / s)
        if k < top:
            b = _bilinear_wrap(chain[k + 1], st[sel, 0] / (2 * s), st[sel, 1] / (2 * s))
            f = frac[sel, None]
            a = a * (1 - f) + b * f
        out[sel] = a
    return out


def sample_nearest_rows(table, row, x) -> np.ndarray:
    """CPU reference of a 1-D lookup table fetched with linear filtering along x at row centres:
    ``table`` (R, N, C); ``row`` (…) ints; ``x`` (…) in [0, 1] mapped to the N samples' centres."""
    R, N, C = table.shape
    pos = np.clip(np.asarray(x, np.float64), 0.0, 1.0) * (N - 1)
    i0 = np.minimum(np.floor(pos).astype(np.int64), N - 2)
    f = (pos - i0)[..., None]
    row = np.asarray(row, np.int64)
    return table[row, i0] * (1 - f) + table[row, i0 + 1] * f
