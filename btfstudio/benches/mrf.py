"""``btfstudio bench mrf``: synthesis times, model size and texture similarity of the MRF models.

* ``car2d_s``, ``car3d_s``, ``gmrf_s``: wall time to synthesise 15 subspace images of 512² with 3
  pyramid levels each, in the configuration of thesis Table 7.1's "3 / 2" row (3 pyramid planes,
  contextual neighbourhood of 2: 3.9 s, 8.0 s, 19.4 s on an Athlon 1.9 GHz); ``*_selected_cn_s`` is the
  same with the (larger) neighbourhoods that support-set selection picks.
  The 15 models are fitted to 15 different (view, light) images of a virtual material at 256²; the
  synthesis runs on ``--threads`` threads (the kernels release the GIL). As in the BTF model, all 15
  subspaces are synthesised from one seed, so each plane's white-noise texture is generated once per
  run (thesis 7.5.1); ``*_distinct_noise_s`` gives every subspace its own noise, and
  ``*_single_thread_s`` is the same run on one thread (the in-run baselines; ``speedup`` is the 2D CAR
  single-thread time over the threaded one).
* ``model_bytes`` and ``compression`` for a bonn81 × bonn81 dataset of 256²: the dataset is segmented
  from a 32² rendering of all 6561 images (the segmentation only needs histograms), then a 256² dataset
  holding the representatives and the head-on reflectance field (for the range map) is written and the
  2D CAR model fitted to it through the ordinary ``fit`` path; ``model_bytes`` is the model folder on
  disk and ``compression`` = 6561 × 256² × 3 bytes / model_bytes.
* ``similarity`` per preset: a 2D CAR model is fitted to one quadrant of a 256² image (view 0°, light
  45°/0°) and synthesised at 128²; ``right`` is :func:`btfstudio.core.models.texsim.texture_similarity` between
  the synthesis and the *opposite* quadrant of the same image (no pixel correspondence), ``wrong`` the
  best similarity of that quadrant to a synthesis from any *other* preset's model, so ``right > wrong``
  shows that the measure ranks the right model first.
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
    p.add_argument("--levels", type=int, default=3)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--repeats", type=int, default=3, help="timing repeats (the minimum is reported)")
    p.add_argument("--skip-size", action="store_true", help="skip the bonn81 model-size measurement")
    p.add_argument("--skip-similarity", action="store_true")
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
    return best


def _model_size(preset, seed, work: Path, levels):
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
    model = fit_btf_model(ds, "car2d", n_levels=levels, seed=seed)
    ds.close()
    return model.attrs["model_bytes"], model.attrs["compression"], seg.n_clusters


def _similarity(seed, levels):
    from ..core import materials
    from ..core.models.mrf.subspace import fit_subspace
    from ..core.models.texsim import texture_similarity
    size = 128
    origs, synths = {}, {}
    for p in materials.PRESETS:
        mat = materials.make_material(p, size * 2, seed)
        img = materials.render_image(mat, 45.0, 0.0, 0.0, 0.0)
        origs[p] = img[size:, size:]                     # reference: another part of the sample
        model = fit_subspace(img[:size, :size], "car2d", levels, seed=seed)
        synths[p] = np.maximum(model.synthesize((size, size), seed=seed + 1), 0)
    out = {}
    for p in materials.PRESETS:
        right = texture_similarity(origs[p], synths[p])
        wrong = max(texture_similarity(origs[p], synths[q]) for q in materials.PRESETS if q != p)
        out[p] = {"right": round(right, 4), "wrong": round(wrong, 4), "ranked_right": bool(right > wrong)}
    return out


def run(args) -> dict:
    from ..core.models.mrf.subspace import fit_subspace
    warnings.simplefilter("ignore")
    from ._common import speedup
    imgs = _training_images(args.preset, args.images, 256, args.seed)
    res = {"images": args.images, "size": args.size, "levels": args.levels, "threads": args.threads,
           "preset": args.preset, "thesis_table_7_1_s": THESIS_TABLE_7_1}
    from ..core.models.mrf.car import causal_neighbourhood
    order = next(o for o in range(1, 9) if len(causal_neighbourhood(o)) >= args.cn_size)
    res["cn_size"] = {"car_eta": len(causal_neighbourhood(order)), "gmrf_lag_pairs": args.cn_size}
    for kind in ("car2d", "car3d", "gmrf"):
        t0 = time.perf_counter()
        models = [fit_subspace(im, kind, args.levels, orders=(order,), gmrf_max_lags=args.cn_size,
                               seed=args.seed + k) for k, im in enumerate(imgs)]
        res[f"{kind}_fit_s"] = round(time.perf_counter() - t0, 3)
        res[f"{kind}_s"] = round(_time_synthesis(models, args.size, args.threads, args.repeats, args.seed), 4)
        res[f"{kind}_single_thread_s"] = round(_time_synthesis(models, args.size, 1, 1, args.seed), 4)
        res[f"{kind}_distinct_noise_s"] = round(_time_synthesis(models, args.size, args.threads, args.repeats,
                                                                args.seed, shared_noise=False), 4)
        res[f"{kind}_speedup_vs_thesis"] = round(THESIS_TABLE_7_1[f"{kind}_s"] / res[f"{kind}_s"], 1)
        # the same with the neighbourhood the D_j statistic / correlation method choose (larger)
        sel = [fit_subspace(im, kind, args.levels, seed=args.seed + k) for k, im in enumerate(imgs)]
        res[f"{kind}_selected_cn_s"] = round(_time_synthesis(sel, args.size, args.threads, args.repeats, args.seed), 4)
    res["baseline"] = ("the same 2D CAR synthesis on one thread (car2d_single_thread_s); the thesis's Table 7.1 "
                       "times are in thesis_table_7_1_s")
    res["speedup"] = speedup(res["car2d_single_thread_s"], res["car2d_s"])
    if not args.skip_size:
        work = Path(tempfile.mkdtemp(prefix="btf-bench-mrf-"))
        try:
            t0 = time.perf_counter()
            nbytes, comp, D = _model_size(args.preset, args.seed, work, args.levels)
            res.update({"model_bytes": int(nbytes), "compression": round(float(comp), 1), "subspaces": D,
                        "model_size_seconds": round(time.perf_counter() - t0, 1),
                        "raw_bytes_8bit": 81 * 81 * 256 * 256 * 3})
        finally:
            shutil.rmtree(work, ignore_errors=True)
    if not args.skip_similarity:
        res["similarity"] = _similarity(args.seed, args.levels)
    return res
