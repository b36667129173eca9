"""BTF segmentation into subspaces (thesis chapter 6 and section 7.1).

The V × L images of a BTF are described by their cumulative histograms in CIE Lab (D65), one per
channel (eqs. 6.1, 6.2: 3 × 256 = 768 values by default), and clustered with K-means (Alg. 3). Each
cluster (a *subspace*) is represented by the image nearest its centre, and the *cluster index* maps
every (view, light) pair to its subspace (fig. 6.2). The number of clusters, the BTF dimensionality D,
is estimated two ways (section 6.2), and both are reported:

* **PCA energy** (6.2.1, eq. 6.6): the smallest D whose leading eigenvalues of the raw-pixel
  covariance of a window cut from every image hold the fraction F (0.9) of the total;
* **splitting** (6.2): start from ``k_min`` clusters and split the cluster of largest inner
  variance J_k (eq. 6.3) until every cluster holds at most ``max_size`` images or every J_k is at most
  ``variance_fraction`` × J of the unsplit data (or ``k_max`` is reached; the thesis caps D at 20).

Features are computed streaming, one reflectance field at a time, by a Numba kernel that converts to
Lab with a table for the cube root (error < 1e-5 in f, far below one histogram bin) and bins in the
same pass. :func:`lab_cumulative_histograms_reference` is the plain numpy definition the kernel is
tested against.

The result is stored as the versioned derived product ``segmentation`` (arrays ``index``,
``representatives``, ``centres``, ``features``, ``mean_lab``, per-cluster statistics). Analysts
correct it with :class:`SegmentationReview` (reassign, merge, split, choose representatives, undo,
redo, note); saving a review creates a new version that records the reviewer, the time and the whole
history, and leaves every earlier version in place.

The rooms: :mod:`.features` (histograms), :mod:`.clustering` (K-means, the two estimates), :mod:`.result`
(:class:`Segmentation`, storage), :mod:`.review` (:class:`SegmentationReview`), :mod:`.pictures` (cluster
colours, the index picture), :mod:`.workflow` (the stage: :func:`segment`, :func:`segment_dataset`,
:func:`segment_path`), :mod:`.options` (:class:`SegmentOptions`, the stage's options) and :mod:`.synth`
(a synthetic BTF with known groups, for tests and the bench). Every public name is available from this
package (``from btfstudio.core import segment as S; S.segment_dataset(...)``), imported when first used,
so that importing the package (or its options) stays cheap.
"""
from __future__ import annotations

from ..lazy import lazy_exports

_ROOMS = {
    "features": ("DEFAULT_RANGES", "FeatureSpec", "DatasetFeatures", "lab_cumulative_histograms",
                 "lab_cumulative_histograms_reference", "estimate_scale", "dataset_features", "features_from_fields",
                 "feature_block", "features_from_blocks"),
    "clustering": ("pca_dimensionality", "cluster_means", "inner_variance", "kmeans", "split_clustering",
                   "choose_representatives"),
    "result": ("PRODUCT", "Segmentation", "save_segmentation", "load_segmentation", "version_label",
               "segmentation_inputs", "default_version"),
    "review": ("SegmentationReview", "save_review"),
    "pictures": ("PALETTE", "cluster_colours", "index_image", "representative_montage"),
    "workflow": ("segment", "segment_dataset", "segment_features", "segment_path"),
}
__getattr__, __dir__, __all__ = lazy_exports(__name__, globals(), _ROOMS)
