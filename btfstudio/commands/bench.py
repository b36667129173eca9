"""``btfstudio bench STAGE --json``: measure a stage against its baseline in the same run.

Each stage is a module in :mod:`btfstudio.benches` defining ``STAGE`` (the name), ``HELP``,
``add_arguments(parser)`` and ``run(args) -> dict`` (the figures its issue names, with ``baseline`` and
``speedup``); :func:`btfstudio.benches._common.measure` adds the load average at start and end and the CPU
count, the vocabulary every bench shares (:mod:`btfstudio.benches._common`).
"""
from __future__ import annotations

import json


def register(sub):
    from ..cli import _discover
    from ._options import add_json
    p = sub.add_parser("bench", help="benchmark a stage against its baseline")
    stages = p.add_subparsers(dest="stage", metavar="STAGE", required=True)
    for mod in _discover("btfstudio.benches"):
        if hasattr(mod, "STAGE"):
            sp = stages.add_parser(mod.STAGE, help=getattr(mod, "HELP", ""))
            add_json(sp)
            if hasattr(mod, "add_arguments"):
                mod.add_arguments(sp)
            sp.set_defaults(func=_runner(mod))


def _runner(mod):
    def run(args):
        from ..benches._common import measure
        result = measure(mod.run, args)
        if not args.json:
            for k, v in result.items():
                print(f"{k}: {json.dumps(v, default=str)}")
        return result
    return run
