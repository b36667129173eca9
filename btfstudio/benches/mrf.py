"""``btfstudio bench mrf``: synthesis times, model size, structure and texture similarity of the MRF models.

Timing (15 subspace images of 512², ``--threads`` threads; the kernels release the GIL; the minimum of
``--repeats`` runs; all 15 subspaces synthesised from one seed as the BTF model does, thesis 7.3.6):

* ``car2d_s``, ``car3d_s``, ``gmrf_s``: thesis Table 7.1's "3 / 2" configuration (3 pyramid planes,
  contextual neighbourhood of 2: 3.9 s, 8.0 s, 19.4 s on an Athlon 1.9 GHz) with today's synthesis, i.e.
  every plane and the colour channels matched to the original's marginals (``match='levels'``);
  ``*_baseline_s`` is the same 15 models synthesised without the matching (the synthesis before issue 19),
  in the same run; ``*_final_match_s`` matches only the colour channels (``match='final'``, also never
  negative); ``*_single_thread_s`` and ``*_distinct_noise_s`` as before (one thread; own noise per subspace).
* ``*_default_s``: the models the defaults fit (support set chosen by D_j among the stable candidates up to
  η = 22, levels from the correlation length, constrained ML GMRF, structure check with the tiled fallback,
  marginal matching); ``*_default_tiled`` how many of the 15 are tiled, ``*_default_levels`` and
  ``*_default_eta`` the levels and finest-level support sizes chosen; ``*_old_default_s`` the defaults before
  issue 19 (orders 1-3, 3 levels, LS GMRF, no matching, no structure check), the in-run baseline.
  The 15 models are fitted to 15 different (view, light) images of a virtual material at 256².

Model size (``model_bytes``, ``compression`` for a bonn81 × bonn81 dataset of 256²): segmented from a 32²
rendering of all 6561 images, a 256² dataset with the representatives and the head-on reflectance field,
fitted by ``fit_btf_model`` with the defaults; compression = 6561 × 256² × 3 bytes / model_bytes.

Structure (``structure``): per preset (128², light 45°/0°) and for a synthetic near-regular weave, car2d with
the defaults: the first four spectral peaks' errors (bins) and the orientation error (°) of a fresh
synthesis, whether it is tiled, and whether two disjoint crops of the original (256²) pass the check
against each other (where they do not, the texture itself is not stationary: the floor).

Similarity (``similarity`` per preset): a 2D CAR model (defaults) fitted to one quadrant of a 256² image,
synthesised at 128²; ``right`` is :func:`~btfstudio.core.models.texsim.texture_similarity` of the synthesis
and the *opposite* quadrant, ``wrong`` the best similarity of that quadrant to any *other* preset's synthesis;
``scores`` the per-term distances of the right pair. ``triplets`` counts the validation triplets of
:func:`~btfstudio.core.models.texsim.validation_triplets` that pass (presets and scikit-image's brick,
grass, gravel at 256², 128² crops), and the same for the second-order measure alone (the measure before).

``--domains`` adds the measurement that chose the marginal matching: per texture and kind, negative pixels,
histogram distance and similarity for the linear and log domains with no, final and per-level matching.
"""
from __future__ import annotations

import shutil
import tempfile
import time
import warnings
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

STAGE = "mrf"
HELP = "MRF models: synthesis times (15 x 512^2, 3 levels), model size for bonn81 x bonn81 at 256^2, similarity"

THESIS_TABLE_7_1 = {"car2d_s": 3.9, "car3d_s": 8.0, "gmrf_s": 19.4}


def add_arguments(p):
    p.add_argument("--preset", default="leather", help="material for the timing and the model size")
    p.add_argument("--images", type=int, default=15)
    p.add_argument("--size", type=int, default=512, help="synthesis size (default 512)")
    p.add_argument("--levels", type=int, default=3, help="pyramid levels of the Table 7.1 configuration")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--repeats", type=int, default=3, help="timing repeats (the minimum is reported)")
    p.add_argument("--skip-size", action="store_true", help="skip the bonn81 model-size measurement")
    p.add_argument("--skip-similarity", action="store_true")
    p.add_argument("--skip-triplets", action="store_true")
    p.add_argument("--skip-structure", action="store_true")
    p.add_argument("--skip-defaults", action="store_true", help="skip the default-configuration timing")
    p.add_argument("--domains", action="store_true", help="also measure the domain / matching choice")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--cn-size", type=int, default=2,
                   help="contextual neighbourhood size for the timing: 2 matches Table 7.1's '3 / 2' row "
                        "(CAR order 1 = 2 causal neighbours; GMRF 2 symmetric lag pairs)")


def _training_images(preset, n, size, seed):
    from ..core import geometry, materials
    mat = materials.make_material(preset, size, seed)
    s = geometry.bonn81()
    rng = np.random.default_rng(seed)
    pairs = [(int(rng.integers(81)), int(rng.integers(81))) for _ in range(n)]
    imgs = [materials.render_image(mat, s.theta_deg[l], s.phi_deg[l], s.theta_deg[v], s.phi_deg[v]) for v, l in pairs]
    return imgs


def _time_synthesis(models, size, threads, repeats, seed, shared_noise: bool = True):
    """Best wall time over ``repeats`` to synthesise every model at size².

    With ``shared_noise`` all subspaces use one seed, as the probabilistic BTF model does (its subspace
    images stay registered, thesis 7.3.6), so each pyramid plane's white-noise texture is generated
    once per run and shared (the noise texture of 7.5.1). Otherwise every subspace has its own seed.
    The noise cache is cleared before every run, so nothing is carried over between runs."""
    from ..core.models.mrf import noise

    def one(k):
        return models[k].synthesize((size, size), seed=seed if shared_noise else seed + k)
    one(0)  # compile the kernels
    best = np.inf
    for _ in range(repeats):
        noise.clear()
        t0 = time.perf_counter()
        if threads > 1:
            with ThreadPoolExecutor(threads) as ex:
                out = list(ex.map(one, range(len(models))))
        else:
            out = [one(k) for k in range(len(models))]
        best = min(best, time.perf_counter() - t0)
    noise.clear()
    assert all(np.all(np.isfinite(o)) for o in out)
    return best, out


def _model_size(preset, seed, work: Path):
    from ..core import geometry, materials, segment
    from ..core.models.mrf.model import fit_btf_model
    from ..core.store import create_dataset
    b81 = geometry.bonn81()
    small = materials.simulate_dataset(preset, 32, b81, b81, work / "seg32.btfd", seed=seed)
    seg, _ = segment.segment_dataset(small, save=False)
    small.close()
    mat = materials.make_material(preset, 256, seed)
    ds = create_dataset(work / "b81_256.btfd", b81, b81, 256, 256, material=preset)
    need = {(int(v), int(l)) for v, l in seg.representatives}
    need |= {(0, l) for l in range(81)}
    for v, l in sorted(need):
        ds.write_image(v, l, materials.render_image(mat, b81.theta_deg[l], b81.phi_deg[l], b81.theta_deg[v],
                                                    b81.phi_deg[v]))
    segment.save_segmentation(ds, seg)
    model = fit_btf_model(ds, "car2d", seed=seed)
    ds.close()
    return model


def _bench_textures(size, seed):
    """Presets (head-on, light 45°/0°) and scikit-image's brick, grass, gravel (sRGB decoded) at ``size``²."""
    import skimage.data as data
    from ..core import materials
    out = {p: materials.render_image(materials.make_material(p, size, seed), 45.0, 0.0, 0.0, 0.0).astype(np.float64)
           for p in materials.PRESETS}
    for n in ("brick", "grass", "gravel"):
        a = getattr(data, n)().astype(np.float64) / 255.0
        f = a.shape[0] // size
        a = a[: size * f, : size * f].reshape(size, f, size, f).mean(axis=(1, 3)) ** 2.2
        out[n] = np.repeat(a[..., None], 3, axis=2)
    return out


def _similarity(seed, textures256):
    from ..core import materials
    from ..core.models.mrf.subspace import fit_subspace
    from ..core.models.texsim import texture_scores, texture_statistics
    size = 128
    origs, synths = {}, {}
    for p in materials.PRESETS:
        img = textures256[p]
        origs[p] = texture_statistics(img[size:, size:])          # reference: another part of the sample
        model = fit_subspace(img[:size, :size], "car2d", "auto", seed=seed)
        synths[p] = texture_statistics(model.synthesize((size, size), seed=seed + 1))
    out = {}
    for p in materials.PRESETS:
        sc = texture_scores(origs[p], synths[p])
        wrong = {q: texture_scores(origs[p], synths[q])["similarity"] for q in materials.PRESETS if q != p}
        w = max(wrong, key=wrong.get)
        out[p] = {"right": round(sc["similarity"], 4), "wrong": round(wrong[w], 4), "wrong_preset": w,
                  "ranked_right": bool(sc["similarity"] > wrong[w]),
                  "scores": {k: round(v, 3) for k, v in sc.items() if k not in ("distance", "similarity")}}
    return out


def _triplets(textures256, seed):
    from ..core.models.texsim import SECOND_ORDER_GROUPS, texture_distance, texture_statistics, validation_triplets
    trips = validation_triplets(textures256, crop=128, seed=seed)
    cache: dict = {}

    def st(x):
        k = id(x)
        if k not in cache:
            cache[k] = (x, texture_statistics(x))
        return cache[k][1]
    counts = {"a": [0, 0], "b": [0, 0], "c": [0, 0]}
    counts2 = {"a": [0, 0], "b": [0, 0], "c": [0, 0]}
    failed = []
    for ref, better, worse, kind, name in trips:
        ok = texture_distance(st(ref), st(better)) < texture_distance(st(ref), st(worse))
        ok2 = (texture_distance(st(ref), st(better), groups=SECOND_ORDER_GROUPS)
               < texture_distance(st(ref), st(worse), groups=SECOND_ORDER_GROUPS))
        counts[kind][0] += ok
        counts[kind][1] += 1
        counts2[kind][0] += ok2
        counts2[kind][1] += 1
        if not ok:
            failed.append(name)
    passed = sum(v[0] for v in counts.values())
    total = sum(v[1] for v in counts.values())
    return {"passed": passed, "total": total, "fraction": round(passed / total, 4),
            "per_kind": {k: f"{v[0]}/{v[1]}" for k, v in counts.items()}, "failed": failed,
            "second_order_only": {"passed": sum(v[0] for v in counts2.values()),
                                  "per_kind": {k: f"{v[0]}/{v[1]}" for k, v in counts2.items()}}}


def _structure(seed, textures256, textures128):
    from ..core.models.mrf.structure import near_regular_weave, structure_check
    from ..core.models.mrf.subspace import fit_subspace
    from ..core import materials
    out = {}
    cases = {p: (textures128[p], textures256[p]) for p in materials.PRESETS}
    cases["weave"] = (near_regular_weave(128, 12.0, seed=seed).astype(np.float64),
                      near_regular_weave(256, 12.0, seed=seed + 1).astype(np.float64))
    for name, (img, big) in cases.items():
        own = structure_check(big[:128, :128], big[128:, 128:])
        m = fit_subspace(img, "car2d", "auto", seed=seed)
        c = structure_check(img, m.synthesize((128, 128), seed=seed + 21))
        out[name] = {"ok": c.ok, "peak_errors_bins": c.peak_errors_bins, "spurious_errors_bins": c.spurious_errors_bins,
                     "orientation_error_deg": round(c.orientation_error_deg, 2), "oriented": c.oriented,
                     "tiled": m.tiled, "model": m.describe(), "original_crops_pass": own.ok,
                     "original_crops_reasons": own.reasons}
    return out


def _domains(seed, textures256):
    from ..core.models.mrf.marginals import histogram_distance
    from ..core.models.mrf.subspace import KINDS, fit_subspace
    from ..core.models.texsim import texture_statistics, texture_similarity
    configs = [(d, m) for d in ("linear", "log") for m in ("none", "final", "levels")]
    agg = {f"{d}/{m}": {"neg_images": 0, "neg_fraction": [], "hd": [], "sim": []} for d, m in configs}
    for name, img in textures256.items():
        tr, ref = img[:128, :128], img[128:, 128:]
        sref = texture_statistics(ref)
        for kind in KINDS:
            for d, mt in configs:
                m = fit_subspace(tr, kind, "auto", seed=seed, domain=d, match=mt, structure="off")
                y = m.synthesize((128, 128), seed=seed + 1)
                a = agg[f"{d}/{mt}"]
                neg = float((y < 0).mean())
                a["neg_images"] += neg > 0
                a["neg_fraction"].append(neg)
                yc = np.maximum(y, 0)
                a["hd"].append(histogram_distance(ref, yc))
                a["sim"].append(texture_similarity(sref, yc))
    return {k: {"syntheses_with_negative_pixels": f"{v['neg_images']}/{len(v['hd'])}",
                "mean_negative_fraction": round(float(np.mean(v["neg_fraction"])), 4),
                "max_negative_fraction": round(float(np.max(v["neg_fraction"])), 4),
                "mean_histogram_distance": round(float(np.mean(v["hd"])), 4),
                "mean_similarity": round(float(np.mean(v["sim"])), 4)} for k, v in agg.items()}


def run(args) -> dict:
    from ..core.models.mrf.car import causal_neighbourhood
    from ..core.models.mrf.subspace import fit_subspace
    warnings.simplefilter("ignore")
    from ._common import speedup
    t_start = time.perf_counter()
    res = {"images": args.images, "size": args.size, "levels": args.levels, "threads": args.threads,
           "preset": args.preset, "thesis_table_7_1_s": THESIS_TABLE_7_1,
           "baseline": "the same run: *_baseline_s = the Table 7.1 models synthesised without marginal matching "
                       "(the synthesis before issue 19); *_old_default_s = the defaults before issue 19 (orders "
                       "1-3, 3 levels, LS GMRF, no matching, no structure check); speedup = car2d_baseline_s / "
                       "car2d_s (below 1: the cost of the matching)"}
    imgs = _training_images(args.preset, args.images, 256, args.seed)
    order = next(o for o in range(1, 9) if len(causal_neighbourhood(o)) >= args.cn_size)
    res["cn_size"] = {"car_eta": len(causal_neighbourhood(order)), "gmrf_lag_pairs": args.cn_size}
    for kind in ("car2d", "car3d", "gmrf"):
        t0 = time.perf_counter()
        models = [fit_subspace(im, kind, args.levels, orders=(order,), gmrf_max_lags=args.cn_size,
                               structure="off", seed=args.seed + k) for k, im in enumerate(imgs)]
        res[f"{kind}_fit_s"] = round(time.perf_counter() - t0, 3)
        t, out = _time_synthesis(models, args.size, args.threads, args.repeats, args.seed)
        res[f"{kind}_s"] = round(t, 4)
        res[f"{kind}_negative_pixels"] = int(sum(int((o < 0).sum()) for o in out))
        res[f"{kind}_single_thread_s"] = round(_time_synthesis(models, args.size, 1, 1, args.seed)[0], 4)
        res[f"{kind}_distinct_noise_s"] = round(_time_synthesis(models, args.size, args.threads, args.repeats,
                                                                args.seed, shared_noise=False)[0], 4)
        for m in models:
            m.match = "final"                 # the same models, matching only the colour channels
        res[f"{kind}_final_match_s"] = round(_time_synthesis(models, args.size, args.threads, args.repeats,
                                                             args.seed)[0], 4)
        for m in models:
            m.match = "none"                  # the same models, the synthesis before issue 19
        t, out = _time_synthesis(models, args.size, args.threads, args.repeats, args.seed)
        res[f"{kind}_baseline_s"] = round(t, 4)
        res[f"{kind}_baseline_negative_fraction"] = round(float(np.mean([(o < 0).mean() for o in out])), 4)
        res[f"{kind}_matching_overhead"] = round(res[f"{kind}_s"] / max(t, 1e-9), 3)
        res[f"{kind}_speedup_vs_thesis"] = round(THESIS_TABLE_7_1[f"{kind}_s"] / res[f"{kind}_s"], 1)
        if not args.skip_defaults:
            t0 = time.perf_counter()
            new = [fit_subspace(im, kind, "auto", seed=args.seed + k) for k, im in enumerate(imgs)]
            res[f"{kind}_default_fit_s"] = round(time.perf_counter() - t0, 2)
            res[f"{kind}_default_s"] = round(_time_synthesis(new, args.size, args.threads, args.repeats, args.seed)[0], 4)
            res[f"{kind}_default_tiled"] = int(sum(m.tiled for m in new))
            res[f"{kind}_default_levels"] = sorted({int(m.n_levels) for m in new if not m.tiled})
            res[f"{kind}_default_eta"] = sorted({int(getattr(p, "eta", len(getattr(p, "a", []))))
                                                 for m in new for p in (m.levels[0] if m.levels else [])})
            old = [fit_subspace(im, kind, 3, orders=(1, 2, 3), gmrf_method="ls", match="none", structure="off",
                                seed=args.seed + k) for k, im in enumerate(imgs)]
            res[f"{kind}_old_default_s"] = round(_time_synthesis(old, args.size, args.threads, args.repeats,
                                                                 args.seed)[0], 4)
    res["speedup"] = speedup(res["car2d_baseline_s"], res["car2d_s"])
    if not args.skip_size:
        work = Path(tempfile.mkdtemp(prefix="btf-bench-mrf-"))
        try:
            t0 = time.perf_counter()
            model = _model_size(args.preset, args.seed, work)
            a = model.attrs
            res.update({"model_bytes": int(a["model_bytes"]), "compression": round(float(a["compression"]), 1),
                        "subspaces": model.n_subspaces, "model_size_seconds": round(time.perf_counter() - t0, 1),
                        "model_tiled_subspaces": a.get("tiled", []), "model_levels": a.get("levels"),
                        "raw_bytes_8bit": 81 * 81 * 256 * 256 * 3})
        finally:
            shutil.rmtree(work, ignore_errors=True)
    need = not (args.skip_similarity and args.skip_triplets and args.skip_structure and not args.domains)
    t256 = _bench_textures(256, args.seed) if need else None
    if not args.skip_similarity:
        res["similarity"] = _similarity(args.seed, t256)
        res["similarity_ranked_right"] = f"{sum(v['ranked_right'] for v in res['similarity'].values())}/" \
                                         f"{len(res['similarity'])}"
    if not args.skip_triplets:
        res["triplets"] = _triplets(t256, args.seed)
    if not args.skip_structure:
        res["structure"] = _structure(args.seed, t256, _bench_textures(128, args.seed))
    if args.domains:
        res["domains"] = _domains(args.seed, t256)
    res["bench_seconds"] = round(time.perf_counter() - t_start, 1)
    return res
