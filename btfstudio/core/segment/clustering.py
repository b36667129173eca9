"""Clustering of the image features (thesis Alg. 3) and the two estimates of the BTF dimensionality D
(section 6.2): PCA energy of a raw-pixel window (6.2.1, eq. 6.6) and splitting the cluster of largest inner
variance J_k (eq. 6.3); K-means (scikit-learn), cluster means and representatives.
"""
from __future__ import annotations

import numpy as np

from ..errors import InputError
from .options import SegmentOptions

_D = SegmentOptions()

__all__ = ["pca_dimensionality", "cluster_means", "inner_variance", "kmeans", "split_clustering",
           "choose_representatives"]


def pca_dimensionality(samples, energy: float = _D.energy, *, eigen_power: float = _D.eigen_power,
                       threads: int | None = -1):
    """BTF dimensionality by PCA energy (thesis 6.2.1, eqs. 6.4-6.6).

    Parameters
    ----------
    samples : array (N, P)
        One row per image (raw pixels of a window, eq. 6.4; or features).
    energy : float
        The fraction F of eq. 6.6 (0.9 in the thesis).
    eigen_power : float
        Power of the eigenvalues of M = AᵀA summed in eq. 6.6. 1 sums the eigenvalues (the captured
        variance, the usual PCA energy); 2 is the literal reading "squared eigenvalues".
    threads : int or None
        BLAS/LAPACK threads (-1 = :data:`THREADS`, None = no limit).

    Returns
    -------
    D : int
        Smallest number of leading eigenvalues holding ``energy`` of the total.
    eigenvalues : float64 array
        Eigenvalues of AᵀA (equal to those of AAᵀ, whichever is smaller is decomposed), descending.
    """
    if not 0.0 < energy <= 1.0:
        raise InputError("energy", "a fraction F in (0, 1]", str(energy))
    A = np.asarray(samples, np.float32)
    if A.ndim != 2 or A.shape[0] < 2:
        raise InputError("samples", "an array (N ≥ 2, P)", f"shape {A.shape}")
    A = A - A.astype(np.float64).mean(axis=0, keepdims=True).astype(np.float32)
    with _limit_threads(threads):
        G = A.T @ A if A.shape[1] <= A.shape[0] else A @ A.T
        ev = np.linalg.eigvalsh(G.astype(np.float64))[::-1]
    ev = np.clip(ev, 0.0, None)
    w = ev ** eigen_power
    tot = w.sum()
    if tot <= 0:
        return 1, ev
    frac = np.cumsum(w) / tot
    D = int(np.searchsorted(frac, energy - 1e-12) + 1)
    return min(D, len(ev)), ev


def cluster_means(features, labels, n_clusters: int) -> np.ndarray:
    """Mean feature vector of each cluster (zeros for an empty one)."""
    from scipy.sparse import csr_matrix
    X = np.asarray(features, np.float32)
    lab = np.asarray(labels).ravel()
    cnt = np.bincount(lab, minlength=n_clusters).astype(np.float64)
    onehot = csr_matrix((np.ones(len(lab), np.float64), (lab, np.arange(len(lab)))),
                        shape=(n_clusters, len(lab)))
    s = onehot @ X.astype(np.float64)
    return (np.asarray(s) / np.maximum(cnt, 1)[:, None]).astype(np.float32)


def inner_variance(features, labels, centres) -> np.ndarray:
    """Inner variance J_k = Σ_{j∈S_k} |x_j − μ_k| of every cluster (eq. 6.3; J is their sum)."""
    X = np.asarray(features, np.float32)
    lab = np.asarray(labels).ravel()
    C = np.asarray(centres, np.float32)
    d = np.linalg.norm(X - C[lab], axis=1)
    return np.bincount(lab, weights=d, minlength=len(C))


#: Threads scikit-learn's K-means and the BLAS/LAPACK calls of the PCA estimate may use. The problems
#: are small (V·L × 768 features, a 1200² Gram matrix); on a busy 2-core machine OpenMP/BLAS
#: spin-waiting made two threads 10-15x slower than one (measured: eigh 9.0 s vs 0.58 s), so one is
#: the default. None = the libraries' default.
THREADS: int | None = 1


def _limit_threads(threads):
    from threadpoolctl import threadpool_limits
    return threadpool_limits(limits=THREADS if threads == -1 else threads)


def kmeans(features, k: int, *, seed: int = _D.seed, n_init: int = _D.n_init, max_iter: int = _D.max_iter, tol: float = 1e-6,
           init=None, threads: int | None = -1):
    """K-means (scikit-learn, Lloyd) on feature rows; returns (labels int32, centres float32).

    ``init`` may give starting centres (k, F); then one run is made from them. ``threads`` limits
    the OpenMP/BLAS threads (-1 = :data:`THREADS`, None = no limit).
    """
    with _limit_threads(threads):
        return _kmeans(features, k, seed=seed, n_init=n_init, max_iter=max_iter, tol=tol, init=init)


def _kmeans(features, k, *, seed, n_init, max_iter, tol, init):
    from sklearn.cluster import KMeans
    X = np.asarray(features, np.float32)
    k = int(k)
    if not 1 <= k <= len(X):
        raise InputError("clusters", f"a number of clusters in [1, {len(X)}]", str(k))
    if k == 1:
        return np.zeros(len(X), np.int32), X.mean(axis=0, keepdims=True).astype(np.float32)
    if init is not None:
        km = KMeans(k, init=np.asarray(init, np.float32), n_init=1, max_iter=max_iter, tol=tol,
                    random_state=seed, algorithm="lloyd")
    else:
        km = KMeans(k, n_init=n_init, max_iter=max_iter, tol=tol, random_state=seed, algorithm="lloyd")
    labels = km.fit_predict(X).astype(np.int32)
    labels, centres = _compact(X, labels)
    return labels, centres


def _compact(X, labels):
    """Renumber labels 0..D-1 without gaps and recompute the centres as member means."""
    uniq, inv = np.unique(labels, return_inverse=True)
    inv = inv.astype(np.int32)
    return inv, cluster_means(X, inv, len(uniq))


def split_clustering(features, *, k_min: int = _D.k_min, k_max: int = _D.k_max, max_size: int | None = _D.max_size,
                     variance_fraction: float = _D.variance_fraction, seed: int = _D.seed, n_init: int = _D.n_init,
                     max_iter: int = _D.max_iter, refine: bool = True):
    """BTF dimensionality by splitting the cluster of largest inner variance (thesis 6.2).

    Starts with ``k_min`` K-means clusters; while the thresholds do not hold, the cluster with the
    largest J_k (eq. 6.3) is split in two by K-means on its members and, with ``refine``, all clusters
    are then re-iterated by K-means from the current centres (Alg. 3).

    Stops when every cluster holds at most ``max_size`` images (when given), or when every
    J_k ≤ ``variance_fraction`` · J_1 (J_1 = inner variance of all data as one cluster), or at
    ``k_max`` clusters.

    Returns
    -------
    labels : int32 (N,)
    centres : float32 (D, F)
    history : list of dict
        Per step: number of clusters, largest J_k / J_1, largest cluster size.
    """
    X = np.asarray(features, np.float32)
    N = len(X)
    k_max = max(1, min(int(k_max), N))
    k_min = max(1, min(int(k_min), k_max))
    J1 = float(inner_variance(X, np.zeros(N, np.int32), X.mean(axis=0, keepdims=True))[0])
    labels, centres = kmeans(X, k_min, seed=seed, n_init=n_init, max_iter=max_iter)
    history = []
    step = 0
    while True:
        J = inner_variance(X, labels, centres)
        sizes = np.bincount(labels, minlength=len(centres))
        rel = float(J.max() / J1) if J1 > 0 else 0.0
        history.append({"clusters": int(len(centres)), "max_inner_variance": rel,
                        "max_size": int(sizes.max())})
        size_ok = max_size is not None and sizes.max() <= max_size
        var_ok = rel <= variance_fraction
        if size_ok or var_ok or len(centres) >= k_max:
            break
        order = np.argsort(-J)
        done = False
        for c in order:  # a cluster of identical images cannot be split; try the next
            members = np.flatnonzero(labels == c)
            if len(members) < 2 or J[c] <= 0:
                continue
            sub, subc = kmeans(X[members], 2, seed=seed + step, n_init=n_init, max_iter=max_iter)
            if len(subc) < 2:
                continue
            new_centres = np.concatenate([np.delete(centres, c, axis=0), subc], axis=0)
            if refine:
                labels, centres = kmeans(X, len(new_centres), seed=seed, init=new_centres, max_iter=max_iter)
            else:
                lab = labels.copy()
                lab[members] = np.where(sub == 0, len(centres) - 1, len(centres))
                lab[lab > c] -= 1
                labels, centres = _compact(X, lab)
            done = True
            break
        step += 1
        if not done:
            break
    return labels, centres, history


def choose_representatives(features, labels, centres) -> np.ndarray:
    """For each cluster, the flat index of its member nearest the centre (Alg. 3, step 3)."""
    X = np.asarray(features, np.float32)
    lab = np.asarray(labels).ravel()
    C = np.asarray(centres, np.float32)
    d = np.linalg.norm(X - C[lab], axis=1)
    reps = np.full(len(C), -1, np.int64)
    best = np.full(len(C), np.inf)
    order = np.lexsort((d, lab))
    first = np.ones(len(order), bool)
    first[1:] = lab[order][1:] != lab[order][:-1]
    for j in order[first]:
        reps[lab[j]] = j
        best[lab[j]] = d[j]
    return reps
