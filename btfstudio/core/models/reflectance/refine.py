"""Joint refinement of PLM and PLM-C: lobe parameters re-estimated through the mappings.

The thesis fits PLM in two separate steps: the LM lobes first (least squares on the data), then the
per-image mappings (Alg. 4) on top of those lobes. The model (eq. 8.13) is ``M_i(LM(ω_i))``, so once
the mappings are known, the lobes that serve it best are not the plain LM fit: they are the lobes
whose *mapped* values match the data. This module alternates the two estimates, a block coordinate
descent on the model's own error:

1. invert each image's mapping (on its monotone envelope, a table of 2049 levels) and carry the
   original values back through it: the values the lobe should have produced;
2. refit every lobe to those targets (the same batched LM fitter, started from the current lobe),
   and keep, per pixel and channel (per cluster for PLM-C), whichever lobe gives the lower 8-bit
   error under the current mappings;
3. PLM-C only: reassign every pixel to the cluster whose modelled ABRDF is nearest to its data
   (a Lloyd step on the model, not on the features);
4. refit the mappings (the same estimator as the first pass: Alg. 4 or regression) to the new lobes;
   with ``mapping="best"`` the rounds use Alg. 4, whose monotone full-range mappings invert well, and
   only the best round's lobes get the per-image choice between Alg. 4 and regression.

The model, its storage and its synthesis are unchanged (the same arrays); only the estimate is
better. Every iteration is measured (eq. 8.14 on the data), the best one is kept, and the loop
stops when an iteration no longer lowers the error, so refinement never makes a fit worse than
the thesis's two-step estimate (``refine=0``).
"""
from __future__ import annotations

import numpy as np

from .choices import DOMAINS
from .evaluate import codes8
from .lafortune import fit_lafortune, lafortune_eval, light_vectors
from .plm import apply_mapping, decode, encode, fit_mappings_field, mapped_codes8

__all__ = ["invert_mappings", "refine_plm", "refine_plmc", "encoded_weights", "DOMAINS"]


_GRID = np.linspace(0.0, 1.0, 2049)
_LEVELS = 4096


def invert_mappings(coef, s) -> np.ndarray:
    """Encoded LM values whose mapping gives the encoded values ``s``, image by image and channel.

    Parameters
    ----------
    coef : (L, C, K) mapping coefficients.
    s : (L, ..., C) encoded values in [0, 1].

    A mapping need not be monotone, so it is inverted on its running maximum over [0, 1]; values
    outside its range go to the ends (the darkest or brightest LM value that reaches them).
    """
    coef = np.asarray(coef, np.float64)
    s = np.asarray(s)
    out = np.empty(s.shape, np.float32)
    L, C = coef.shape[:2]
    q = _LEVELS - 1
    k = np.clip(np.round(s * q), 0, q).astype(np.int32)  # targets on a 4096-level grid (finer than 8 bits)
    for i in range(L):
        for c in range(C):
            m = np.maximum.accumulate(apply_mapping(coef[i, c], _GRID).astype(np.float64))
            xp, first = np.unique(m, return_index=True)
            if len(xp) < 2:  # a constant mapping carries no information back: keep the value
                out[i, ..., c] = s[i, ..., c]
                continue
            lut = np.interp(np.arange(_LEVELS) / q, xp, _GRID[first]).astype(np.float32)
            out[i, ..., c] = lut[k[i, ..., c]]
    return out


def encoded_weights(target, white: float = 1.0, *, domain: str = "encoded", model=None) -> np.ndarray:
    """Least-squares weights that make a linear-domain lobe fit minimise the error of the 8-bit codes.

    The error is measured on sRGB codes (eq. 8.14), whose slope is 12.92 at black and 0.44 at white: a
    linear least-squares fit spends its accuracy on the bright samples, where the codes forgive most.
    ``encoded``: w = e'(y)², the Gauss–Newton linearisation of Σ (e(f) − e(y))² with e the encoding.
    ``encoded-l1``: additionally divided by max(|e(f) − e(y)|, half a code) at the current ``model``
    values f (one iteratively reweighted step towards the L1 error the MAE is). ``linear``: None.
    (``both``, a choice of :func:`refine_plm`, is not a weighting: it tries ``linear`` and ``encoded-l1``.)
    """
    if domain == "linear":
        return None
    from ...errors import InputError
    if domain not in DOMAINS[:3]:
        raise InputError("refinement domain", f"one of {', '.join(DOMAINS)}", repr(domain))
    y = np.clip(np.nan_to_num(np.asarray(target, np.float64), nan=0.0) / float(white), 0.0, 1.0)
    d = np.where(y <= 0.0031308, 12.92, (1.055 / 2.4) * np.maximum(y, 0.0031308) ** (1.0 / 2.4 - 1.0))
    w = d * d
    if domain == "encoded-l1" and model is not None:
        r = np.abs(encode(np.asarray(model, np.float32), white) - encode(np.asarray(target, np.float32), white))
        w = w / np.maximum(r, 0.5 / 255.0)
    return w / w.mean()


def _candidates(domain):
    """The lobe refits one round tries: ``both`` tries the plain and the encoded-L1 refit, per pixel."""
    if domain not in DOMAINS:
        from ...errors import InputError
        raise InputError("refinement domain", f"one of {', '.join(DOMAINS)}", repr(domain))
    return ("linear", "encoded-l1") if domain == "both" else (domain,)


def _lm_kwargs(lm_options):
    keys = ("max_iter", "tol", "n_min", "n_max")
    return {k: lm_options[k] for k in keys if k in lm_options}


def refine_plm(field, lights_deg, params, coef, *, iterations: int = 3, degree: int = 5, white: float = 1.0,
               mapping: str = "histogram", keep_identity: bool = True, domain: str = "linear", **lm_options):
    """Refine a PLM fit of one reflectance field (L, H, W, C).

    Parameters
    ----------
    params : (H, W, C, 5) lobes; coef : (L, C, degree + 1) mappings (the first-pass PLM).
    iterations : at most this many rounds (0: return the input).
    mapping, keep_identity, degree : the mapping estimator (see :func:`~.plm.fit_mappings_field`). With
        ``best`` the rounds refit Alg. 4 mappings, and the last entry of the history is the per-image
        choice between Alg. 4 and regression for the best round's lobes (kept where it is lower).
    domain : how the lobe refits weigh their targets: ``linear`` (plain least squares, as the LM
        stage), ``encoded`` or ``encoded-l1`` (:func:`encoded_weights`: the error of the 8-bit codes), or
        ``both``: every round tries the ``linear`` and the ``encoded-l1`` refit and keeps, per pixel and
        channel (per cluster), whichever is best (twice the cost of a round).
    **lm_options : ``max_iter``, ``tol``, ``n_min``, ``n_max`` of the lobe refits.

    Returns
    -------
    params (H, W, C, 5) float32, coef (L, C, K) float32, history: the MAE after each round (first entry:
    the input's).
    """
    F = np.nan_to_num(np.asarray(field, np.float32), nan=0.0)
    missing = np.isnan(np.asarray(field, np.float32))
    L, H, W, C = F.shape
    U = light_vectors(np.asarray(lights_deg, float))
    ob = codes8(F, white).astype(np.int16)
    s_orig = encode(F, white)
    params = np.asarray(params, np.float32)
    coef = np.asarray(coef, np.float32)
    best = (params, coef)
    lm = lafortune_eval(params, U)
    d_cur = np.abs(mapped_codes8(lm, coef, white=white).astype(np.int16) - ob)
    err = float(d_cur.mean() / 255.0)
    history = [err]
    kw = _lm_kwargs(lm_options)
    final = mapping == "best" and int(iterations) > 0
    if final:  # the rounds refit Alg. 4 mappings (they invert well); the per-image choice comes last
        mapping = "histogram"
    for _ in range(max(0, int(iterations))):
        tgt = decode(invert_mappings(coef, s_orig), white)
        tgt = np.where(missing, np.nan, tgt)
        Y = np.ascontiguousarray(np.moveaxis(tgt, 0, -1).reshape(H * W * C, L), dtype=np.float64)
        del tgt
        start = params.reshape(-1, 5).astype(np.float64)
        for dom in _candidates(domain):
            wts = encoded_weights(Y, white, domain=dom,
                                  model=np.moveaxis(lm, 0, -1).reshape(H * W * C, L) if dom == "encoded-l1" else None)
            new, _, _ = fit_lafortune(Y, U, start=start, weights=wts, **kw)
            del wts
            new = new.reshape(H, W, C, 5).astype(np.float32)
            lm_new = lafortune_eval(new, U)
            d_new = np.abs(mapped_codes8(lm_new, coef, white=white).astype(np.int16) - ob)
            better = d_new.sum(axis=0) < d_cur.sum(axis=0)  # (H, W, C), under the current mappings
            params = np.where(better[..., None], new, params)
            lm = np.where(better[None], lm_new, lm)
            d_cur = np.where(better[None], d_new, d_cur)
            del lm_new, d_new, new
        del Y
        coef = fit_mappings_field(lm, F, degree=degree, white=white, mapping=mapping,
                                  keep_identity=keep_identity).astype(np.float32)
        d_cur = np.abs(mapped_codes8(lm, coef, white=white).astype(np.int16) - ob)
        e = float(d_cur.mean() / 255.0)
        history.append(e)
        if e >= err:
            break
        err, best = e, (params, coef)
    if final:
        params = best[0]
        lm = lafortune_eval(params, U)
        cb = fit_mappings_field(lm, F, degree=degree, white=white, mapping="best",
                                keep_identity=keep_identity).astype(np.float32)
        e = float(np.abs(mapped_codes8(lm, cb, white=white).astype(np.int16) - ob).mean() / 255.0)
        history.append(e)
        if e < err:
            best = (params, cb)
    return best[0], best[1], history


def _cluster_predictions(table, coef, U, white):
    """8-bit codes (L, M, C) of every cluster's modelled ABRDF."""
    lm = lafortune_eval(table[:, None], U)  # (L, M, 1, C)
    return mapped_codes8(lm, coef, white=white)[:, :, 0, :]


def refine_plmc(field, lights_deg, index, table, coef, *, iterations: int = 3, reassign: bool = True,
                degree: int = 5, white: float = 1.0, mapping: str = "histogram", keep_identity: bool = True,
                table_dtype: str = "float16", domain: str = "linear", **lm_options):
    """Refine a PLM-C fit of one reflectance field (L, H, W, C).

    Parameters
    ----------
    index : (H, W) (one index per pixel) or (H, W, C) (per channel); table : (M, C, 5); coef : (L, C, K).
    iterations, mapping, keep_identity, degree, domain : as :func:`refine_plm`.
    reassign : move pixels to the cluster whose modelled ABRDF is nearest (L2 on 8-bit codes).
    table_dtype : the stored dtype of table and mappings; every round is measured as stored.

    Returns
    -------
    index (same shape and dtype), table (M, C, 5), coef (L, C, K) in ``table_dtype``, history.
    """
    F = np.nan_to_num(np.asarray(field, np.float32), nan=0.0)
    L, H, W, C = F.shape
    U = light_vectors(np.asarray(lights_deg, float))
    idx_in = np.asarray(index)
    shared = idx_in.ndim == 2
    lab = np.repeat(idx_in.reshape(H * W, 1), C, axis=1) if shared else idx_in.reshape(H * W, C)
    lab = lab.astype(np.int64)
    tab = np.asarray(table).astype(table_dtype).astype(np.float32)
    cf = np.asarray(coef).astype(table_dtype).astype(np.float32)
    M = tab.shape[0]
    ob = codes8(F, white).astype(np.float32).reshape(L, H * W, C)
    s_orig = encode(F, white)
    kw = _lm_kwargs(lm_options)
    chans = np.arange(C)

    def error(lab, tab, cf):
        pk = _cluster_predictions(tab, cf, U, white)
        return float(np.mean(np.abs(pk[:, lab, chans] - ob)) / 255.0)

    def per_cluster_error(lab, tab, cf):
        pk = _cluster_predictions(tab, cf, U, white)
        d = np.abs(pk[:, lab, chans] - ob).sum(axis=0)  # (P, C)
        return np.stack([np.bincount(lab[:, c], weights=d[:, c], minlength=M) for c in range(C)], axis=1)

    err = error(lab, tab, cf)
    history = [err]
    best = (lab, tab, cf)
    final = mapping == "best" and int(iterations) > 0
    if final:  # as refine_plm: Alg. 4 in the rounds, the per-image choice at the end
        mapping = "histogram"
    for _ in range(max(0, int(iterations))):
        tgt = decode(invert_mappings(cf, s_orig), white).reshape(L, H * W, C)
        cnt = np.stack([np.bincount(lab[:, c], minlength=M) for c in range(C)], axis=1).astype(np.float64)
        means = np.empty((M, C, L))
        for c in range(C):
            for i in range(L):
                means[:, c, i] = np.bincount(lab[:, c], weights=tgt[i, :, c], minlength=M)
        means /= np.maximum(cnt, 1.0)[..., None]
        Ym = means.reshape(M * C, L)
        start = tab.reshape(-1, 5).astype(np.float64)
        for dom in _candidates(domain):
            wts = encoded_weights(Ym, white, domain=dom,
                                  model=np.moveaxis(lafortune_eval(tab, U), 0, -1).reshape(M * C, L)
                                  if dom == "encoded-l1" else None)
            new, _, _ = fit_lafortune(Ym, U, start=start, weights=wts, **kw)
            new = new.reshape(M, C, 5).astype(table_dtype).astype(np.float32)
            better = (per_cluster_error(lab, new, cf) < per_cluster_error(lab, tab, cf)) & (cnt > 0)
            tab = np.where(better[..., None], new, tab)
        if reassign:
            pk = _cluster_predictions(tab, cf, U, white)  # (L, M, C)
            if shared:
                X = np.moveaxis(ob, 0, -1).reshape(H * W, C * L)
                Pk = np.moveaxis(pk, 0, -1).reshape(M, C * L)
                d = (Pk ** 2).sum(axis=1)[None, :] - 2.0 * (X @ Pk.T)
                lab = np.repeat(np.argmin(d, axis=1)[:, None], C, axis=1)
            else:
                for c in range(C):
                    X = ob[:, :, c].T  # (P, L)
                    Pk = pk[:, :, c].T  # (M, L)
                    lab[:, c] = np.argmin((Pk ** 2).sum(axis=1)[None, :] - 2.0 * (X @ Pk.T), axis=1)
        params = tab[lab, chans]  # (P, C, 5)
        lm = lafortune_eval(params.reshape(H, W, C, 5), U)
        cf = fit_mappings_field(lm, F, degree=degree, white=white, mapping=mapping,
                                keep_identity=keep_identity).astype(table_dtype).astype(np.float32)
        e = error(lab, tab, cf)
        history.append(e)
        if e >= err:
            break
        err, best = e, (lab.copy(), tab, cf)
    if final:
        lab, tab, cf = best
        lm = lafortune_eval(tab[lab, chans].reshape(H, W, C, 5), U)
        cb = fit_mappings_field(lm, F, degree=degree, white=white, mapping="best",
                                keep_identity=keep_identity).astype(table_dtype).astype(np.float32)
        e = error(lab, tab, cb)
        history.append(e)
        if e < err:
            best = (lab, tab, cb)
    lab, tab, cf = best
    idx_out = (lab[:, 0].reshape(H, W) if shared else lab.reshape(H, W, C)).astype(idx_in.dtype)
    return idx_out, tab.astype(table_dtype), cf.astype(table_dtype), history
