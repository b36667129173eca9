"""Pictures of a segmentation: distinct cluster colours, the cluster index as thesis fig. 6.2, the
representatives framed in their cluster colour."""
from __future__ import annotations

import numpy as np

from .result import Segmentation

__all__ = ["PALETTE", "cluster_colours", "index_image", "representative_montage"]


#: Distinct colours for cluster ids (Kelly's 22 colours of maximum contrast, white and black left out).
PALETTE = np.array([
    (242, 243, 244), (243, 195, 0), (135, 86, 146), (243, 132, 0), (161, 202, 241), (190, 0, 50),
    (194, 178, 128), (132, 132, 130), (0, 136, 86), (230, 143, 172), (0, 103, 165), (249, 147, 121),
    (96, 78, 151), (246, 166, 0), (179, 68, 108), (220, 211, 0), (136, 45, 23), (141, 182, 0),
    (101, 69, 34), (226, 88, 34), (43, 61, 38)], np.uint8)[1:]


def cluster_colours(n: int) -> np.ndarray:
    """``n`` distinct uint8 RGB colours (Kelly's palette, then golden-ratio hues beyond 20)."""
    if n <= len(PALETTE):
        return PALETTE[:n].copy()
    import colorsys
    extra = [tuple(int(255 * c) for c in colorsys.hsv_to_rgb((i * 0.618034) % 1.0, 0.65 + 0.3 * (i % 2),
                                                              0.95 - 0.3 * (i % 3 == 2)))
             for i in range(n - len(PALETTE))]
    return np.concatenate([PALETTE, np.array(extra, np.uint8)])


def index_image(index, cell: int = 4, *, lights_down: bool = True, grid: bool = False) -> np.ndarray:
    """The cluster index (V, L) as a picture, one colour per cluster, ``cell`` pixels per image.

    With ``lights_down`` (default, as thesis fig. 6.2, where light elevation makes horizontal
    stripes) rows are lights and columns views: uint8 (L*cell, V*cell, 3); otherwise views down.
    With ``grid``, every cell's last row and column are darkened.
    """
    idx = np.asarray(index)
    if lights_down:
        idx = idx.T
    img = cluster_colours(int(idx.max()) + 1)[idx]
    img = np.repeat(np.repeat(img, cell, axis=0), cell, axis=1)
    if grid and cell >= 3:
        img = img.copy()
        img[cell - 1::cell] = (img[cell - 1::cell] * 0.6).astype(np.uint8)
        img[:, cell - 1::cell] = (img[:, cell - 1::cell] * 0.6).astype(np.uint8)
    return img


def representative_montage(ds, seg: Segmentation, *, columns: int = 8, border: int = 3,
                           scale: float | None = None) -> np.ndarray:
    """The representative images side by side, each framed in its cluster colour; uint8 RGB."""
    from ..colour import to_srgb8
    if scale is None:
        scale = float(seg.params.get("features", {}).get("scale", 1.0))
    D = seg.n_clusters
    cols = max(1, min(columns, D))
    rows = (D + cols - 1) // cols
    H, W = ds.height, ds.width
    th, tw = H + 2 * border, W + 2 * border
    out = np.full((rows * th, cols * tw, 3), 255, np.uint8)
    colours = cluster_colours(D)
    for c, (v, l) in enumerate(seg.representatives):
        r, q = divmod(c, cols)
        tile = out[r * th:(r + 1) * th, q * tw:(q + 1) * tw]
        tile[:] = colours[c]
        tile[border:border + H, border:border + W] = to_srgb8(ds.read_image(int(v), int(l)), scale)
    return out
