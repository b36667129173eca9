"""``btfstudio fit KIND DATASET``: fit a BTF model of any registered kind (lm, plm, plmc, ...).

Kinds come from :mod:`btfstudio.core.models.registry`; a new kind registers itself there and
appears here without any edit to this file.
"""
from __future__ import annotations


#: the kinds with measured --quality presets (btfstudio bench trade)
QUALITY_KINDS = ("lm", "plm", "plmc")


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
        if name in QUALITY_KINDS:
            from ._quality import add_quality
            add_quality(kp, f"fit {name}")
        kp.set_defaults(func=_runner(name))


def _runner(name):
    def run(args):
        from ..core.models.registry import get_kind
        quality = None
        if name in QUALITY_KINDS:
            from ._quality import apply_quality
            quality = apply_quality(args, f"fit {name}")
        result = get_kind(name).fit(args.dataset, args)
        if quality:
            result["quality"] = quality
        if not args.json:
            for key, v in result.items():
                if isinstance(v, list) and len(v) > 8:
                    v = f"[{len(v)} values]"
                print(f"{key}: {v}")
        return result
    return run
