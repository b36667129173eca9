"""``btfstudio demo``: the headless pipeline writing a report of every stage built so far."""
from __future__ import annotations

import sys

from . import _options as O


def register(sub):
    p = sub.add_parser("demo", help="run the headless pipeline on the built-in material and write a report")
    p.add_argument("--out", default="demo-out", help="report folder (default: demo-out)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--size", type=int, default=64, help="texture size of the built-in material")
    p.add_argument("--quick", action="store_true", help="smallest settings (used by the tests)")
    p.add_argument("--only", action="append", help="run only stages whose name contains this")
    O.add_quiet(p)
    O.add_json(p)
    p.set_defaults(func=run)


def run(args):
    from ..demo import run_demo
    res = run_demo(args.out, seed=args.seed, size=args.size, quick=args.quick, only=args.only,
                   progress=O.progress_for(args, "demo"))
    print(f"report: {res['report']}", file=sys.stderr)
    if res["failed"]:
        print(f"failed stages: {', '.join(res['failed'])}", file=sys.stderr)
    out = {"report": res["report"], "sections": res["sections"], "failed": res["failed"]}
    return out, (1 if res["failed"] else 0)
