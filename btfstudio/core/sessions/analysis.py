"""Analysis of a session: screening, scaling, intervals, the indistinguishability test, our numbers.

:func:`analyse` returns one JSON-able dict:

* ``observers``: per observer the answers, catch-trial failures (a wrong-catch trial missed, a rating
  of 3 or more for the grossly wrong stimulus), side bias on identical pairs, **agreement with the
  rest** (the share of answers that pick the condition the others' scale ranks higher, from a
  leave-one-out Thurstone fit; the exact one-sided p-value that it is no better than chance; the
  z-score of their log-likelihood against an observer like the others; the mean
  log-likelihood of the answers under the others' scale, box-plot outliers marked as pwcmp does), the
  median response time, and whether the observer is **flagged** and why: more than ``catch_fail_max``
  of the catch trials failed, or (:func:`likelihood_flags`) the others' scale explains the answers
  worse than coin flips *and* their log-likelihood is significantly below that of an observer who
  answers like the others (an honest but noisy observer still beats coin flips; where nothing
  differs, the expected log-likelihood is that of chance, so nobody is flagged for answering at chance).
* ``groups``: per material × scene, per condition: JOD (Thurstone Case V, maximum likelihood, the
  reference at 0) with the percentile 95 % interval of a bootstrap over observers, the Bradley–Terry
  score of ``choix`` in JOD-equivalents as a cross-check, the share of comparisons won with its exact
  Clopper–Pearson interval; per pair the preference proportion with its interval. Without a reference:
  per model the share of trials where the original was picked as real, its interval and the verdict of
  the 75 % test ("indistinguishable" when the upper bound of the correct-pick rate is below 0.75,
  "distinguishable" when the lower bound is above, else "undecided", with the exact one-sided
  p-values). Rating: the mean opinion score with a bootstrap interval over observers.
* ``metrics``: per condition the texture similarity (:mod:`btfstudio.core.models.texsim`) and the MAE
  (thesis eq. 8.14 on the displayed 8-bit sRGB codes) of its stimulus against the group's reference,
  and the Spearman rank correlations across conditions of the people's score with them.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy import special, stats

from ..errors import InputError
from ..progress import Progress, report
from .scaling import (SIGMA_JOD, binomial_p_greater, binomial_p_less, bootstrap_observers, bradley_terry,
                      clopper_pearson, corrected_percentiles, thurstone_fit)

__all__ = ["AnalysisOptions", "analyse", "observer_counts", "screen_observers", "spearman"]


@dataclass
class AnalysisOptions:
    """Defaults of ``btfstudio session analyse`` and the Sessions panel.

    bootstrap : replicates of the bootstrap over observers; seed : its seed; level : interval level.
    exclude_flagged : leave flagged observers out of the scaling.
    threshold : the correct-pick rate of the 2AFC-without-reference test (75 %).
    catch_fail_max : the largest share of failed catch trials an observer may have.
    alpha : significance level of the screening and of the indistinguishability test.
    metrics : compute texture similarity and MAE beside the scores.
    """

    bootstrap: int = 500
    seed: int = 0
    level: float = 0.95
    exclude_flagged: bool = True
    threshold: float = 0.75
    catch_fail_max: float = 0.25
    alpha: float = 0.05
    metrics: bool = True


def spearman(a, b) -> float | None:
    a, b = np.asarray(a, float), np.asarray(b, float)
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 3 or np.ptp(a[ok]) == 0 or np.ptp(b[ok]) == 0:
        return None
    return float(stats.spearmanr(a[ok], b[ok]).statistic)


def _other(r):
    return r["right"] if r["chosen"] == r["left"] else r["left"]


def observer_counts(design, responses, observers: list[str]) -> dict:
    """{group: (condition ids, counts (O, n, n))} of the main-block test answers of 2AFC trials."""
    out = {}
    index = {o: k for k, o in enumerate(observers)}
    for g in design.groups.values():
        out[g.id] = (list(g.conditions), np.zeros((len(observers), len(g.conditions), len(g.conditions))))
    for r in responses:
        if r["block"] != "main" or r["kind"] != "test" or r["right"] is None or r["observer"] not in index:
            continue
        ids, X = out[r["group"]]
        X[index[r["observer"]], ids.index(r["chosen"]), ids.index(_other(r))] += 1
    return out


def _ratings(design, responses, observers):
    """{group: (condition ids, sums (O, n), counts (O, n))} of main-block ratings."""
    out = {}
    index = {o: k for k, o in enumerate(observers)}
    for g in design.groups.values():
        n = len(g.conditions)
        out[g.id] = (list(g.conditions), np.zeros((len(observers), n)), np.zeros((len(observers), n)))
    for r in responses:
        if r["block"] != "main" or r["kind"] != "test" or r["right"] is not None or r["observer"] not in index:
            continue
        ids, S, N = out[r["group"]]
        k = ids.index(r["left"])
        S[index[r["observer"]], k] += float(r["answer"])
        N[index[r["observer"]], k] += 1
    return out


def agreement(X) -> dict:
    """Agreement of each observer with the others, batched over leading axes.

    ``X`` (..., O, n, n) holds each observer's counts. For each observer the scale of the others (a
    leave-one-out Thurstone fit) predicts each answer: ``agree`` counts the answers that pick the
    higher-scaled condition among the ``informative`` ones (the others' scale differs), ``expected`` and
    ``var`` are the mean and variance of that count if the observer answered like the others (a sum of
    Bernoulli(max(P, 1 − P))), ``loglik`` the log-likelihood of all ``answers`` under the others' scale.
    """
    X = np.asarray(X, float)
    T = X.sum(axis=-3, keepdims=True)
    loo = thurstone_fit(T - X, 0)                                   # (..., O, n)
    D = (loo[..., :, None] - loo[..., None, :]) / SIGMA_JOD        # (..., O, n, n)
    P = special.ndtr(D)
    inf = np.abs(D) > 1e-9
    Q = np.maximum(P, 1 - P)
    win = X * (D > 1e-9)
    ax = (-2, -1)
    M = 0.5 * (X + np.swapaxes(X, -1, -2))                          # answers per ordered pair, halved
    lp, lq = special.log_ndtr(D), special.log_ndtr(-D)
    return {"agree": win.sum(axis=ax), "informative": (X * inf).sum(axis=ax), "expected": (X * Q * inf).sum(axis=ax),
            "var": (X * Q * (1 - Q) * inf).sum(axis=ax), "loglik": (X * lp).sum(axis=ax),
            "loglik_expected": (M * (P * lp + (1 - P) * lq)).sum(axis=ax),
            "loglik_var": (M * P * (1 - P) * (lp - lq) ** 2).sum(axis=ax), "answers": X.sum(axis=ax)}


def likelihood_flags(a: dict, alpha: float):
    """From :func:`agreement`'s result: (z, log-likelihood ratio to chance, flagged). Flagged = the others'
    scale explains the answers worse than coin flips (ratio < 0) and the log-likelihood is below what an
    observer answering like the others gets (z < Φ⁻¹(alpha))."""
    z = (a["loglik"] - a["loglik_expected"]) / np.sqrt(np.maximum(a["loglik_var"], 1e-12))
    lr = a["loglik"] - a["answers"] * np.log(0.5)
    return z, lr, (lr < 0) & (z < special.ndtri(alpha)) & (a["answers"] > 0)


def screen_observers(design, responses, observers: list[str], opts: AnalysisOptions) -> list[dict]:
    """Per-observer screening (see the module doc)."""
    rows = {o: {"id": o, "answers": 0, "catch_trials": 0, "catch_failures": 0, "identical_trials": 0,
                "identical_left": 0, "rts": []} for o in observers}
    for r in responses:
        if r["observer"] not in rows:
            continue
        row = rows[r["observer"]]
        if r["block"] != "main":
            continue
        row["answers"] += 1
        row["rts"].append(float(r["rt_ms"]))
        if r["kind"] == "catch-wrong":
            row["catch_trials"] += 1
            fail = (int(r["answer"]) >= 3) if r["right"] is None else (r["answer"] != r["correct"])
            row["catch_failures"] += int(fail)
        elif r["kind"] == "catch-identical":
            row["identical_trials"] += 1
            row["identical_left"] += int(r["answer"] == "left")
    O = len(observers)
    agree = np.zeros(O)
    informative = np.zeros(O)
    expected = np.zeros(O)
    ll = np.zeros(O)
    tot = {k: np.zeros(O) for k in ("agree", "informative", "expected", "var", "loglik", "loglik_expected",
                                     "loglik_var", "answers")}
    z = lr = lflag = np.zeros(O)
    n_ans = np.zeros(O)
    corr = np.full(O, np.nan)
    corr_p = np.full(O, np.nan)
    if design.protocol == "rating":
        sc = _ratings(design, responses, observers)
        for o in range(O):
            xs, ys = [], []
            for gid, (ids, S, N) in sc.items():
                tot_s, tot_n = S.sum(0) - S[o], N.sum(0) - N[o]
                mine = N[o] > 0
                ok = mine & (tot_n > 0)
                xs += list(S[o][ok] / N[o][ok])
                ys += list(tot_s[ok] / tot_n[ok])
            xs, ys = np.asarray(xs), np.asarray(ys)
            n_ans[o] = len(xs)
            if len(xs) >= 3 and np.ptp(xs) > 0 and np.ptp(ys) > 0:
                r_ = float(np.corrcoef(xs, ys)[0, 1])
                t = r_ * np.sqrt(max(len(xs) - 2, 1) / max(1 - r_ * r_, 1e-12))
                corr[o], corr_p[o] = r_, float(stats.t.sf(t, len(xs) - 2))
                expected[o] = float(np.std(ys))
            elif len(xs) >= 3 and np.ptp(ys) > 0:
                corr[o], corr_p[o] = 0.0, 1.0
                expected[o] = float(np.std(ys))
    else:
        for gid, (ids, X) in observer_counts(design, responses, observers).items():
            if X.sum() == 0:
                continue
            a = agreement(X)
            for key in tot:
                tot[key] += a[key]
        agree, informative, expected, ll, n_ans = (tot[k] for k in ("agree", "informative", "expected", "loglik",
                                                                    "answers"))
        z, lr, lflag = likelihood_flags(tot, opts.alpha)
    out = []
    mean_ll = np.where(n_ans > 0, ll / np.maximum(n_ans, 1), np.nan)
    q1, q3 = (np.nanpercentile(mean_ll, [25, 75]) if np.isfinite(mean_ll).sum() >= 4 else (np.nan, np.nan))
    for k, o in enumerate(observers):
        row = rows[o]
        reasons = []
        nc, nf = row["catch_trials"], row["catch_failures"]
        if nc and nf / nc > opts.catch_fail_max:
            reasons.append(f"failed {nf} of {nc} catch trials")
        d = {"id": o, "answers": row["answers"], "catch_trials": nc, "catch_failures": nf,
             "identical_trials": row["identical_trials"],
             "side_bias_left": (row["identical_left"] / row["identical_trials"]) if row["identical_trials"] else None,
             "median_rt_ms": float(np.median(row["rts"])) if row["rts"] else None}
        if design.protocol == "rating":
            d.update(correlation=None if np.isnan(corr[k]) else float(corr[k]),
                     p_chance=None if np.isnan(corr_p[k]) else float(corr_p[k]), testable=bool(expected[k] >= 0.3))
            if d["p_chance"] is not None and d["p_chance"] > opts.alpha and d["testable"]:
                reasons.append(f"ratings do not follow the others' (r = {corr[k]:.2f}, p = {corr_p[k]:.2f})")
        else:
            ni = int(informative[k])
            ag = float(agree[k] / ni) if ni else None
            e = float(expected[k] / ni) if ni else None
            p = binomial_p_greater(int(agree[k]), ni, 0.5) if ni else None
            d.update(agreement=ag, expected_agreement=e, p_chance=p,
                     mean_loglik=None if np.isnan(mean_ll[k]) else float(mean_ll[k]),
                     loglik_z=float(z[k]) if n_ans[k] else None, loglik_ratio_chance=float(lr[k]) if n_ans[k] else None,
                     ll_outlier=bool(np.isfinite(q1) and mean_ll[k] < q1 - 1.5 * (q3 - q1)))
            if lflag[k]:
                reasons.append(f"the others' scale explains the answers worse than chance (log-likelihood ratio "
                               f"{lr[k]:.1f}) and below an observer like them (z = {z[k]:.2f}); agreement {ag:.2f} "
                               f"against {e:.2f} expected")
        d["flagged"] = bool(reasons)
        d["reasons"] = reasons
        out.append(d)
    return out


def _metrics(store, conds, group_ids) -> dict:
    """{condition: {'texsim', 'mae'}} of each stimulus against its group's reference stimulus."""
    from ..models.texsim import texture_similarity
    out = {}
    cache = {}

    def px(cid):
        h = conds[cid]["stimulus"]
        if h is None:
            return None
        if h not in cache:
            cache[h] = store.stimulus_pixels(h)
        return cache[h]

    for gid, ids in group_ids.items():
        ref = px(ids[0])
        if ref is None:
            continue
        lv = int(np.clip(np.log2(min(ref.shape[:2])) - 3, 1, 4))
        for cid in ids:
            a = px(cid)
            if a is None or a.shape != ref.shape:
                out[cid] = {"texsim": None, "mae": None}
                continue
            out[cid] = {"texsim": float(texture_similarity(ref.astype(np.float64) / 255.0, a.astype(np.float64) / 255.0,
                                                           n_levels=lv)),
                        "mae": float(np.mean(np.abs(ref.astype(np.int16) - a.astype(np.int16))) / 255.0)}
    return out


def _bootstrap_means(S, N, n_boot, seed, level):
    """MOS per condition and its percentile interval over observers (resampled with replacement)."""
    O = S.shape[0]
    rng = np.random.default_rng(seed)
    pick = rng.integers(0, O, size=(n_boot, O))
    M = np.zeros((n_boot, O))
    np.add.at(M, (np.arange(n_boot)[:, None], pick), 1.0)
    bs, bn = M @ S, M @ N
    with np.errstate(invalid="ignore", divide="ignore"):
        samples = bs / bn
        mos = S.sum(0) / N.sum(0)
    samples = np.where(np.isfinite(samples), samples, mos[None])
    lo, hi = corrected_percentiles(samples, mos, O, level)
    return mos, lo, hi


def analyse(store, options: AnalysisOptions | None = None, progress: Progress | None = None) -> dict:
    """Analyse a session (a :class:`~.store.SessionStore`); see the module doc for the result."""
    opts = options or AnalysisOptions()
    design = store.design
    responses = store.responses()
    observers = [o["id"] for o in store.observers()
                 if any(r["observer"] == o["id"] and r["block"] == "main" for r in responses)]
    kinds = {o["id"]: o["kind"] for o in store.observers()}
    report(progress, 0, 4, "screening observers")
    screening = screen_observers(design, responses, observers, opts)
    for s in screening:
        s["kind"] = kinds.get(s["id"])
    flagged = [s["id"] for s in screening if s["flagged"]]
    included = [o for o in observers if not (opts.exclude_flagged and o in flagged)]
    note = None
    if not included and observers:
        included, note = list(observers), "every observer was flagged: all are kept"
    conds = {c["id"]: c for c in store.conditions()}
    group_ids = {g.id: list(g.conditions) for g in design.groups.values()}
    metrics = {}
    if opts.metrics:
        report(progress, 1, 4, "texture similarity and MAE")
        metrics = _metrics(store, conds, group_ids)
    report(progress, 2, 4, "scaling")
    groups = []
    if design.protocol == "rating":
        for gid, (ids, S, N) in _ratings(design, responses, included).items():
            mos, lo, hi = (_bootstrap_means(S, N, opts.bootstrap, opts.seed, opts.level) if len(included)
                           else (np.full(len(ids), np.nan),) * 3)
            rows = []
            for k, cid in enumerate(ids):
                rows.append({"id": cid, "source": conds[cid]["source"], "role": conds[cid]["role"],
                             "ratings": int(N[:, k].sum()), "mos": _f(mos[k]), "lower": _f(lo[k]), "upper": _f(hi[k]),
                             "score": _f(mos[k]), **metrics.get(cid, {})})
            groups.append({"id": gid, "conditions": rows, "pairs": []})
    else:
        for gid, (ids, X) in observer_counts(design, responses, included).items():
            n = len(ids)
            T = X.sum(0)
            if len(included) and T.sum() > 0:
                b = bootstrap_observers(X, 0, n_boot=opts.bootstrap, seed=opts.seed, level=opts.level)
                jod, lo, hi = b["scale"], b["lower"], b["upper"]
                bt = bradley_terry(T, 0)
            else:
                jod = lo = hi = bt = np.full(n, np.nan)
            wins, tot = T.sum(1), T.sum(1) + T.sum(0)
            wl, wh = clopper_pearson(wins, tot, opts.level)
            rows = []
            for k, cid in enumerate(ids):
                row = {"id": cid, "source": conds[cid]["source"], "role": conds[cid]["role"], "jod": _f(jod[k]),
                       "lower": _f(lo[k]), "upper": _f(hi[k]), "bt_jod": _f(bt[k]), "wins": int(wins[k]),
                       "comparisons": int(tot[k]), "win_rate": _f(wins[k] / tot[k]) if tot[k] else None,
                       "win_lower": _f(wl[k]), "win_upper": _f(wh[k]), "score": _f(jod[k]), **metrics.get(cid, {})}
                if design.protocol == "2afc-noreference" and k > 0:
                    ncmp = int(T[0, k] + T[k, 0])
                    correct = int(T[0, k])
                    cl, ch = clopper_pearson(correct, ncmp, opts.level)
                    if ncmp == 0:
                        verdict = "no data"
                    elif ch < opts.threshold:
                        verdict = "indistinguishable"
                    elif cl > opts.threshold:
                        verdict = "distinguishable"
                    else:
                        verdict = "undecided"
                    row.update(trials=ncmp, original_picked=correct,
                               correct_rate=_f(correct / ncmp) if ncmp else None, correct_lower=_f(cl),
                               correct_upper=_f(ch), p_below_threshold=binomial_p_less(correct, ncmp, opts.threshold),
                               p_above_threshold=binomial_p_greater(correct, ncmp, opts.threshold), verdict=verdict)
                rows.append(row)
            pairs = []
            for i in range(n):
                for j in range(i + 1, n):
                    m = int(T[i, j] + T[j, i])
                    if m == 0:
                        continue
                    pl, ph = clopper_pearson(T[i, j], m, opts.level)
                    pairs.append({"a": ids[i], "b": ids[j], "a_over_b": int(T[i, j]), "n": m,
                                  "p": float(T[i, j] / m), "lower": float(pl), "upper": float(ph)})
            spear_bt = spearman(jod, bt)
            groups.append({"id": gid, "conditions": rows, "pairs": pairs, "spearman_jod_bt": spear_bt})
    report(progress, 3, 4, "rank correlations")
    cand = [c for g in groups for c in g["conditions"] if c["role"] != "reference"]
    score = [c["score"] if c["score"] is not None else np.nan for c in cand]
    mrow = {"spearman_score_texsim": None, "spearman_score_mae": None}
    if opts.metrics and cand:
        mrow["spearman_score_texsim"] = spearman(score, [c.get("texsim") if c.get("texsim") is not None else np.nan
                                                         for c in cand])
        mrow["spearman_score_mae"] = spearman(score, [c.get("mae") if c.get("mae") is not None else np.nan
                                                      for c in cand])
    mrow["conditions"] = len(cand)
    rts = [float(r["rt_ms"]) for r in responses if r["block"] == "main" and r["observer"] in included]
    info = store.info()
    res = {"session": info["name"], "path": info["path"], "protocol": design.protocol,
           "score": "mos" if design.protocol == "rating" else "jod",
           "options": asdict(opts), "observers": screening, "flagged": flagged, "included": included,
           "excluded": [o for o in observers if o not in included], "note": note,
           "responses": len(responses), "main_responses": sum(1 for r in responses if r["block"] == "main"),
           "median_rt_ms": float(np.median(rts)) if rts else None,
           "groups": groups, "metrics": mrow}
    report(progress, 4, 4, "analysed")
    return res


def _f(x):
    if x is None:
        return None
    x = float(x)
    return x if np.isfinite(x) else None


def require_answers(analysis: dict, path) -> None:
    if not analysis["main_responses"]:
        raise InputError(path, "a session with answered trials", "no answers yet")
