"""Active pair selection in the spirit of ASAP (Mikhailiuk et al. 2020, "Active sampling for pairwise
comparisons via approximate message passing and information gain maximization").

The posterior of each group's scale is approximated by the Laplace approximation of the Thurstone
Case V fit to every answer so far (:func:`.scaling.thurstone_fit` with ``return_cov``). One comparison
of i and j carries Fisher information I = φ(z)² / (σ² Φ(z)(1 − Φ(z))) on Δ = s_i − s_j (z = Δ/σ), so its
expected information gain is ½ log(1 + I·Var(Δ)). A batch is chosen greedily: the pair of highest gain,
then the covariance updated as if it had been answered (rank one, Sherman–Morrison) and the next pair
chosen, so a batch spreads over the pairs instead of repeating one. Ties are broken by a seeded jitter.
"""
from __future__ import annotations

import numpy as np
from scipy import special

from .scaling import SIGMA_JOD, thurstone_fit

__all__ = ["group_counts", "select_pairs", "expected_gain"]


def group_counts(design, responses) -> dict:
    """{group id: (condition ids, count matrix)} of the test answers in ``responses`` (2AFC)."""
    out = {}
    for g in design.groups.values():
        out[g.id] = (list(g.conditions), np.zeros((len(g.conditions), len(g.conditions))))
    for r in responses:
        if r["block"] != "main" or r["kind"] != "test" or r["right"] is None:
            continue
        ids, C = out[r["group"]]
        a, b = r["chosen"], (r["right"] if r["chosen"] == r["left"] else r["left"])
        C[ids.index(a), ids.index(b)] += 1
    return out


def expected_gain(scale, cov, i, j) -> float:
    d = scale[i] - scale[j]
    z = d / SIGMA_JOD
    p = float(special.ndtr(z))
    p = min(max(p, 1e-12), 1 - 1e-12)
    info = float(np.exp(-z * z) / (2 * np.pi)) / (SIGMA_JOD ** 2 * p * (1 - p))
    v = cov[i, i] + cov[j, j] - 2 * cov[i, j]
    return 0.5 * np.log1p(info * max(v, 0.0)), info


def select_pairs(design, responses, n: int, seed: int) -> list[tuple]:
    """``n`` items (group, a, b) chosen by expected information gain from the answers so far."""
    rng = np.random.default_rng(seed)
    counts = group_counts(design, responses)
    post = {}
    for gid, (ids, C) in counts.items():
        s, cov = thurstone_fit(C, 0, prior_sd=3.0, return_cov=True)   # a prior: the first pairs are informative
        post[gid] = (ids, s, cov.copy())
    items = design.items()
    jitter = rng.random(len(items)) * 1e-9
    chosen = []
    for _ in range(n):
        gains = []
        for k, (gid, a, b) in enumerate(items):
            ids, s, cov = post[gid]
            g, _ = expected_gain(s, cov, ids.index(a), ids.index(b))
            gains.append(g + jitter[k])
        k = int(np.argmax(gains))
        gid, a, b = items[k]
        chosen.append(items[k])
        ids, s, cov = post[gid]
        i, j = ids.index(a), ids.index(b)
        _, info = expected_gain(s, cov, i, j)
        u = np.zeros(len(ids))
        u[i], u[j] = 1.0, -1.0
        cu = cov @ u
        post[gid] = (ids, s, cov - np.outer(cu, cu) * info / (1.0 + info * float(u @ cu)))
    return chosen
