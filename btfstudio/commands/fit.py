"""``btfstudio fit KIND DATASET``: fit a BTF model of any registered kind (lm, plm, plmc, ...).

Kinds come from :mod:`btfstudio.core.models.registry`; a new kind registers itself there and
appears here without any edit to this file.
"""
from __future__ import annotations


def register(sub):
    from ..cli import add_json_flag
    from ..core.models.registry import get_kind, model_kinds
    p = sub.add_parser("fit", help="fit a BTF model (lm, plm, plmc, ...) to a dataset")
    kinds = p.add_subparsers(dest="kind", metavar="KIND", required=True)
    for name in model_kinds():
        k = get_kind(name)
        kp = kinds.add_parser(name, help=k.help)
        kp.add_argument("dataset", help="the dataset folder (the model is stored beside it as derived/model-KIND)")
        add_json_flag(kp)
        k.add_arguments(kp)
        if k.batch_options is not None:
            from .batch import add_scheduler_flag
            add_scheduler_flag(kp)
        kp.set_defaults(func=_runner(name))


def _runner(name):
    def run(args):
        from ..core.models.registry import get_kind
        k = get_kind(name)
        if getattr(args, "scheduler", None):
            result = _fit_on_cluster(k, args)
        else:
            result = k.fit(args.dataset, args)
        if not args.json:
            for key, v in result.items():
                if isinstance(v, list) and len(v) > 8:
                    v = f"[{len(v)} values]"
                print(f"{key}: {v}")
        return result
    return run


def _fit_on_cluster(kind, args) -> dict:
    """``--scheduler``: the fit as batch tasks (one per view, or per subspace for MRF models)."""
    from pathlib import Path

    from ..core.store import open_dataset
    from .batch import run_single_stage
    stage, options = kind.batch_options(args)
    ds = open_dataset(args.dataset)       # a clear error for a bad dataset before any cluster starts
    work = ds.path / "derived" / f".batch-{stage}"
    report, part = run_single_stage({"name": "dataset", "dataset": str(ds.path)}, stage, options, args.scheduler,
                                    work, result="save", quiet=args.json or getattr(args, "quiet", False))
    out = dict(part)
    out.update(kind=kind.name, model=part["path"], scheduler=report["scheduler"], workers=report["workers"],
               tasks=report["tasks"], seconds=report["seconds"], dataset=str(Path(args.dataset)))
    return out
