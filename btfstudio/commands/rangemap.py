"""``btfstudio rangemap DATASET``: normal map, albedo and range map of one view (photometric stereo).

Stores the derived products ``normal_map``, ``albedo`` and ``range_map`` in the dataset (a new version
each run, with provenance) and prints the errors against ground truth when the dataset has one.
"""
from __future__ import annotations

import json

from ..core.errors import InputError


def _angles(s: str):
    try:
        a = [float(x) for x in s.split(",")]
    except ValueError:
        a = []
    if len(a) != 2:
        raise InputError("--view", "θ,φ in degrees (e.g. 0,0)", repr(s))
    return a


def _indices(s: str):
    try:
        return [int(x) for x in s.split(",") if x.strip()]
    except ValueError:
        raise InputError("--lights", "comma-separated light indices (e.g. 0,3,7)", repr(s)) from None


# the integrators of core.integrate.METHODS, named here so that building the CLI does not import numba
# (tests/test_cli_startup.py checks the two agree)
METHODS = ("dct", "fc", "local")


def register(sub):
    from ..cli import add_json_flag
    p = sub.add_parser("rangemap", help="normal, albedo and range map of one view by photometric stereo",
                       description="Photometric stereo on one view's reflectance field, then normal "
                                   "integration; results are stored in the dataset as derived products.")
    p.add_argument("dataset", help="dataset folder")
    p.add_argument("--view", default="0,0", help="view direction θ,φ in degrees (nearest sampled; default 0,0)")
    p.add_argument("--method", choices=METHODS, default="dct",
                   help="integration: dct (Poisson, Neumann; default), fc (Frankot-Chellappa), local (four scans)")
    p.add_argument("--fc-kernel", choices=("spectral", "central"), default="spectral",
                   help="derivative model of --method fc: spectral (iω, default) or central differences")
    p.add_argument("--robust", action="store_true",
                   help="reject shadowed and specular readings per pixel (recommended on real or glossy data)")
    p.add_argument("--sfs", metavar="θ,φ", default=None,
                   help="shape from shading from the single image lit from the nearest light to θ,φ "
                        "(thesis Alg. 2) instead of photometric stereo")
    p.add_argument("--lam", type=float, default=0.5, help="λ of shape from shading (default 0.5)")
    p.add_argument("--lights", default=None, help="light indices to use (default: all written)")
    p.add_argument("--max-theta", type=float, default=None, help="leave out lights beyond this θ (degrees)")
    p.add_argument("--saturation", default="auto",
                   help="readings at or above this are clipped and unused ('auto', 'none' or a number)")
    p.add_argument("--iterations", type=int, default=6, help="robust reweighting passes (default 6)")
    p.add_argument("--mask", default="dataset",
                   help="pixels solved, integrated and compared: 'dataset' (default: the dataset's stored mask, if "
                        "any), 'none' (every pixel) or a mask file (image, non-zero inside, or .npy)")
    p.add_argument("--no-save", action="store_true", help="compute and report only, store nothing")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_json_flag(p)
    p.set_defaults(func=run)


def run(args):
    import warnings

    from ..core.errors import NumericalWarning
    from ..core.progress import terminal_progress
    from ..core.rangemap import range_map_from_dataset
    sat = args.saturation
    if sat not in ("auto", "none"):
        try:
            sat = float(sat)
        except ValueError:
            raise InputError("--saturation", "'auto', 'none' or a number", repr(sat)) from None
    elif sat == "none":
        sat = None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumericalWarning)   # reported in the result instead
        if args.sfs:
            from ..core.rangemap import sfs_from_dataset
            res = sfs_from_dataset(args.dataset, view=_angles(args.view), light=_angles(args.sfs), lam=args.lam,
                                   save=not args.no_save,
                                   progress=terminal_progress("sfs", quiet=args.quiet or args.json))
        else:
            res = range_map_from_dataset(args.dataset, view=_angles(args.view), method=args.method,
                                         robust=args.robust,
                                         lights=_indices(args.lights) if args.lights else None,
                                         max_theta=args.max_theta, save=not args.no_save, saturation=sat,
                                         mask=args.mask,
                                         iterations=args.iterations, fc_kernel=args.fc_kernel,
                                         progress=terminal_progress("rangemap", quiet=args.quiet or args.json))
    out = res.summary()
    out["dataset"] = str(args.dataset)
    if not args.json:
        for k, v in out.items():
            print(f"{k}: {json.dumps(v, default=str) if isinstance(v, (list, dict)) else v}")
    return out
