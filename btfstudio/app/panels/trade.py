"""The Trade panel: what each knob buys, as measured fronts (issue "The speed/accuracy trade, measured").

* **Source**: the sweeps stored in the current dataset (``trade-<stage>`` products, written by a sweep of this
  dataset or by ``btfstudio bench trade``), or a results folder of the bench (``points.jsonl``, e.g.
  ``docs/trade``).
* **Plot** (pyqtgraph, log–log): every setting of the chosen stage, coloured by group (codec, method), against
  the chosen objective pair (wall time or stored bytes vs an error); the non-dominated front in red, its knee
  ringed. Hovering a point shows its settings and figures; clicking it applies its settings to the panel of its
  target (Rectify, Range maps, Segment, Models: reflectance) through the context
  (:meth:`~btfstudio.app.context.AppContext.apply_options`).
* **Sweep this dataset** runs :func:`btfstudio.core.trade.sweep_dataset_path` in a background job (progress,
  cancel; an interrupted sweep resumes), the same core function as ``btfstudio bench trade``.
"""
from __future__ import annotations

import math

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Qt
from PySide6.QtWidgets import (QCheckBox, QFileDialog, QHBoxLayout, QLabel, QPushButton, QSizePolicy, QVBoxLayout)

from ...core.errors import BTFStudioError
from ...core.trade.front import finite_number, knee, pareto_front
from ..forms import add_row, combo_box
from .base import Panel

PALETTE = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75),
           (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207)]


class TradePanel(Panel):
    """Measured speed/accuracy fronts; click a point to use its settings."""

    TITLE = "Trade"
    ORDER = 80
    DESCRIPTION = "Speed, size and accuracy of every setting, measured: fronts, and click a point to use it"

    def __init__(self, ctx, parent=None):
        super().__init__(ctx, parent)
        self.ds = None
        self.points: dict = {}            # stage -> points
        self.source = "dataset"
        self.shown: list = []              # the points plotted, in spot order
        self.front: list = []
        self.hovered: dict | None = None
        self._build()
        self.follow_dataset()

    # ------------------------------------------------------------------ layout
    def _build(self) -> None:
        from ...core.trade import stage_names
        top = QHBoxLayout()
        self.source_combo = add_row(top, "Source", combo_box([("dataset", "this dataset's sweeps"),
                                                              ("file", "bench results…")]))
        self.source_combo.currentIndexChanged.connect(self._on_source)
        self.stage_combo = add_row(top, "Stage", combo_box(stage_names()))
        self.stage_combo.currentIndexChanged.connect(lambda _i: self._stage_changed())
        self.axes_combo = add_row(top, "Axes", combo_box([]))
        self.axes_combo.currentIndexChanged.connect(lambda _i: self.replot())
        self.preset_combo = add_row(top, "Preset", combo_box([("", "mean over presets")]))
        self.preset_combo.currentIndexChanged.connect(lambda _i: self.replot())
        top.addStretch(1)

        run = QHBoxLayout()
        self.quick_check = QCheckBox("quick grid")
        self.quick_check.setChecked(True)
        run.addWidget(self.quick_check)
        self.sweep_button = QPushButton("Sweep this dataset")
        self.sweep_button.setObjectName("sweep_button")
        self.sweep_button.setToolTip("measure the chosen stage's grid on the current dataset (resumable; stored as "
                                     "the derived product trade-<stage>)")
        self.sweep_button.clicked.connect(lambda: self.run_sweep())
        run.addWidget(self.sweep_button)
        self.status_label = QLabel("open a dataset, or choose bench results")
        self.status_label.setWordWrap(True)
        run.addWidget(self.status_label, 1)

        pg.setConfigOptions(antialias=True, background="w", foreground="k")
        self.plot = pg.PlotWidget()
        self.plot.setObjectName("trade_plot")
        self.plot.showGrid(x=True, y=True, alpha=0.25)
        for ax in ("bottom", "left"):
            self.plot.getAxis(ax).setLogMode(True)
            self.plot.getAxis(ax).enableAutoSIPrefix(False)
        self.plot.addLegend(offset=(-10, 10))
        self.scatters: list = []
        self.front_curve = pg.PlotCurveItem(pen=pg.mkPen((200, 0, 0), width=2))
        self.plot.addItem(self.front_curve)
        self.knee_item = pg.ScatterPlotItem(size=20, pen=pg.mkPen((200, 0, 0), width=2), brush=None)
        self.plot.addItem(self.knee_item)
        self.plot.setMinimumHeight(240)
        self.plot.setSizePolicy(QSizePolicy.Expanding, QSizePolicy.Expanding)

        self.info_label = QLabel("hover a point for its settings; click it to use them")
        self.info_label.setObjectName("info_label")
        self.info_label.setWordWrap(True)
        self.info_label.setTextInteractionFlags(Qt.TextSelectableByMouse)
        self.info_label.setMinimumHeight(84)
        self.info_label.setAlignment(Qt.AlignTop | Qt.AlignLeft)

        lay = QVBoxLayout(self)
        lay.addLayout(top)
        lay.addLayout(run)
        lay.addWidget(self.job_bar())
        lay.addWidget(self.plot, 1)
        lay.addWidget(self.info_label)
        self._stage_changed()

    # ------------------------------------------------------------------ data
    def on_dataset(self, ds) -> None:
        self.ds = ds
        if self.source == "dataset":
            self.reload()
        self.update_controls()

    def reload(self) -> None:
        """Read the points of the current source again."""
        from ...core.trade import dataset_points
        if self.source == "dataset":
            self.points = dataset_points(self.ds) if self.ds is not None else {}
            n = sum(len(v) for v in self.points.values())
            self.status_label.setText(f"{n} measured points in this dataset" if n else
                                      "no sweep stored in this dataset: press Sweep" if self.ds is not None else
                                      "open a dataset, or choose bench results")
        self._fill_presets()
        self.replot()

    def load_results(self, path) -> None:
        """Show a bench results folder or points file (``btfstudio bench trade --out DIR``)."""
        from ...core.trade import load_results
        try:
            self.points = load_results(path)
        except BTFStudioError as exc:
            self.status_label.setText(str(exc))
            self.ctx.log(f"trade results: {exc}", "error")
            return
        self.source = "file"
        self.source_combo.blockSignals(True)
        self.source_combo.setCurrentIndex(self.source_combo.findData("file"))
        self.source_combo.blockSignals(False)
        n = sum(len(v) for v in self.points.values())
        self.status_label.setText(f"{n} points from {path}")
        self._fill_presets()
        self.replot()

    def _on_source(self, _i) -> None:
        if self.source_combo.currentData() == "file":
            path, _ = QFileDialog.getOpenFileName(self, "Trade results (points.jsonl)", "", "Trade points (*.jsonl)")
            if path:
                self.load_results(path)
            else:
                self.source_combo.blockSignals(True)
                self.source_combo.setCurrentIndex(self.source_combo.findData(self.source))
                self.source_combo.blockSignals(False)
            return
        self.source = "dataset"
        self.reload()

    def stage(self):
        from ...core.trade.sweep import get_stage
        return get_stage(self.stage_combo.currentData())

    def _stage_changed(self) -> None:
        st = self.stage()
        self.axes_combo.blockSignals(True)
        self.axes_combo.clear()
        for err in st.errors:
            lab = st.error_labels.get(err, err)
            self.axes_combo.addItem(f"time vs {lab}", ("wall_s", err))
            self.axes_combo.addItem(f"bytes vs {lab}", ("bytes", err))
        self.axes_combo.blockSignals(False)
        self._fill_presets()
        self.replot()

    def set_axes(self, x: str, error: str) -> bool:
        """Choose the objective pair (``x`` in wall_s / bytes, an error of the stage); False when absent."""
        for i in range(self.axes_combo.count()):
            if tuple(self.axes_combo.itemData(i)) == (x, error):
                self.axes_combo.setCurrentIndex(i)
                return True
        return False

    def _fill_presets(self) -> None:
        pts = self.points.get(self.stage_combo.currentData(), [])
        presets = sorted({p.get("preset") for p in pts if p.get("input") == "data" and p.get("preset")})
        cur = self.preset_combo.currentData()
        self.preset_combo.blockSignals(True)
        self.preset_combo.clear()
        self.preset_combo.addItem("mean over presets", "")
        for q in presets:
            self.preset_combo.addItem(q, q)
        i = self.preset_combo.findData(cur)
        self.preset_combo.setCurrentIndex(max(i, 0))
        self.preset_combo.blockSignals(False)

    # ------------------------------------------------------------------ plot
    def replot(self) -> None:
        from ...core.trade import points_view
        for s in self.scatters:
            self.plot.removeItem(s)
        self.scatters = []
        legend = self.plot.plotItem.legend
        if legend is not None:
            legend.clear()
        name = self.stage_combo.currentData()
        axes = self.axes_combo.currentData()
        self.shown, self.front = [], []
        if not name or axes is None:
            self.front_curve.setData([], [])
            self.knee_item.setData([])
            return
        x, y = tuple(axes)
        pts = points_view(self.points.get(name, []), name, self.preset_combo.currentData() or None)
        pts = [p for p in pts if finite_number(p.get(x)) and finite_number(p.get(y)) and float(p[x]) > 0
               and float(p[y]) > 0 and p.get("status") != "failed"]
        self.shown = pts
        groups = []
        for p in pts:
            if p.get("group", "") not in groups:
                groups.append(p.get("group", ""))
        for gi, g in enumerate(groups):
            spots = [{"pos": (math.log10(float(p[x])), math.log10(float(p[y]))), "data": i, "size": 9,
                      "brush": pg.mkBrush(*PALETTE[gi % len(PALETTE)]), "pen": pg.mkPen(None)}
                     for i, p in enumerate(pts) if p.get("group", "") == g]
            sc = pg.ScatterPlotItem(hoverable=True, hoverSize=13, tip=None, name=g or name)
            sc.addPoints(spots)
            sc.sigHovered.connect(self._on_hover)
            sc.sigClicked.connect(self._on_click)
            self.plot.addItem(sc)
            self.scatters.append(sc)
        self.front = pareto_front(pts, x, y)
        fx = [math.log10(float(p[x])) for p in self.front]
        fy = [math.log10(float(p[y])) for p in self.front]
        if len(fx) > 1:   # a staircase: the front is what is reachable at or below each x
            sx, sy = [fx[0]], [fy[0]]
            for a, b in zip(fx[1:], fy[1:]):
                sx += [a, a]
                sy += [sy[-1], b]
            self.front_curve.setData(np.array(sx), np.array(sy))
        else:
            self.front_curve.setData(np.array(fx), np.array(fy))
        k = knee(self.front, x, y)
        self.knee_item.setData([{"pos": (math.log10(float(k[x])), math.log10(float(k[y])))}] if k else [])
        st = self.stage()
        self.plot.setLabel("bottom", "wall time (s)" if x == "wall_s" else "stored bytes")
        self.plot.setLabel("left", st.error_labels.get(y, y))
        self.plot.setTitle(f"{name}: {len(pts)} settings, {len(self.front)} on the front"
                           + (f" (knee: {k['label']})" if k else ""))

    def describe(self, p: dict) -> str:
        """The settings and figures of a plotted point (the hover text)."""
        st = self.stage()
        figs = [f"time {p['wall_s']:.3g} s" if finite_number(p.get("wall_s")) else "",
                f"{int(p['bytes'])} bytes" if finite_number(p.get("bytes")) else "",
                f"compression {p['compression']:.1f}:1" if finite_number(p.get("compression")) else ""]
        figs += [f"{st.error_labels.get(e, e)} {p[e]:.4g}" for e in st.errors if finite_number(p.get(e))]
        on = " — on the front" if any(q is p for q in self.front) else ""
        target = st.targets.get(p.get("group", ""))
        act = f"click to apply to {target}" if target else "(no panel takes these settings)"
        extra = f" [{p.get('status')}]" if p.get("status") not in (None, "finite") else ""
        return f"<b>{p['label']}</b>{on}{extra}<br>{', '.join(f for f in figs if f)}<br><i>{act}</i>"

    def _on_hover(self, _item, spots, _ev=None) -> None:
        if len(spots):
            self.hover_point(int(spots[0].data()))

    def _on_click(self, _item, spots, _ev=None) -> None:
        if len(spots):
            self.apply_point(int(spots[0].data()))

    def hover_point(self, i: int) -> None:
        self.hovered = self.shown[i]
        self.info_label.setText(self.describe(self.hovered))

    def apply_point(self, i: int):
        """Apply the settings of plotted point ``i`` to its target panel; returns the target (None: none)."""
        p = self.shown[i]
        st = self.stage()
        target = st.targets.get(p.get("group", ""))
        if target is None:
            self.info_label.setText(self.describe(p) + "<br>no panel takes these settings")
            return None
        opts = {k: v for k, v in p["settings"].items() if k != "codec"}
        self.ctx.apply_options(target, opts, source=f"the trade front ({p['label']})")
        self.info_label.setText(self.describe(p) + f"<br><b>applied to {target}</b>")
        return target

    # ------------------------------------------------------------------ sweeping
    def run_sweep(self):
        """Sweep the chosen stage on the current dataset in a background job; returns the Job."""
        from ...core.trade import sweep_dataset_path
        if self.ds is None:
            self.status_label.setText("open a dataset first")
            return None
        name = self.stage_combo.currentData()
        self.status_label.setText(f"sweeping {name}…")
        return self.run_job(sweep_dataset_path, str(self.ds.path), name, quick=self.quick_check.isChecked(),
                            title=f"trade sweep: {name}", done=self._on_done,
                            failed=lambda exc: self.status_label.setText(f"sweep failed: {exc}"),
                            cancelled=lambda _e: self.status_label.setText("sweep cancelled (Sweep again resumes)"))

    def _on_done(self, result) -> None:
        self.status_label.setText(f"{result['measured']} points measured, {result['reused']} reused"
                                  + ("" if result["complete"] else " (incomplete)"))
        self.source = "dataset"
        self.source_combo.blockSignals(True)
        self.source_combo.setCurrentIndex(self.source_combo.findData("dataset"))
        self.source_combo.blockSignals(False)
        self.reload()

    def update_controls(self) -> None:
        self.sweep_button.setEnabled(self.ds is not None and not self.running())


PANEL = TradePanel
