"""Trade stage ``segment``: segmentation settings against known appearance groups.

The datasets are procedural BTFs of known groups (:class:`btfstudio.core.segment.synth.GroupBTF`, written with
their ``segmentation_truth``); the presets are group layouts (:data:`GROUP_PRESETS`). Each point computes the
Lab cumulative-histogram features (:func:`~btfstudio.core.segment.dataset_features`, the features of one
``(bins, step)`` pair are computed once and their time is added to every point that uses them) and
clusters them (:func:`~btfstudio.core.segment.segment`, the dimensionality chosen by ``auto_method``), as
``btfstudio segment`` does. Error: ``ari_error`` = 1 − adjusted Rand index against the true groups (``ari`` is
reported too); ``bytes``: the arrays the segmentation product stores.
"""
from __future__ import annotations

import time

import numpy as np

from ..sweep import PointOutput, Stage, register

#: name -> GroupBTF settings
GROUP_PRESETS = {
    "rings6": dict(n_groups=6, assignment="light-rings", shading=0.35, specular=0.4, noise=0.01),
    "random4": dict(n_groups=4, assignment="random", shading=0.25, specular=0.0, noise=0.005),
    "random8": dict(n_groups=8, assignment="random", shading=0.3, specular=0.2, noise=0.01),
}


def grid(quick: bool) -> list[dict]:
    if quick:
        return [{"bins": b, "step": st, "n_init": 4, "auto_method": a}
                for b in (32, 256) for st in (1, 4) for a in ("split", "pca")]
    return [{"bins": b, "step": st, "n_init": n, "auto_method": a}
            for b in (32, 64, 256) for st in (1, 2, 4) for n in (1, 4) for a in ("split", "pca")]


def label(s: dict) -> str:
    return f"bins {s['bins']}, step {s['step']}, {s['n_init']} restarts, D by {s['auto_method']}"


def make_dataset(preset: str, path, quick: bool, seed: int):
    """Write the GroupBTF of ``preset`` (sparse × sparse at 32² quick, bonn81 × bonn81 at 32² otherwise)."""
    from ...errors import InputError
    from ...geometry import sampling
    from ...segment.synth import GroupBTF
    if preset not in GROUP_PRESETS:
        raise InputError("segment trade preset", f"one of {sorted(GROUP_PRESETS)}", repr(preset))
    s = sampling("sparse" if quick else "bonn81")
    gen = GroupBTF(s, s, 32, seed=seed, **GROUP_PRESETS[preset])
    ds = gen.write(path, material=f"groups-{preset}")
    return ds


class Inputs:
    def __init__(self, ds, seed):
        self.ds, self.seed = ds, seed
        self.truth = ds.load_derived("segmentation_truth").array("groups").ravel()
        self.features = {}


def prepare(ds, quick, seed):
    if not ds.has_derived("segmentation_truth"):
        from ...errors import DatasetError
        raise DatasetError(ds.path, "a dataset with known groups (segmentation_truth) for the segment sweep",
                           "none")
    return Inputs(ds, seed)


def _features(inp: Inputs, bins: int, step: int):
    from ... import segment as S
    key = (bins, step)
    if key not in inp.features:
        t0, c0 = time.perf_counter(), time.process_time()
        df = S.dataset_features(inp.ds, bins=bins, step=step, cache=False)
        inp.features[key] = (df, time.perf_counter() - t0, time.process_time() - c0)
    return inp.features[key]


def _bytes(seg) -> int:
    return int(sum(np.asarray(a).nbytes for a in seg.to_arrays().values()))


def point(inp: Inputs, s: dict) -> PointOutput:
    from sklearn.metrics import adjusted_rand_score
    from ... import segment as S
    from ..measure import metered
    df, tf, cf = _features(inp, int(s["bins"]), int(s["step"]))
    seg, meter, msgs = metered(S.segment, df.features, df.shape, "auto", patches=df.patches, mean_lab=df.mean_lab,
                               auto_method=s["auto_method"], n_init=int(s["n_init"]), seed=inp.seed)
    ari = float(adjusted_rand_score(inp.truth, seg.index.ravel()))
    m = {"ari": ari, "ari_error": 1.0 - ari, "clusters": int(seg.n_clusters), "bytes": _bytes(seg),
         "wall_s": tf + meter["wall_s"], "cpu_s": cf + meter["cpu_s"], "peak_mb": meter["peak_mb"],
         "features_wall_s": tf}
    return PointOutput(m, [df.features, seg.index], msgs)


def extremes(quick: bool, seed: int) -> dict:
    from ...geometry import Sampling, sampling
    from ...segment.synth import GroupBTF
    s = sampling("sparse")
    n = 16
    base = GroupBTF(s, s, n, n_groups=3, assignment="random", seed=seed)
    fields = np.stack([base.field(v) for v in range(len(s))])          # (V, L, n, n, 3)
    one = np.zeros(base.groups.shape, np.int32)
    near = base.groups % 2
    nf = fields[:, :, :, :, :].copy()
    t0 = base.textures[0][:n, :n]
    for v in range(len(s)):
        for l in range(len(s)):
            nf[v, l] = t0 * (1.0 + 1e-3 * near[v, l])
    graz = Sampling.from_rings("grazing", ((0, 1), (85, 4), (89, 4)))
    g = GroupBTF(graz, graz, n, n_groups=3, assignment="random", seed=seed)
    return {
        "black": (np.zeros_like(fields), one),
        "saturated": (np.full_like(fields, 5.0), one),
        "constant": (np.full_like(fields, 0.5), one),
        "near_singular": (nf, near),
        "grazing": (np.stack([g.field(v) for v in range(len(graz))]), g.groups),
    }


def extreme_point(x, s: dict) -> PointOutput:
    from sklearn.metrics import adjusted_rand_score
    from ... import segment as S
    fields, truth = x
    V, L = fields.shape[:2]
    df = S.features_from_fields(iter(fields), (V, L), bins=int(s["bins"]), step=int(s["step"]), pca_window=8)
    seg = S.segment(df.features, df.shape, "auto", patches=df.patches, mean_lab=df.mean_lab,
                    auto_method=s["auto_method"], n_init=int(s["n_init"]), seed=0)
    ari = float(adjusted_rand_score(truth.ravel(), seg.index.ravel()))
    return PointOutput({"ari": ari, "ari_error": 1.0 - ari, "clusters": int(seg.n_clusters)},
                       [df.features, seg.index], [])


STAGE = register(Stage(
    name="segment", title="Segmentation: features and clustering against known groups",
    errors=("ari_error",), error_labels={"ari_error": "1 − adjusted Rand index"},
    presets=tuple(GROUP_PRESETS), quick_presets=("rings6", "random4"),
    grid=grid, prepare=prepare, point=point, extremes=extremes, extreme_point=extreme_point, label=label,
    group=lambda s: "segment", targets={"segment": "segment"}, fast_slack=0.05, version=1,
    dataset=make_dataset))
