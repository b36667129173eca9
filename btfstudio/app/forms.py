"""Form helpers for the panels: spin boxes, combo boxes and label/widget rows, built in one call.

A panel's parameter rows are all alike (a label, then a spin box with its range, initial value and
tooltip); these helpers build them so that a panel says only what differs::

    self.bins_spin = add_row(top, "Bins", spin_box(8, 1024, SegmentOptions.bins))
    self.method_combo = add_row(grid, "Integration", combo_box([("dct", "dct: Poisson"), ("fc", "fc")]))

:func:`add_row` knows the three layouts the panels use: in a :class:`QFormLayout` the pair is one row, in a
:class:`QGridLayout` the label goes to column ``col`` and the widget to ``col + 1`` of ``row`` (default: the
next free row), in a box layout (:class:`QHBoxLayout`, :class:`QVBoxLayout`) the label and then the widget
are appended.
"""
from __future__ import annotations

from PySide6.QtWidgets import (QBoxLayout, QComboBox, QDoubleSpinBox, QFormLayout, QGridLayout, QLabel, QLineEdit,
                               QPushButton, QSpinBox, QVBoxLayout, QWidget)

__all__ = ["spin_box", "combo_box", "add_row", "path_row", "column", "SEED_MAX"]

#: Largest seed a seed spin box offers.
SEED_MAX = 2 ** 31 - 1


def spin_box(lo, hi, value=None, *, tooltip: str = "", suffix: str = "", prefix: str = "", step=None,
             decimals: int | None = None, special: str = "", wrapping: bool = False, name: str = ""):
    """A :class:`QSpinBox` (or :class:`QDoubleSpinBox` when any of ``lo``, ``hi``, ``value``, ``step`` is a
    float or ``decimals`` is given) with its range, initial value (default ``lo``) and decorations.

    ``special`` is the text shown at the minimum (Qt's special-value text)."""
    floating = decimals is not None or any(isinstance(x, float) for x in (lo, hi, value, step))
    w = QDoubleSpinBox() if floating else QSpinBox()
    if decimals is not None:
        w.setDecimals(int(decimals))
    w.setRange(lo, hi)
    if step is not None:
        w.setSingleStep(step)
    w.setValue(lo if value is None else value)
    for setter, v in ((w.setToolTip, tooltip), (w.setSuffix, suffix), (w.setPrefix, prefix),
                      (w.setSpecialValueText, special), (w.setObjectName, name)):
        if v:
            setter(v)
    if wrapping:
        w.setWrapping(True)
    return w


def combo_box(items, current=None, *, tooltip: str = "", editable: bool = False, name: str = "") -> QComboBox:
    """A :class:`QComboBox` of ``items``: (data, label) pairs, or plain strings (the label is the data).

    ``current`` selects the item whose data equals it (default: the first)."""
    w = QComboBox()
    w.setEditable(editable)
    for it in items:
        data, label = (it, str(it)) if isinstance(it, str) else it
        w.addItem(label, data)
    if current is not None:
        i = w.findData(current)
        if i >= 0:
            w.setCurrentIndex(i)
    if tooltip:
        w.setToolTip(tooltip)
    if name:
        w.setObjectName(name)
    return w


def add_row(layout, label, widget, *, tooltip: str = "", row: int | None = None, col: int = 0, span: int = 1):
    """Add ``label`` (text or a widget) and ``widget`` as one row of ``layout``; returns ``widget``.

    ``tooltip`` (when given) goes to the widget. ``row``, ``col`` and ``span`` (the widget's column
    span) apply to a :class:`QGridLayout`."""
    if tooltip:
        widget.setToolTip(tooltip)
    lab = QLabel(label) if isinstance(label, str) else label
    if isinstance(layout, QFormLayout):
        layout.addRow(lab, widget)
    elif isinstance(layout, QGridLayout):
        r = layout.rowCount() if row is None else row
        if row is None and layout.count() == 0:
            r = 0
        layout.addWidget(lab, r, col)
        layout.addWidget(widget, r, col + 1, 1, span)
    elif isinstance(layout, QBoxLayout):
        layout.addWidget(lab)
        layout.addWidget(widget)
    else:
        raise TypeError(f"add_row: a form, grid or box layout, not {type(layout).__name__}")
    return widget


def path_row(grid: QGridLayout, row: int, label: str, text: str = "", *, placeholder: str = "",
             on_browse=None, button: str = "Browse…") -> QLineEdit:
    """A path row of ``grid``: ``label`` | a line edit holding ``text`` | a Browse button calling ``on_browse``."""
    edit = QLineEdit(text)
    if placeholder:
        edit.setPlaceholderText(placeholder)
    b = QPushButton(button)
    if on_browse is not None:
        b.clicked.connect(on_browse)
    grid.addWidget(QLabel(label), row, 0)
    grid.addWidget(edit, row, 1)
    grid.addWidget(b, row, 2)
    edit.browse_button = b
    return edit


def column(title: str | None = None) -> tuple[QWidget, QVBoxLayout]:
    """A widget with a margin-less vertical layout (a panel's column), optionally headed by a ``title`` label."""
    w = QWidget()
    lay = QVBoxLayout(w)
    lay.setContentsMargins(0, 0, 0, 0)
    if title is not None:
        lay.addWidget(QLabel(title))
    return w, lay
