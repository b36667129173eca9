"""Registers the probabilistic model kinds car2d, car3d and gmrf with :mod:`btfstudio.core.models.registry`."""
from __future__ import annotations

from ..registry import register_kind

_HELP = {"car2d": "probabilistic BTF model: K-L + pyramid + 2D causal auto-regressive models (thesis 7.3.6)",
         "car3d": "probabilistic BTF model: pyramid + 3D causal auto-regressive models (thesis 7.3.5)",
         "gmrf": "probabilistic BTF model: K-L + pyramid + toroidal Gaussian-Markov random fields (7.3.7)"}


def _add_arguments(kind):
    def add(p):
        p.add_argument("--levels", type=int, default=3, help="Gaussian-Laplacian pyramid levels (default 3)")
        p.add_argument("--orders", default="1,2,3",
                       help="candidate causal neighbourhood orders for CAR (default 1,2,3; order 3 = 6 pixels)")
        p.add_argument("--psis", default="1.0", help="candidate forgetting factors for CAR (default 1.0)")
        p.add_argument("--gmrf-radius", type=int, default=3, help="GMRF candidate lag radius (default 3)")
        p.add_argument("--kinds", default=None,
                       help=f"comma-separated kind per subspace, overriding {kind} (e.g. car2d,gmrf,car2d)")
        p.add_argument("--relight", default="bump", choices=["bump", "displacement", "none"],
                       help="range-map filter used at synthesis (default bump)")
        p.add_argument("--range-tile", type=int, default=64, help="stored range-map tile size (default 64)")
        p.add_argument("--seed", type=int, default=0)
        p.add_argument("--quiet", action="store_true", help="no progress bar")
    return add


def _parse(args, kind):
    from ...errors import InputError
    try:
        orders = tuple(int(x) for x in str(args.orders).split(",") if x.strip())
        psis = tuple(float(x) for x in str(args.psis).split(",") if x.strip())
    except ValueError:
        raise InputError("--orders/--psis", "comma-separated numbers", f"{args.orders!r} / {args.psis!r}") from None
    kinds = [k.strip() for k in args.kinds.split(",")] if getattr(args, "kinds", None) else kind
    return orders, psis, kinds


def _batch_options(kind):
    def batch_options(args):
        orders, psis, kinds = _parse(args, kind)
        opts = {"kind": kind, "n_levels": args.levels, "orders": list(orders), "psis": list(psis),
                "gmrf_radius": args.gmrf_radius, "range_tile": args.range_tile, "relight": args.relight,
                "seed": args.seed}
        if not isinstance(kinds, str):
            opts["kinds"] = kinds
        return "mrf", opts
    return batch_options


def _fit(kind):
    def fit(dataset_path, args, progress=None):
        from ...progress import terminal_progress
        from .model import fit_btf_model
        orders, psis, kinds = _parse(args, kind)
        if progress is None:
            progress = terminal_progress(f"fit {kind}", quiet=getattr(args, "quiet", False))
        m = fit_btf_model(dataset_path, kinds, n_levels=args.levels, orders=orders, psis=psis,
                          gmrf_radius=args.gmrf_radius, range_tile=args.range_tile, relight=args.relight,
                          seed=args.seed, progress=progress)
        out = m.info()
        out["model"] = str(m.path)
        out["path"] = str(m.path)
        return out
    return fit


def _load(model_dir):
    from .model import load_btf_model
    return load_btf_model(model_dir)


def _matches(meta):
    a = meta.get("attrs", {})
    return "kinds" in a and a.get("kind") in ("car2d", "car3d", "gmrf", "mrf")


for _k in ("car2d", "car3d", "gmrf"):
    register_kind(_k, help=_HELP[_k], add_arguments=_add_arguments(_k), fit=_fit(_k), load=_load, matches=_matches,
                  batch_options=_batch_options(_k))
