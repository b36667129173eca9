"""Registers the reflectance model kinds lm, plm and plmc with :mod:`btfstudio.core.models.registry`."""
from __future__ import annotations


from ..registry import register_kind
from .choices import DOMAINS, MAPPINGS

_HELP = {"lm": "one-lobe Lafortune model per reflectance field (thesis eq. 8.11)",
         "plm": "polynomial extension of the one-lobe Lafortune model (eqs 8.12-8.13)",
         "plmc": "clustered PLM: index images + cluster lobes + mappings (8.2.4)"}


def _add_arguments(kind):
    def add(p):
        p.add_argument("--views", default=None,
                       help="comma-separated view indices to model (default: all reflectance fields)")
        p.add_argument("--seed", type=int, default=0, help="seed of every random step")
        p.add_argument("--white", type=float, default=1.0,
                       help="value encoded as 8-bit 255 for the mappings and the MAE (default 1)")
        p.add_argument("--start", dest="start_mode", default=None,
                       choices=["fixed", "median", "peak", "peak+median"],
                       help="LM start strategy (default peak+median; 'median' is the thesis's two stages)")
        p.add_argument("--init-sample", type=int, default=None, help="stage-1 fits per channel (default 4096)")
        p.add_argument("--max-iter", type=int, default=None, help="LM iteration budget per fit (default 40)")
        p.add_argument("--tol", type=float, default=None, help="relative cost decrease for early exit (1e-6)")
        p.add_argument("--saturation", type=float, default=None,
                       help="values >= this are clipped samples (one-sided residual); default none")
        if kind in ("plm", "plmc"):
            p.add_argument("--degree", type=int, default=None, help="mapping polynomial degree n_p (default 5)")
            p.add_argument("--mapping", default=None, choices=MAPPINGS,
                           help="mapping fit: Alg. 4 histogram matching (thesis), per-pixel regression, or best (default: "
                                "both, the lower-error one per image and channel)")
            p.add_argument("--no-identity-guard", dest="keep_identity", action="store_false", default=None,
                           help="keep fitted mappings even where they raise the image's MAE")
            p.add_argument("--refine", type=int, default=None,
                           help="rounds of joint lobe/mapping refinement (default 3; 0 = the thesis's two steps)")
            p.add_argument("--refine-domain", dest="refine_domain", default=None,
                           choices=DOMAINS,
                           help="how the refinement refits lobes: plain least squares (linear), on the 8-bit codes "
                                "(encoded: L2, encoded-l1: reweighted L1), or both per pixel (default both)")
        if kind == "plmc":
            p.add_argument("--clusters", type=int, default=None, help="clusters per reflectance field (256)")
            p.add_argument("--subset", dest="n_subset", type=int, default=None,
                           help="images chosen by Jeffrey divergence for the features (10)")
            p.add_argument("--index-mode", default=None, choices=["rgb", "channel"],
                           help="one index per pixel (rgb, default) or per pixel and channel (thesis)")
            p.add_argument("--features", default=None, choices=["subset", "pca"],
                           help="clustering features: Alg. 5 image subset (thesis, default) or PCA of all images")
            p.add_argument("--table-dtype", default=None, choices=["float16", "float32"],
                           help="dtype of the cluster tables and mappings (float16)")
            p.add_argument("--no-reassign", dest="reassign", action="store_false", default=None,
                           help="refinement keeps the K-means clusters (default: pixels move to the nearest "
                                "modelled cluster)")
        p.add_argument("--mask", default="dataset",
                       help="pixels fitted: 'dataset' (default: the dataset's stored mask, if any), 'none' or a "
                            "mask file (image, non-zero inside, or .npy); outside, the model is zero and the MAE "
                            "is computed inside only")
        p.add_argument("--no-resume", action="store_true", help="discard a checkpoint of an interrupted run")
        p.add_argument("--quiet", action="store_true", help="no progress bar")
    return add


def _options(args):
    """(views or None, fit options) from the parsed ``btfstudio fit`` arguments."""
    from ...errors import InputError
    views = None
    if getattr(args, "views", None):
        try:
            views = [int(x) for x in str(args.views).split(",") if x.strip()]
        except ValueError:
            raise InputError("--views", "comma-separated integers", repr(args.views)) from None
    opts = {}
    for k in ("start_mode", "init_sample", "max_iter", "tol", "degree", "clusters", "n_subset",
              "index_mode", "table_dtype", "features", "mapping", "keep_identity", "refine", "reassign",
              "refine_domain"):
        v = getattr(args, k, None)
        if v is not None:
            opts[k] = v
    if getattr(args, "saturation", None) is not None:
        opts["saturation"] = args.saturation
    opts["seed"] = args.seed
    opts["white"] = args.white
    return views, opts


def _batch_options(kind):
    def batch_options(args):
        from ...errors import InputError
        from .fitting import settings_for
        views, opts = _options(args)
        if views is not None:
            raise InputError("--views", "all views with --scheduler (batch fits model every reflectance field)",
                             repr(args.views))
        return kind, dict(settings_for(kind, **opts), mask=getattr(args, "mask", "dataset"))
    return batch_options


def _fit(kind):
    def fit(dataset_path, args, progress=None):
        from ...progress import terminal_progress
        from ...store import open_dataset
        from .fitting import fit_model
        views, opts = _options(args)
        if progress is None:
            progress = terminal_progress(f"fit {kind}", quiet=getattr(args, "quiet", False))
        with open_dataset(dataset_path, "a") as ds:
            r = fit_model(ds, kind, views=views, progress=progress, resume=not getattr(args, "no_resume", False),
                          mask=getattr(args, "mask", "dataset"), **opts)
        r.pop("model", None)
        r.pop("mae_images", None)
        return r
    return fit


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
    register_kind(_k, help=_HELP[_k], add_arguments=_add_arguments(_k), fit=_fit(_k), load=_load,
                  batch_options=_batch_options(_k))
