"""``btfstudio synth MODEL --view θ,φ --light θ,φ --size N --out PNG``: an image from a fitted model.

MODEL is a model folder (``DATASET/derived/model-KIND/NNN``), a product folder (latest version) or
a dataset folder (its latest model; ``--kind`` picks one). The kind is read from the model's
``meta.json`` and dispatched through :mod:`btfstudio.core.models.registry`. The output's suffix says
what is written: ``.png`` 8-bit sRGB, ``.npy`` linear float32, ``.exr`` linear float32 OpenEXR (the same
values as the ``.npy``).
"""
from __future__ import annotations

import json
from pathlib import Path

from ..core.errors import InputError
from . import _options as O


def register(sub):
    p = sub.add_parser("synth", help="synthesise an image from a fitted model for any direction and size")
    p.add_argument("model", help="model folder, model product folder or dataset folder")
    p.add_argument("--kind", default=None, help="model kind to use when MODEL is a dataset")
    p.add_argument("--view", required=True, help="view direction θ,φ in degrees")
    p.add_argument("--light", required=True, help="light direction θ,φ in degrees")
    p.add_argument("--size", type=int, default=None, help="output size N (N×N; default: the model's size)")
    p.add_argument("--tiles", type=int, default=4, help="tiles for enlargement (1-10)")
    p.add_argument("--seed", type=int, default=0, help="seed of the tile arrangement")
    p.add_argument("--exposure", type=float, default=1.0, help="exposure of the 8-bit sRGB PNG")
    p.add_argument("--gpu", action="store_true",
                   help="render reflectance models (lm, plm, plmc) with OpenGL (shaders/plm.*; a headless EGL "
                        "context where there is no display)")
    p.add_argument("--out", required=True, help="output PNG (8-bit sRGB), .npy or .exr (linear float32)")
    O.add_json(p)
    p.set_defaults(func=run)


def model_dir_and_kind(path, kind=None):
    from ..core.models.registry import kind_of_meta
    from ..core.models.reflectance.model import find_model_dir
    d = find_model_dir(path, kind)
    try:
        meta = json.loads((Path(d) / "meta.json").read_text())
    except (OSError, ValueError) as exc:
        raise InputError(Path(d) / "meta.json", "a model metadata file", f"unreadable ({exc})") from exc
    k = kind_of_meta(meta)
    if k is None:
        raise InputError(d, "a model of a registered kind", f"kind {meta.get('attrs', {}).get('kind')!r}")
    return d, k


def run(args):
    import numpy as np
    from ..core import atomic, imageio
    tv, pv = O.angles(args.view, "--view")
    tl, pl = O.angles(args.light, "--light")
    d, k = model_dir_and_kind(args.model, args.kind)
    model = k.load(d)
    if getattr(args, "gpu", False):
        if k.name not in ("lm", "plm", "plmc"):
            raise InputError("--gpu", "a reflectance model (lm, plm or plmc)", f"a {k.name} model")
        from ..render.reflectance import GLModel
        from ..core.models.reflectance.synth import synthesize
        g = GLModel(model.model)
        try:
            img = synthesize(g, tl, pl, tv, pv, size=args.size, tiles=args.tiles, seed=args.seed)
        finally:
            g.renderer.release()
    else:
        img = model.render(tl, pl, tv, pv, size=args.size, tiles=args.tiles, seed=args.seed)
    out = Path(args.out)
    img = np.asarray(img, np.float32)
    if out.suffix.lower() == ".npy":
        atomic.write_npy(out, img)
    elif out.suffix.lower() == ".exr":
        from ..core.formats.exr import write_exr
        write_exr(out, img, half=False)          # float32: the values of the .npy, exactly
    else:
        imageio.write_png_srgb(out, img, exposure=args.exposure)
    res = {"out": str(out), "model": str(d), "kind": k.name, "height": int(img.shape[0]),
           "width": int(img.shape[1]), "view": [tv, pv], "light": [tl, pl], "gpu": bool(getattr(args, "gpu", False)),
           "mean": float(np.mean(img))}
    if not args.json:
        print(f"wrote {out} ({img.shape[1]}x{img.shape[0]}) from {k.name} model {d}")
    return res
