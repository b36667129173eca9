"""Registers the reflectance model kinds lm, plm and plmc with :mod:`btfstudio.core.models.registry`: their
options (:mod:`.options`), fit and load. The command line builds ``btfstudio fit lm|plm|plmc`` from these
(:mod:`btfstudio.commands.fit`)."""
from __future__ import annotations

from ..registry import register_kind
from .options import OPTIONS, ReflectanceRunOptions

_HELP = {"lm": "one-lobe Lafortune model per reflectance field (thesis eq. 8.11)",
         "plm": "polynomial extension of the one-lobe Lafortune model (eqs 8.12-8.13)",
         "plmc": "clustered PLM: index images + cluster lobes + mappings (8.2.4)"}


def _fit(kind):
    def fit(dataset_path, options=None, run: ReflectanceRunOptions | None = None, progress=None) -> dict:
        """Fit and store a ``kind`` model of the dataset; the JSON summary of :func:`.fitting.fit_model`."""
        from ...store import open_dataset
        from .fitting import fit_model
        run = run or ReflectanceRunOptions()
        with open_dataset(dataset_path, "a") as ds:
            r = fit_model(ds, kind, options=options, views=None if run.views is None else list(run.views),
                          progress=progress, resume=run.resume, mask=run.mask)
        r.pop("model", None)
        r.pop("mae_images", None)
        return r
    return fit


def _batch_options(kind):
    def batch_options(options=None, run: ReflectanceRunOptions | None = None):
        """(batch stage, its options) of ``btfstudio fit KIND --scheduler`` (:mod:`btfstudio.batch`): the
        complete fit settings with the run's mask; every view is fitted (one task per view)."""
        from ...errors import InputError
        from .fitting import settings_for
        run = run or ReflectanceRunOptions()
        if run.views is not None:
            raise InputError("--views", "all views with --scheduler (batch fits model every reflectance field)",
                             ",".join(str(v) for v in run.views))
        return kind, dict(settings_for(kind, options), mask=run.mask)
    return batch_options


def _load(model_dir):
    from .model import load_model
    return _Synth(load_model(model_dir))


class _Synth:
    """Adapter for ``btfstudio synth``: any direction, any output size (parametric-plane tiling)."""

    def __init__(self, model):
        self.model = model

    def info(self):
        return self.model.info()

    def render(self, theta_l, phi_l, theta_v, phi_v, size=None, *, tiles: int = 4, seed: int = 0):
        from .synth import synthesize
        return synthesize(self.model, theta_l, phi_l, theta_v, phi_v, size=size, tiles=tiles, seed=seed)


for _k in ("lm", "plm", "plmc"):
    register_kind(_k, help=_HELP[_k], options=OPTIONS[_k], fit=_fit(_k), load=_load,
                  run_options=ReflectanceRunOptions, batch_options=_batch_options(_k))
