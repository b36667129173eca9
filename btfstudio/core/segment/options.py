"""The options of the segmentation step (``btfstudio segment``, the Segmentation panel,
:func:`btfstudio.core.segment.segment_dataset`): one definition each, see :mod:`btfstudio.core.options`."""
from __future__ import annotations

from dataclasses import dataclass

from ..options import option

__all__ = ["SegmentOptions", "DEFAULT_RANGES", "AUTO_METHODS"]

#: Default histogram ranges of L*, a*, b* (values outside go to the first or last bin).
DEFAULT_RANGES = ((0.0, 100.0), (-128.0, 128.0), (-128.0, 128.0))

#: The dimensionality estimates 'auto' can take D from.
AUTO_METHODS = ("split", "pca")


@dataclass(frozen=True)
class SegmentOptions:
    """Features (thesis eqs. 6.1, 6.2), dimensionality (6.2, eq. 6.6) and K-means (Alg. 3) settings."""

    clusters: int | str = option("auto", "'auto' (D from --auto-method) or a number of clusters", kind="auto_int")
    auto_method: str = option("split", "which dimensionality estimate 'auto' uses (both are reported)",
                              choices=AUTO_METHODS)
    bins: int = option(256, "histogram bins per Lab channel (256 -> 768 values)")
    ranges: tuple = option(DEFAULT_RANGES, "histogram ranges of L*, a*, b*", cli=False)
    window: tuple | None = option(None, "histogram window Y0,Y1,X0,X1 (default: whole image)", kind="window")
    step: int = option(1, "pixel stride of the histograms")
    scale: float | str = option("auto", "exposure factor before Lab, or 'auto'", kind="auto_float")
    pca_window: int = option(20, "side of the raw-pixel PCA window")
    energy: float = option(0.9, "PCA energy fraction F of eq. 6.6")
    eigen_power: float = option(1.0, "power of the eigenvalues summed in eq. 6.6 (1 = variance, 2 = squared)")
    k_min: int = option(1, "clusters the splitting starts from")
    k_max: int = option(20, "most clusters (20, as the thesis)")
    max_size: int | None = option(None, "splitting stops when every cluster has ≤ this many images", kind="int")
    variance_fraction: float = option(0.05, "splitting stops when every J_k ≤ this × J of all data")
    seed: int = option(0, "seed of K-means")
    n_init: int = option(4, "K-means restarts")
    max_iter: int = option(300, "K-means iterations", cli=False)
    cache: bool = option(True, "reuse (or resume) the features of an earlier pass with the same settings",
                         flag="--no-cache")
    mask: str | object = option("dataset", "pixels counted in the histograms: 'dataset' (default: the dataset's "
                                           "stored mask, if any), 'none' or a mask file (image, non-zero inside, or "
                                           ".npy); in core also a bool (H, W) array")
