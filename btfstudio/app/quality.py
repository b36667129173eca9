"""The ``--quality`` choice in the panels: a combo box of the measured presets, and the way a panel takes
options from it or from a point clicked on a trade front.

:func:`quality_combo` lists *custom* (the panel's own controls) and fast / balanced / best, the points the
trade bench measured (``btfstudio/resources/trade/presets.json``; the tooltip gives their figures). A panel
that offers it defines ``quality_target()`` (``"rectify"``, ``"fit plm"``...) and
``apply_options(options, target=None)`` (set the controls it has, keep the other options for its job) and
calls :func:`connect_quality`: choosing a quality applies its options, and so does a trade point applied to
the panel's target through :meth:`~btfstudio.app.context.AppContext.apply_options`.
"""
from __future__ import annotations

from .forms import combo_box

__all__ = ["quality_combo", "preset_for", "connect_quality", "quality_tooltip"]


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
    w = combo_box([("", "custom"), ("fast", "fast"), ("balanced", "balanced"), ("best", "best")],
                  tooltip=quality_tooltip(target), name="quality_combo")
    return w


def connect_quality(panel, combo, target_matches) -> None:
    """Wire ``combo`` and the context's ``options_applied`` to ``panel.apply_options``;
    ``target_matches(target) -> bool`` says which applied targets are the panel's."""
    def chosen(_i):
        q = combo.currentData()
        target = panel.quality_target()
        combo.setToolTip(quality_tooltip(target))
        if not q:
            panel.trade_extra = {}
            return
        e = preset_for(target, q)
        if e is None:
            panel.ctx.log(f"{target}: no measured '{q}' preset (run `btfstudio bench trade --write-presets`)",
                          "warning")
            combo.blockSignals(True)
            combo.setCurrentIndex(0)
            combo.blockSignals(False)
            return
        panel.apply_options(dict(e["options"]), target=target)

    combo.currentIndexChanged.connect(chosen)

    def applied(target, options):
        if target_matches(target):
            combo.blockSignals(True)
            combo.setCurrentIndex(0)
            combo.blockSignals(False)
            panel.apply_options(dict(options), target=target)

    panel.ctx.options_applied.connect(applied)
