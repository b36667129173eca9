"""Registers the probabilistic model kinds car2d, car3d and gmrf with :mod:`btfstudio.core.models.registry`:
their options (:class:`.options.MRFOptions`), fit and load. The command line builds
``btfstudio fit car2d|car3d|gmrf`` from these (:mod:`btfstudio.commands.fit`)."""
from __future__ import annotations

from ..registry import register_kind
from .options import MRFOptions, MRFRunOptions

_HELP = {"car2d": "probabilistic BTF model: K-L + pyramid + 2D causal auto-regressive models (thesis 7.3.6)",
         "car3d": "probabilistic BTF model: pyramid + 3D causal auto-regressive models (thesis 7.3.5)",
         "gmrf": "probabilistic BTF model: K-L + pyramid + toroidal Gaussian-Markov random fields (7.3.7)"}


def _fit(kind):
    def fit(dataset_path, options: MRFOptions | None = None, run: MRFRunOptions | None = None,
            progress=None) -> dict:
        """Fit and store a ``kind`` model (or the per-subspace ``run.kinds``); its ``info()`` and path."""
        from .model import fit_btf_model
        kinds = list(run.kinds) if run is not None and run.kinds else kind
        m = fit_btf_model(dataset_path, kinds, options=options, progress=progress,
                          segmentation_version=None if run is None else run.segmentation_version,
                          range_map_version=None if run is None else run.range_map_version)
        out = m.info()
        out["model"] = str(m.path)
        out["path"] = str(m.path)
        return out
    return fit


def _batch_options(kind):
    def batch_options(options: MRFOptions | None = None, run: MRFRunOptions | None = None):
        """(batch stage, its options) of ``btfstudio fit KIND --scheduler`` (:mod:`btfstudio.batch`): the model's
        settings with the kind (and the per-subspace kinds); one task per subspace."""
        from ...options import as_dict
        opts = {k: list(v) if isinstance(v, tuple) else v for k, v in as_dict(options or MRFOptions()).items()}
        opts["kind"] = kind
        if run is not None and run.kinds:
            opts["kinds"] = list(run.kinds)
        return "mrf", opts
    return batch_options


def _load(model_dir):
    from .model import load_btf_model
    return load_btf_model(model_dir)


def _matches(kind):
    """A stored model is this kind's (a mixed-kind 'mrf' model is reported as car2d's: one loader serves all)."""
    def matches(meta):
        a = meta.get("attrs", {})
        return "kinds" in a and (a.get("kind") == kind or (kind == "car2d" and a.get("kind") == "mrf"))
    return matches


for _k in ("car2d", "car3d", "gmrf"):
    register_kind(_k, help=_HELP[_k], options=MRFOptions, fit=_fit(_k), load=_load, matches=_matches(_k),
                  run_options=MRFRunOptions, batch_options=_batch_options(_k))
