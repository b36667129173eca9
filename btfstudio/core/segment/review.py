"""The review of a segmentation: analysts correct it with :class:`SegmentationReview` (reassign, merge,
split, choose representatives, undo, redo, note); saving a review creates a new version that records the
reviewer, the time and the whole history, and leaves every earlier version in place.
"""
from __future__ import annotations

import numpy as np

from ..errors import DatasetError, InputError
from .clustering import kmeans
from .result import PRODUCT, Segmentation, save_segmentation

__all__ = ["SegmentationReview", "save_review"]


class SegmentationReview:
    """Interactive correction of a segmentation, without Qt (the GUI panel is a view over it).

    Every edit (:meth:`reassign`, :meth:`merge`, :meth:`split`, :meth:`set_representative`) can be
    undone and redone. A cluster that becomes empty is removed and the last cluster takes its id; a
    representative that stops being a member of its cluster is replaced by the member nearest the
    cluster's centre. :meth:`save` stores a new reviewed version; earlier versions stay.

    Parameters
    ----------
    seg : Segmentation
        The segmentation under review (copied, never modified).
    base_version : int, optional
        The stored version it came from (recorded in the history).
    """

    def __init__(self, seg: Segmentation, base_version: int | None = None):
        self.base = seg
        self.base_version = base_version
        self.shape = seg.shape
        self._index = seg.index.astype(np.int32).copy()
        self._reps = seg.representatives.astype(np.int32).copy()
        self._undo: list = []
        self._redo: list = []
        self._edits: list = []
        self.note = ""
        self.listeners: list = []

    # ------------------------------------------------------------------ state
    @property
    def index(self) -> np.ndarray:
        """Current cluster index (a copy)."""
        return self._index.copy()

    @property
    def representatives(self) -> np.ndarray:
        return self._reps.copy()

    @property
    def n_clusters(self) -> int:
        return int(len(self._reps))

    @property
    def edits(self) -> list:
        """Descriptions of the edits currently applied (undone ones excluded)."""
        return list(self._edits)

    @property
    def can_undo(self) -> bool:
        return bool(self._undo)

    @property
    def can_redo(self) -> bool:
        return bool(self._redo)

    @property
    def modified(self) -> bool:
        return bool(self._edits)

    def sizes(self) -> np.ndarray:
        return np.bincount(self._index.ravel(), minlength=self.n_clusters)

    def cluster_of(self, view: int, light: int) -> int:
        return int(self._index[view, light])

    def _snapshot(self):
        return (self._index.copy(), self._reps.copy(), list(self._edits))

    def _restore(self, snap):
        self._index, self._reps, self._edits = snap[0].copy(), snap[1].copy(), list(snap[2])

    def _push(self):
        self._undo.append(self._snapshot())
        self._redo.clear()

    def _changed(self):
        for fn in list(self.listeners):
            fn(self)

    def undo(self) -> bool:
        """Undo the last edit; returns False when there is none."""
        if not self._undo:
            return False
        self._redo.append(self._snapshot())
        self._restore(self._undo.pop())
        self._changed()
        return True

    def redo(self) -> bool:
        """Redo the last undone edit; returns False when there is none."""
        if not self._redo:
            return False
        self._undo.append(self._snapshot())
        self._restore(self._redo.pop())
        self._changed()
        return True

    # ------------------------------------------------------------------ helpers
    def _check_cluster(self, c, allow_new=False) -> int:
        c = int(c)
        hi = self.n_clusters + (1 if allow_new else 0)
        if not 0 <= c < hi:
            raise InputError("cluster", f"a cluster id in [0, {hi})", str(c))
        return c

    def _cells(self, cells) -> np.ndarray:
        a = np.asarray(cells)
        if a.dtype == bool:
            if a.shape != self.shape:
                raise InputError("cells", f"a bool mask of shape {self.shape}", f"shape {a.shape}")
            return np.argwhere(a)
        a = np.atleast_2d(a).astype(np.int64)
        if a.size == 0:
            return np.zeros((0, 2), np.int64)
        if a.ndim != 2 or a.shape[1] != 2:
            raise InputError("cells", "(view, light) pairs", f"shape {a.shape}")
        V, L = self.shape
        if a.min() < 0 or np.any(a[:, 0] >= V) or np.any(a[:, 1] >= L):
            raise InputError("cells", f"(view, light) inside {V} × {L}", f"{a.tolist()[:4]}...")
        return a

    def _nearest_member(self, c) -> np.ndarray:
        members = np.flatnonzero(self._index.ravel() == c)
        X = self.base.features
        if X is None:
            j = members[0]
        else:
            mu = X[members].mean(axis=0)
            j = members[int(np.argmin(np.linalg.norm(X[members] - mu, axis=1)))]
        return np.array(divmod(int(j), self.shape[1]), np.int32)

    def _tidy(self, recompute=()):
        """Remove empty clusters and fix representatives.

        An emptied cluster's id is taken by the highest-numbered cluster (swap-remove), so that only
        that one cluster changes its id (and its colour in the pictures), not every cluster above.
        """
        D = len(self._reps)
        sizes = np.bincount(self._index.ravel(), minlength=D)
        recompute = set(int(c) for c in recompute)
        if np.any(sizes == 0):
            remap = np.arange(D, dtype=np.int32)
            alive = list(np.flatnonzero(sizes > 0))
            n = len(alive)
            for c in np.flatnonzero(sizes == 0):
                remap[c] = -1
            # empty slots below n are filled by the alive clusters at or above n
            holes = [c for c in range(n) if sizes[c] == 0]
            movers = [c for c in alive if c >= n]
            for h, m in zip(holes, movers):
                remap[m] = h
            reps = np.empty((n, 2), np.int32)
            for c in range(D):
                if remap[c] >= 0:
                    reps[remap[c]] = self._reps[c]
            self._index = remap[self._index]
            self._reps = reps
            recompute = {int(remap[c]) for c in recompute if c < D and remap[c] >= 0}
        for c in range(len(self._reps)):
            v, l = self._reps[c]
            if c in recompute or v < 0 or self._index[v, l] != c:
                self._reps[c] = self._nearest_member(c)

    # ------------------------------------------------------------------ edits
    def reassign(self, cells, cluster: int) -> int:
        """Move cells to a cluster; ``cluster == n_clusters`` creates a new one. Returns its id
        (which changes only if it was the last cluster and the move emptied another one)."""
        cells = self._cells(cells)
        cluster = self._check_cluster(cluster, allow_new=True)
        if len(cells) == 0:
            return cluster
        self._push()
        new = cluster == self.n_clusters
        if new:
            self._reps = np.concatenate([self._reps, np.array([[-1, -1]], np.int32)])
        self._index[cells[:, 0], cells[:, 1]] = cluster
        self._tidy(recompute=[cluster] if new else [])
        cid = int(self._index[cells[0, 0], cells[0, 1]])
        self._edits.append({"op": "reassign", "cells": cells.tolist(), "cluster": cid, "new": bool(new)})
        self._changed()
        return cid

    def merge(self, a: int, b: int) -> int:
        """Merge cluster ``b`` into ``a``; returns the merged cluster's id (``a``, unless ``a`` was the
        last cluster: then it takes ``b``'s id)."""
        a, b = self._check_cluster(a), self._check_cluster(b)
        if a == b:
            raise InputError("merge", "two different clusters", f"{a} and {b}")
        self._push()
        m = self._index == a
        self._index[self._index == b] = a
        self._tidy(recompute=[a])
        cid = int(self._index[m][0])
        self._edits.append({"op": "merge", "a": a, "b": b, "result": cid})
        self._changed()
        return cid

    def split(self, cluster: int, k: int = 2, seed: int = 0) -> list[int]:
        """Split a cluster into ``k`` by K-means on its members' features (seeded); returns the ids
        of the parts (the first keeps the cluster's id, the others are appended)."""
        c = self._check_cluster(cluster)
        X = self.base.features
        if X is None:
            raise InputError("split", "a segmentation that stores its features", "no features")
        members = np.flatnonzero(self._index.ravel() == c)
        k = int(k)
        if not 2 <= k <= len(members):
            raise InputError("split", f"k in [2, {len(members)}] for cluster {c}", str(k))
        sub, _ = kmeans(X[members], k, seed=seed)
        parts = int(sub.max()) + 1
        if parts < 2:
            raise InputError("split", f"cluster {c} with distinct images to split", "identical features")
        self._push()
        D = self.n_clusters
        ids = [c] + list(range(D, D + parts - 1))
        flat = self._index.ravel()
        flat[members] = np.asarray(ids, np.int32)[sub]
        self._index = flat.reshape(self.shape)
        self._reps = np.concatenate([self._reps, np.full((parts - 1, 2), -1, np.int32)])
        self._tidy(recompute=ids)
        self._edits.append({"op": "split", "cluster": c, "k": k, "seed": seed, "result": ids})
        self._changed()
        return ids

    def set_representative(self, cluster: int, cell) -> None:
        """Choose the representative image (view, light) of a cluster (must be one of its members)."""
        c = self._check_cluster(cluster)
        v, l = (int(x) for x in cell)
        self._cells([(v, l)])
        if self._index[v, l] != c:
            raise InputError("representative", f"an image of cluster {c}",
                             f"(view {v}, light {l}) in cluster {int(self._index[v, l])}")
        self._push()
        self._reps[c] = (v, l)
        self._edits.append({"op": "representative", "cluster": c, "cell": [v, l]})
        self._changed()

    # ------------------------------------------------------------------ results
    def to_segmentation(self) -> Segmentation:
        """The reviewed state as a :class:`Segmentation` (statistics recomputed)."""
        b = self.base
        return Segmentation(index=self._index.copy(), representatives=self._reps.copy(), features=b.features,
                            mean_lab=b.mean_lab, clusters_pca=b.clusters_pca, clusters_split=b.clusters_split,
                            eigenvalues=b.eigenvalues, params=dict(b.params), attrs=dict(b.attrs))

    def save(self, ds, reviewer: str, note: str | None = None):
        """Store the reviewed segmentation as a new version; returns the Derived.

        The attributes record ``reviewed``, ``reviewer``, ``review_time``, ``note``, ``based_on``
        (the version reviewed) and ``history``: the earlier history plus this review's entry with its
        edits. Earlier versions are left untouched.
        """
        from ..store import now_iso, provenance_step
        reviewer = (reviewer or "").strip()
        if not reviewer:
            raise InputError("reviewer", "the reviewer's name", "an empty name")
        if note is not None:
            self.note = note
        seg = self.to_segmentation()
        when = now_iso()
        entry = {"reviewer": reviewer, "time": when, "note": self.note, "based_on": self.base_version,
                 "edits": self._edits_summary()}
        history = list(self.base.attrs.get("history", [])) + [entry]
        seg.attrs.update({"reviewed": True, "reviewer": reviewer, "review_time": when, "note": self.note,
                          "based_on": self.base_version, "history": history})
        prov = []
        if self.base_version is not None:
            try:
                prov = list(ds.load_derived(PRODUCT, self.base_version).provenance)
            except DatasetError:
                prov = []
        prov.append(provenance_step("segment-review", {"reviewer": reviewer, "note": self.note,
                                                       "edits": entry["edits"]},
                                    inputs=[f"{PRODUCT} v{self.base_version}"]))
        d = save_segmentation(ds, seg, prov)
        return d

    def _edits_summary(self) -> list:
        out = []
        for e in self._edits:
            e = dict(e)
            if e.get("op") == "reassign" and len(e["cells"]) > 64:
                e["n_cells"] = len(e["cells"])
                e["cells"] = e["cells"][:64] + [["..."]]
            out.append(e)
        return out


def save_review(path, review: SegmentationReview, reviewer: str, note: str | None = None) -> int:
    """Save ``review`` into the dataset folder ``path`` (opened for appending); returns the new version."""
    from ..store import open_dataset
    with open_dataset(path, "a") as ds:
        return int(review.save(ds, reviewer, note).version)
