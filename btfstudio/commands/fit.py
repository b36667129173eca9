"""``btfstudio fit KIND DATASET``: fit a BTF model of any registered kind (lm, plm, plmc, ...).

Kinds come from :mod:`btfstudio.core.models.registry`; a new kind registers itself there and
appears here without any edit to this file. Each kind's flags are the fields of its options dataclass
and of its run options (:mod:`btfstudio.commands._options`).
"""
from __future__ import annotations

from . import _options as O


#: the kinds with measured --quality presets (btfstudio bench trade)
QUALITY_KINDS = ("lm", "plm", "plmc")


def register(sub):
    from ..core.models.registry import get_kind, model_kinds
    p = sub.add_parser("fit", help="fit a BTF model (lm, plm, plmc, ...) to a dataset")
    kinds = p.add_subparsers(dest="kind", metavar="KIND", required=True)
    for name in model_kinds():
        k = get_kind(name)
        kp = kinds.add_parser(name, help=k.help)
        kp.add_argument("dataset", help="the dataset folder (the model is stored beside it as derived/model-KIND)")
        O.add_options(kp, k.options)
        if k.run_options is not None:
            O.add_options(kp, k.run_options)
        if name in QUALITY_KINDS:
            from ._quality import add_quality
            add_quality(kp, f"fit {name}")
        if k.batch_options is not None:
            from .batch import add_scheduler_flag
            add_scheduler_flag(kp)
        O.add_quiet(kp)
        O.add_json(kp)
        kp.set_defaults(func=_runner(name))


def _runner(name):
    def run(args):
        from ..core.models.registry import get_kind
        k = get_kind(name)
        quality = None
        if name in QUALITY_KINDS:
            from ._quality import apply_quality
            quality = apply_quality(args, f"fit {name}")
        options = O.options_from_args(k.options, args, **(quality or {}).get("not_flags", {}))
        run_options = O.options_from_args(k.run_options, args) if k.run_options is not None else None
        if getattr(args, "scheduler", None):
            result = _fit_on_cluster(k, args, options, run_options)
        else:
            result = k.fit(args.dataset, options, run_options, O.progress_for(args, f"fit {name}"))
        if quality:
            result["quality"] = quality
        if not args.json:
            for key, v in result.items():
                if isinstance(v, list) and len(v) > 8:
                    v = f"[{len(v)} values]"
                print(f"{key}: {v}")
        return result
    return run


def _fit_on_cluster(kind, args, options, run_options) -> dict:
    """``--scheduler``: the fit as batch tasks (one per view, or per subspace for MRF models)."""
    from pathlib import Path

    from ..core.store import open_dataset
    from .batch import run_single_stage
    stage, stage_options = kind.batch_options(options, run_options)
    ds = open_dataset(args.dataset)       # a clear error for a bad dataset before any cluster starts
    work = ds.path / "derived" / f".batch-{stage}"
    report, part = run_single_stage({"name": "dataset", "dataset": str(ds.path)}, stage, stage_options,
                                    args.scheduler, work, result="save",
                                    quiet=args.json or getattr(args, "quiet", False))
    out = dict(part)
    out.update(kind=kind.name, model=part["path"], scheduler=report["scheduler"], workers=report["workers"],
               tasks=report["tasks"], seconds=report["seconds"], dataset=str(Path(args.dataset)))
    return out
