"""Registry of model kinds for ``btfstudio fit KIND`` and ``btfstudio synth MODEL``.

A model kind is registered with :func:`register_kind` by a module that knows it; ``btfstudio fit``
and ``btfstudio synth`` look kinds up here and never need editing when a kind is added. Modules
named ``kinds`` in the packages listed in :data:`PROVIDER_PACKAGES` are imported on first use
(``btfstudio.core.models.reflectance.kinds`` registers lm, plm and plmc; the MRF models add
``btfstudio.core.models.mrf.kinds`` with car2d, car3d, gmrf). Any other module may also call
:func:`register_kind` before the command runs.

A kind provides

* ``options``: its options dataclass (the model's settings; ``btfstudio fit KIND`` builds its flags from it,
  :mod:`btfstudio.commands._options`), and ``run_options``: a dataclass of how a fit runs (which views, resume,
  kinds per subspace), or None;
* ``fit(dataset_path, options, run, progress) -> dict``: fit, store, return the JSON summary;
* ``load(model_dir) -> object`` with ``render(θl, φl, θv, φv, size=None) -> (H, W, 3)`` linear image
  (and optionally ``info() -> dict``): used by ``btfstudio synth``;
* ``matches(meta) -> bool``: whether a stored model folder's ``meta.json`` content is this kind;
* optionally ``batch_options(options, run) -> (stage, options dict)``: the batch stage (:mod:`btfstudio.batch`)
  and its options for ``btfstudio fit KIND --scheduler``.

Nothing here knows the command line: the kinds' options are plain dataclasses.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Callable

__all__ = ["ModelKind", "register_kind", "get_kind", "model_kinds", "kind_of_meta", "PROVIDER_PACKAGES"]

PROVIDER_PACKAGES = ("btfstudio.core.models.reflectance", "btfstudio.core.models.mrf")


@dataclass
class ModelKind:
    name: str
    help: str
    options: type
    fit: Callable
    load: Callable
    matches: Callable
    run_options: type | None = None
    batch_options: Callable | None = None


_KINDS: dict[str, ModelKind] = {}
_loaded = False


def register_kind(name: str, *, help: str, options: type, fit: Callable, load: Callable,
                  matches: Callable | None = None, run_options: type | None = None,
                  batch_options: Callable | None = None) -> ModelKind:
    """Register (or replace) a model kind."""
    if matches is None:
        def matches(meta, _n=name):
            return meta.get("attrs", {}).get("kind") == _n
    k = ModelKind(name, help, options, fit, load, matches, run_options, batch_options)
    _KINDS[name] = k
    return k


def _load_providers():
    global _loaded
    if _loaded:
        return
    _loaded = True
    for pkg in PROVIDER_PACKAGES:
        try:
            importlib.import_module(f"{pkg}.kinds")
        except ModuleNotFoundError as exc:
            if exc.name not in (f"{pkg}.kinds", pkg):
                raise


def model_kinds() -> list[str]:
    _load_providers()
    return list(_KINDS)


def get_kind(name: str) -> ModelKind:
    from ..errors import InputError
    _load_providers()
    if name not in _KINDS:
        raise InputError("model kind", f"one of {sorted(_KINDS)}", repr(name))
    return _KINDS[name]


def kind_of_meta(meta: dict) -> ModelKind | None:
    _load_providers()
    for k in _KINDS.values():
        try:
            if k.matches(meta):
                return k
        except Exception:
            continue
    return None
