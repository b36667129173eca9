"""``btfstudio info PATH``: what a dataset, capture session, model or exchange-format source (UTIA folder,
UBO2003 zip, UBO2014 ``.btf``, photometric-stereo folder, before it is imported) holds."""
from __future__ import annotations

import json
from pathlib import Path

from ..core.errors import InputError
from . import _options as O


def register(sub):
    p = sub.add_parser("info", help="describe a dataset, capture session, model, or a UTIA/UBO2003/UBO2014/"
                                    "photometric-stereo source before import")
    p.add_argument("path")
    O.add_json(p)
    p.set_defaults(func=run)


def describe(path) -> dict:
    from ..core import store
    path = Path(path)
    if store.is_dataset(path):
        with store.open_dataset(path) as ds:
            return ds.info()
    for pred, fn in describers():
        if pred(path):
            return fn(path)
    from ..core import formats
    kind = formats.detect(path)
    if kind is not None:
        return formats.describe(path, kind)
    raise InputError(path, "a BTF Studio dataset, capture session or model, or a UTIA folder, UBO2003 zip, "
                     "UBO2014 .btf file or photometric-stereo folder (DiLiGenT, Seitz, CSV)", "none of these" if path.exists() else "no such file or folder")


def describers() -> list:
    """The (predicate, describe) pairs of the folder kinds besides datasets, tried in this order: capture
    sessions, then stored models. Listed here, explicitly: no module registers itself by being imported."""
    from ..core.models.describe import describe_model, is_model_folder
    from ..core.rectify.session import describe_session, is_session
    return [(is_session, describe_session), (is_model_folder, describe_model)]


def run(args):
    info = describe(args.path)
    if not args.json:
        for k, v in info.items():
            print(f"{k}: {json.dumps(v, default=str) if isinstance(v, (list, dict)) else v}")
    return info
