"""One definition per option: for every option of every ``fit`` kind, of ``segment`` and of ``rangemap``, the
command-line default, the panel's initial value and the core function's default are the options dataclass's
field. The test walks every field of every options class:

* CLI: the parser default of the field's flag is the field's default, and ``options_from_args`` of a bare
  invocation gives back ``cls()``; flags built with other defaults give those back (the flags follow the class);
* panel: ``panel.options()`` equals ``cls()``; a panel subclass whose ``DEFAULTS`` has every field changed
  shows those values (so no control keeps a literal of its own);
* rectify (``RectifyParams``, the same way; its core functions take the instance, ``params=RectifyParams()``);
* core: every parameter of the stage functions (and the lower-level ones taking the same option by name)
  that has a default has the field's default, and the stage function's settings come out as ``cls()``.
"""
from __future__ import annotations

import dataclasses
import inspect

import pytest

from btfstudio.core.models.mrf.options import MRFOptions, MRFRunOptions
from btfstudio.core.models.reflectance.options import (LMOptions, PLMCOptions, PLMOptions, ReflectanceRunOptions)
from btfstudio.core.options import cli_fields
from btfstudio.core.rangemap.options import RangeMapOptions
from btfstudio.core.rectify.options import RectifyParams
from btfstudio.core.segment.options import SegmentOptions


def _subparser(argv):
    """The argparse parser of ``btfstudio ARGV...`` (e.g. ['fit', 'plm'])."""
    import argparse

    from btfstudio.cli import build_parser
    p = build_parser()
    for word in argv:
        sub = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
        p = sub.choices[word]
    return p


def _cli_cases():
    from btfstudio.core.models.registry import get_kind, model_kinds
    cases = [(["segment"], SegmentOptions), (["rangemap"], RangeMapOptions), (["rectify"], RectifyParams)]
    for name in model_kinds():
        k = get_kind(name)
        cases.append((["fit", name], k.options))
        cases.append((["fit", name], k.run_options))
    return cases


def _changed(cls):
    """An instance of ``cls`` with every field changed to another valid value."""
    out = {}
    for f in dataclasses.fields(cls):
        d = f.default
        choices = f.metadata.get("choices")
        if choices:
            v = next(c for c in choices if c != d)
        elif isinstance(d, bool):
            v = not d
        elif isinstance(d, int):
            v = d + 3
        elif isinstance(d, float):
            v = round(d * 0.5 + 0.3, 2)       # two decimals, as a spin box shows them
        elif f.name == "clusters":
            v = 7
        elif f.name == "scale":
            v = 2.0
        elif f.name == "saturation":
            v = 0.75
        elif f.name == "view":
            v = (30.0, 90.0)
        elif f.name in ("orders", "lights", "views"):
            v = (2, 4)
        elif f.name == "psis":
            v = (0.9, 1.0)
        elif f.name == "window":
            v = (0, 8, 0, 8)
        elif f.name == "kinds":
            v = ("gmrf", "car2d")
        elif f.name in ("max_theta", "max_size"):
            v = 5 if f.name == "max_size" else 60.0
        elif f.name == "refine_max_iter":
            v = 7
        elif f.name == "n_levels":
            v = 3
        elif f.name == "mask":
            v = "none"
        elif f.name == "ranges":
            v = ((0.0, 90.0), (-100.0, 100.0), (-100.0, 100.0))
        elif f.name in ("segmentation_version", "range_map_version"):
            v = 2
        else:
            raise AssertionError(f"no changed value for {cls.__name__}.{f.name}")
        out[f.name] = v
    return cls(**out)


def test_every_options_field_is_covered_by_the_walk():
    for _, cls in _cli_cases():
        inst = _changed(cls)
        assert all(getattr(inst, f.name) != f.default for f in dataclasses.fields(cls)), cls


@pytest.mark.parametrize("argv,cls", _cli_cases(), ids=lambda x: x.__name__ if isinstance(x, type) else "-".join(x))
def test_cli_defaults_are_the_dataclass_fields(argv, cls):
    from btfstudio.commands import _options as O
    p = _subparser(argv)
    for f in cli_fields(cls):
        assert p.get_default(f.name) == getattr(cls(), f.name), f"{' '.join(argv)} {O.flag_of(f)}"
    args = p.parse_args(["DATASET"] + (["--out", "OUT"] if argv == ["rectify"] else []))
    assert O.options_from_args(cls, args) == cls()


@pytest.mark.parametrize("cls", [SegmentOptions, RangeMapOptions, LMOptions, PLMOptions, PLMCOptions, MRFOptions,
                                 ReflectanceRunOptions, MRFRunOptions, RectifyParams], ids=lambda c: c.__name__)
def test_cli_flags_follow_the_class(cls):
    """Flags built from another instance default to its values; given on the command line they are read back."""
    import argparse

    from btfstudio.commands import _options as O
    changed = _changed(cls)
    p = argparse.ArgumentParser()
    O.add_options(p, cls, defaults=changed)
    got = O.options_from_args(cls, p.parse_args([]), defaults=changed)
    assert got == changed
    # the same values typed on the command line
    argv = []
    for f in cli_fields(cls):
        v = getattr(changed, f.name)
        if isinstance(f.default, bool):
            if v != f.default:
                argv.append(O.flag_of(f))
        else:
            argv += [O.flag_of(f), ",".join(str(x) for x in v) if isinstance(v, tuple) else str(v)]
    p2 = argparse.ArgumentParser()
    O.add_options(p2, cls)
    typed = O.options_from_args(cls, p2.parse_args(argv))
    for f in cli_fields(cls):
        assert getattr(typed, f.name) == getattr(changed, f.name), f.name


def _stage_functions():
    """(options class, [(function, {parameter: field it stands for, or None: not that option})])."""
    from btfstudio.core.models.mrf import model as mrf_model, subspace
    from btfstudio.core.models.reflectance import fitting
    from btfstudio.core.rangemap import integrate, photometric, sfs, workflow as rw
    from btfstudio.core.segment import clustering, features, workflow as sw
    array_scale = {"scale": None}   # the array-level feature functions take a number (1 = none); 'auto' is the step's
    return [
        (SegmentOptions, [(sw.segment_dataset, {}), (sw.segment_path, {}), (sw.segment, {}),
                          (features.dataset_features, {}), (features.features_from_fields, array_scale),
                          (features.lab_cumulative_histograms, array_scale), (clustering.kmeans, {}),
                          (clustering.split_clustering, {}), (clustering.pca_dimensionality, {})]),
        (RangeMapOptions, [(rw.range_map_from_dataset, {}), (rw.estimate_range_map, {}),
                           (rw.sfs_from_dataset, {"max_iter": "sfs_max_iter"}), (rw.compare_methods, {}),
                           (photometric.photometric_stereo, {}), (sfs.shape_from_shading, {"max_iter": "sfs_max_iter"}),
                           (integrate.integrate, {})]),
        (MRFOptions, [(mrf_model.fit_btf_model, {}), (subspace.fit_subspace, {})]),
        (PLMCOptions, [(fitting.fit_model, {}), (fitting.settings_for, {}), (fitting.fit_model_path, {})]),
    ]


@pytest.mark.parametrize("cls,functions", _stage_functions(), ids=lambda x: x.__name__ if isinstance(x, type) else None)
def test_core_function_defaults_are_the_dataclass_fields(cls, functions):
    d = cls()
    names = {f.name for f in dataclasses.fields(cls)}
    checked = 0
    for fn, aliases in functions:
        for p in inspect.signature(fn).parameters.values():
            name = aliases.get(p.name, p.name)
            if name in names and p.default is not inspect.Parameter.empty and p.default is not None:
                assert p.default == getattr(d, name), f"{fn.__module__}.{fn.__name__}({p.name}={p.default!r})"
                checked += 1
    assert checked >= 3 or cls is PLMCOptions     # the reflectance stage functions take only options=


def test_core_stage_settings_are_the_dataclass_defaults():
    from btfstudio.core.models.reflectance.fitting import settings_for
    from btfstudio.core.options import as_dict
    for kind, cls in (("lm", LMOptions), ("plm", PLMOptions), ("plmc", PLMCOptions)):
        assert settings_for(kind) == as_dict(cls())
        assert settings_for(kind, _changed(cls)) == as_dict(_changed(cls))
    from btfstudio.core.options import resolve
    assert resolve(SegmentOptions) == SegmentOptions() and resolve(MRFOptions, seed=5).seed == 5


# ----------------------------------------------------------------------------- panels
def _panel(qtbot, ctx, module, name, defaults=None):
    import importlib
    cls = getattr(importlib.import_module(f"btfstudio.app.panels.{module}"), name)
    if defaults is not None:
        cls = type(f"Changed{name}", (cls,), {"DEFAULTS": defaults})
    p = cls(ctx)
    qtbot.addWidget(p)
    return p


PANELS = [("segmentation", "SegmentationPanel", SegmentOptions, None),
          ("rangemap", "RangeMapPanel", RangeMapOptions, None),
          ("models_mrf", "ModelsMRFPanel", MRFOptions, None),
          ("models_reflectance", "ModelsReflectancePanel", PLMCOptions, "plmc"),
          ("models_reflectance", "ModelsReflectancePanel", PLMOptions, "plm"),
          ("models_reflectance", "ModelsReflectancePanel", LMOptions, "lm"),
          ("rectify", "RectifyPanel", RectifyParams, None)]


def _panel_options(p, kind):
    return p.options(kind) if kind else p.options()


@pytest.mark.gui
@pytest.mark.parametrize("module,name,cls,kind", PANELS, ids=lambda x: x if isinstance(x, str) else None)
def test_panel_initial_values_are_the_dataclass_fields(qtbot, ctx, tiny_dataset, module, name, cls, kind):
    ctx.open_dataset(tiny_dataset)
    p = _panel(qtbot, ctx, module, name)
    got = _panel_options(p, kind)
    if cls is RangeMapOptions:      # the panel names the view and lights by index (all checked at first)
        got = dataclasses.replace(got, view=cls().view, lights=None)
    assert got == cls()


@pytest.mark.gui
@pytest.mark.parametrize("module,name,cls,kind", PANELS, ids=lambda x: x if isinstance(x, str) else None)
def test_panel_controls_start_from_DEFAULTS(qtbot, ctx, tiny_dataset, module, name, cls, kind):
    """Every field changed in the panel's DEFAULTS comes out of its options(): shown controls start from it,
    the others are passed through."""
    ctx.open_dataset(tiny_dataset)
    big = _changed(PLMCOptions if name == "ModelsReflectancePanel" else cls)
    if cls is SegmentOptions:
        big = dataclasses.replace(big, clusters=7)
    p = _panel(qtbot, ctx, module, name, defaults=big)
    got = _panel_options(p, kind)
    want = cls(**{f.name: getattr(big, f.name) for f in dataclasses.fields(cls)})
    if cls is RangeMapOptions:
        got = dataclasses.replace(got, view=want.view, lights=want.lights)
        assert p.theta_spin.value() == pytest.approx(want.max_theta)
    assert got == want
