"""The result of a segmentation: :class:`Segmentation` (cluster index, representatives, estimates, features)
and its storage as the versioned derived product ``segmentation`` (arrays ``index``, ``representatives``,
``centres``, ``features``, ``mean_lab``, per-cluster statistics).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import DatasetError
from .clustering import cluster_means

__all__ = ["PRODUCT", "Segmentation", "save_segmentation", "load_segmentation", "version_label"]

#: Name of the derived product.
PRODUCT = "segmentation"


@dataclass
class Segmentation:
    """A segmentation of a BTF into subspaces.

    Attributes
    ----------
    index : int32 (V, L)
        Cluster of every (view, light) pair: the cluster index of thesis fig. 6.2.
    representatives : int32 (D, 2)
        (view, light) of each cluster's representative image.
    features : float32 (V*L, F) or None
        The features clustered (needed to split clusters or recompute centres in review).
    mean_lab : float32 (V*L, 3) or None
        Mean L*, a*, b* of every image.
    clusters_pca, clusters_split : int or None
        The dimensionality D estimated by PCA energy (eq. 6.6) and by splitting (6.2).
    eigenvalues : float64 array or None
        Eigenvalues of the PCA estimate, descending.
    params : dict
        Every parameter used.
    attrs : dict
        Extra attributes (review information, history, timings).
    """

    index: np.ndarray
    representatives: np.ndarray
    features: np.ndarray | None = None
    mean_lab: np.ndarray | None = None
    clusters_pca: int | None = None
    clusters_split: int | None = None
    eigenvalues: np.ndarray | None = None
    params: dict = field(default_factory=dict)
    attrs: dict = field(default_factory=dict)

    @property
    def n_clusters(self) -> int:
        return int(len(self.representatives))

    @property
    def shape(self) -> tuple:
        return tuple(self.index.shape)

    @property
    def labels(self) -> np.ndarray:
        """Flat cluster labels, (view, light) row-major."""
        return self.index.ravel()

    def centres(self) -> np.ndarray | None:
        if self.features is None:
            return None
        return cluster_means(self.features, self.labels, self.n_clusters)

    def members(self, cluster: int) -> np.ndarray:
        """(view, light) pairs of a cluster, (n, 2)."""
        return np.argwhere(self.index == cluster)

    def statistics(self) -> dict:
        """Per-cluster statistics: size, inner variance J_k (6.3), mean / max distance to the centre,
        distance of the representative, mean Lab, mean view and light polar angle indices."""
        D = self.n_clusters
        lab = self.labels
        sizes = np.bincount(lab, minlength=D)
        out = {"size": sizes.astype(np.int32)}
        if self.features is not None:
            C = self.centres()
            d = np.linalg.norm(self.features - C[lab], axis=1)
            J = np.bincount(lab, weights=d, minlength=D)
            out["inner_variance"] = J.astype(np.float64)
            out["mean_distance"] = (J / np.maximum(sizes, 1)).astype(np.float64)
            mx = np.zeros(D)
            np.maximum.at(mx, lab, d)
            out["max_distance"] = mx
            flat = self.representatives[:, 0] * self.shape[1] + self.representatives[:, 1]
            out["representative_distance"] = d[flat].astype(np.float64)
        if self.mean_lab is not None:
            out["mean_lab"] = cluster_means(self.mean_lab, lab, D).astype(np.float64)
        return out

    def summary(self) -> dict:
        st = self.statistics()
        return {"clusters": self.n_clusters, "clusters_pca": self.clusters_pca,
                "clusters_split": self.clusters_split, "sizes": st["size"].tolist(),
                "representatives": self.representatives.tolist(),
                "inner_variance": st.get("inner_variance", np.zeros(0)).round(4).tolist()}

    def to_arrays(self) -> dict:
        arrays = {"index": self.index.astype(np.int32), "representatives": self.representatives.astype(np.int32)}
        if self.features is not None:
            arrays["features"] = self.features.astype(np.float32)
            arrays["centres"] = self.centres()
        if self.mean_lab is not None:
            arrays["mean_lab"] = self.mean_lab.astype(np.float32)
        if self.eigenvalues is not None:
            arrays["eigenvalues"] = np.asarray(self.eigenvalues, np.float64)
        for k, v in self.statistics().items():
            arrays[f"stat_{k}"] = v
        return arrays

    def to_attrs(self) -> dict:
        a = dict(self.attrs)
        a.update({"clusters": self.n_clusters, "clusters_pca": self.clusters_pca,
                  "clusters_split": self.clusters_split, "params": self.params})
        return a


def save_segmentation(ds, seg: Segmentation, provenance: list | None = None):
    """Store ``seg`` as a new version of the derived product ``segmentation``; returns the Derived."""
    from ..store import provenance_step
    if provenance is None:
        provenance = [provenance_step("segment", seg.params, inputs=[str(ds.path)])]
    return ds.save_derived(PRODUCT, seg.to_arrays(), seg.to_attrs(), provenance)


def load_segmentation(ds, version: int | None = None) -> tuple[Segmentation, object]:
    """Load a stored segmentation (latest version by default); returns (Segmentation, Derived)."""
    d = ds.load_derived(PRODUCT, version)
    names = set(d.array_names)
    for k in ("index", "representatives"):
        if k not in names:
            raise DatasetError(d.path, f"array {k!r} in a segmentation", f"only {sorted(names)}")
    a = d.attrs
    seg = Segmentation(index=d.array("index").astype(np.int32),
                       representatives=d.array("representatives").astype(np.int32),
                       features=d.array("features") if "features" in names else None,
                       mean_lab=d.array("mean_lab") if "mean_lab" in names else None,
                       clusters_pca=a.get("clusters_pca"), clusters_split=a.get("clusters_split"),
                       eigenvalues=d.array("eigenvalues") if "eigenvalues" in names else None,
                       params=dict(a.get("params", {})),
                       attrs={k: v for k, v in a.items()
                              if k not in ("clusters", "clusters_pca", "clusters_split", "params")})
    V, L = ds.n_views, ds.n_lights
    if seg.index.shape != (V, L):
        raise DatasetError(d.path, f"a cluster index of shape {(V, L)}", f"shape {seg.index.shape}")
    return seg, d


def version_label(derived) -> str:
    """One line describing a stored segmentation version (for lists)."""
    a = derived.attrs
    s = f"v{derived.version}: {a.get('clusters', '?')} clusters"
    if a.get("reviewed"):
        s += f", reviewed by {a.get('reviewer', '?')} {str(a.get('review_time', ''))[:16].replace('T', ' ')}"
    else:
        s += f", computed {str(derived.meta.get('created', ''))[:16].replace('T', ' ')}"
    return s
