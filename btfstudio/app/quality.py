"""The ``--quality`` choice in the panels: a combo box of the measured presets, and the way a panel takes
options from it or from a point clicked on a trade front.

A panel's options come from its options dataclass (``DEFAULTS``, the stage's one definition) and its controls
(``options()``). :func:`quality_combo` lists *custom* and fast / balanced / best, the points the trade bench
measured (``btfstudio/resources/trade/presets.json``; the tooltip gives their figures). A panel that offers it
defines ``quality_target()`` (``"rectify"``, ``"fit plm"``...) and ``set_controls(options)`` (put the options
it has controls for into them) and calls :func:`connect_quality`. Choosing a quality, or a trade point applied
to the panel's target (:meth:`~btfstudio.app.context.AppContext.apply_options`), goes through
:func:`apply_to_panel`: the panel's ``DEFAULTS`` become the class's defaults with those options (so the options
without a control reach the job through ``options()``), and its controls show the rest; *custom* returns to
the class's defaults for the options without a control.
"""
from __future__ import annotations

from .forms import combo_box

__all__ = ["quality_combo", "preset_for", "connect_quality", "quality_tooltip", "apply_to_panel"]


def preset_for(target: str, quality: str):
    """The stored preset entry of ``target`` at ``quality``, or None when none was measured."""
    from ..core.errors import InputError
    from ..core.trade.presets import preset_entry
    try:
        return preset_entry(target, quality)
    except InputError:
        return None


def quality_tooltip(target: str) -> str:
    tips = []
    for q in ("fast", "balanced", "best"):
        e = preset_for(target, q)
        if e is not None:
            figs = ", ".join(f"{k} {v:.4g}" for k, v in e.items() if isinstance(v, (int, float))
                             and not isinstance(v, bool) and k != "bytes")
            tips.append(f"{q}: {e.get('label', '')} ({figs})")
    if not tips:
        return f"no measured presets for {target} (run `btfstudio bench trade --write-presets`)"
    return f"measured points of the trade front of {target} (btfstudio bench trade):\n" + "\n".join(tips)


def quality_combo(target: str):
    """custom / fast / balanced / best."""
    return combo_box([("", "custom"), ("fast", "fast"), ("balanced", "balanced"), ("best", "best")],
                     tooltip=quality_tooltip(target), name="quality_combo")


def apply_to_panel(panel, options: dict) -> None:
    """Make ``panel.DEFAULTS`` the class's defaults with ``options`` and show them in its controls."""
    from ..core.options import resolve
    base = type(panel).DEFAULTS
    panel.DEFAULTS = resolve(type(base), base, **{k: tuple(v) if isinstance(v, list) else v
                                                  for k, v in options.items() if k in base.__dataclass_fields__})
    panel.set_controls(dict(options))


def connect_quality(panel, combo, target_matches) -> None:
    """Wire ``combo`` and the context's ``options_applied`` to the panel; ``target_matches(target) -> bool``
    says which applied targets are the panel's."""
    def chosen(_i):
        q = combo.currentData()
        target = panel.quality_target()
        combo.setToolTip(quality_tooltip(target))
        if not q:
            panel.DEFAULTS = type(panel).DEFAULTS
            return
        e = preset_for(target, q)
        if e is None:
            panel.ctx.log(f"{target}: no measured '{q}' preset (run `btfstudio bench trade --write-presets`)",
                          "warning")
            combo.blockSignals(True)
            combo.setCurrentIndex(0)
            combo.blockSignals(False)
            return
        apply_to_panel(panel, e["options"])

    combo.currentIndexChanged.connect(chosen)

    def applied(target, options):
        if target_matches(target):
            panel.applied_target = target
            combo.blockSignals(True)
            combo.setCurrentIndex(0)
            combo.blockSignals(False)
            apply_to_panel(panel, options)

    panel.ctx.options_applied.connect(applied)
