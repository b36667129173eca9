"""The Models panel, probabilistic part: multiscale MRF models of the subspaces (thesis ch. 7).

* **Fit** fits the probabilistic BTF model to the current dataset in a background job (progress,
  cancel) with the model kind chosen *per subspace* in the table (2D CAR, 3D CAR or GMRF; the thesis
  chooses by visual inspection), the pyramid levels, the candidate neighbourhood orders and the seed
  (:func:`btfstudio.core.models.mrf.model.fit_btf_model`; the segmentation and range map come from the
  dataset, and are estimated and stored first when it has none). The fit is a preview: nothing is
  stored until it is accepted.
* The **gallery** shows, per subspace, the original representative image beside its synthesis
  (:meth:`~btfstudio.core.models.mrf.model.ProbabilisticBTFModel.subspace_image`, or the full render with
  range-map relighting when *relight* is ticked). **Re-seed** draws new syntheses from the same model.
* The **table** lists every subspace with its representative, the kind (editable), whether an estimate
  was regularised, the finest-level neighbourhood size and the parameter count; the text box below
  shows the parameters of the selected subspace per level and plane: neighbourhood offsets, Θ, σ (Σ
  for 3D CAR), ψ and D_j, or the GMRF lags, coefficients and σ², and the regularised flag.
* **Accept** stores the model with the chosen kinds as a new version of the dataset's derived product
  ``model-<kind>`` (``model-mrf`` for mixed kinds) and reports its size and compression; stored
  versions are listed and can be loaded. A preview fitted with the panel's current settings is stored as
  it is (:func:`~btfstudio.core.models.mrf.model.save_btf_model`; subspaces whose kind was changed since
  are fitted again, the others are not); otherwise Accept fits with the current settings and stores.

All computation is in :mod:`btfstudio.core.models.mrf`.
"""
from __future__ import annotations

import numpy as np
from PySide6.QtCore import QSize, Qt
from PySide6.QtGui import QIcon, QPixmap
from PySide6.QtWidgets import (QAbstractItemView, QCheckBox, QComboBox, QHBoxLayout, QHeaderView, QLabel,
                               QLineEdit, QListView, QListWidget, QListWidgetItem, QPlainTextEdit, QPushButton,
                               QSplitter, QTableWidget, QTableWidgetItem, QVBoxLayout)

from ...core import display
from ...core.errors import InputError
from ...core.models.mrf.car import CARModel
from ...core.models.mrf.model import fit_btf_model, load_btf_model, save_btf_model, synthesize_subspaces  # noqa: F401
from ...core.models.mrf.options import MRFOptions
from ...core.models.mrf.subspace import KINDS
from ...core.options import resolve
from ..forms import SEED_MAX, add_row, column, combo_box, spin_box
from ..widgets import ImageCanvas, qimage_from_rgb8
from .base import Panel

PRODUCTS = tuple(f"model-{k}" for k in KINDS) + ("model-mrf",)
KIND_LABELS = {"car2d": "2D CAR", "car3d": "3D CAR", "gmrf": "GMRF"}


def describe_subspace(sub) -> str:
    """Parameters of one :class:`~btfstudio.core.models.mrf.subspace.SubspaceModel`, per level and plane."""
    lines = [f"{KIND_LABELS.get(sub.kind, sub.kind)}, {sub.n_levels} pyramid levels, {sub.channels} channels, "
             f"{sub.n_parameters()} parameters" + (", REGULARISED" if sub.regularised else "")]
    if sub.kl is not None:
        lines.append("K-L transform T = " + np.array2string(sub.kl.T, precision=3, suppress_small=True)
                     .replace("\n", ""))
    for k, lv in enumerate(sub.levels):
        for c, m in enumerate(lv):
            where = f"level {k}" + (f" plane {c}" if len(lv) > 1 or sub.kind != "car3d" else "")
            if isinstance(m, CARModel):
                offs = " ".join(f"({dy},{dx})" for dy, dx in m.offsets.tolist())
                th = np.array2string(m.theta, precision=3, suppress_small=True, max_line_width=200)
                sg = (np.array2string(m.sigma, max_line_width=200, formatter={"float_kind": lambda x: f"{x:.3g}"})
                      if m.d > 1 else f"{np.sqrt(max(m.sigma[0, 0], 0.0)):.3g}")
                lines.append(f"{where}: CAR η={m.eta} ψ={m.psi:g} D_j={m.statistic:.1f} "
                             f"regularised={'yes (×%.3f)' % m.shrink if m.regularised else 'no'}")
                lines.append(f"    I_r = {offs}")
                lines.append(f"    Θ = {th.replace(chr(10), ' ')}")
                lines.append(f"    {'Σ' if m.d > 1 else 'σ'} = {sg.replace(chr(10), ' ')}")
            else:
                lags = " ".join(f"±({dy},{dx})" for dy, dx in m.lags.tolist())
                lines.append(f"{where}: GMRF {len(m.a)} lag pairs σ={np.sqrt(max(m.sigma2, 0)):.4g} "
                             f"regularised={'yes (×%.3f)' % m.shrink if m.regularised else 'no'}")
                lines.append(f"    I_r = {lags or '(none)'}")
                lines.append(f"    a = {np.array2string(m.a, precision=3, suppress_small=True, max_line_width=200)}")
    return "\n".join(lines)




def _levels_to_spin(n_levels) -> int:
    """The Levels spin box's value for ``MRFOptions.n_levels`` (0 shows 'auto')."""
    return 0 if n_levels in (None, "auto") else int(n_levels)


def _levels_from_spin(value: int):
    return "auto" if int(value) == 0 else int(value)

class ModelsMRFPanel(Panel):
    """Fit, inspect, re-seed and accept the probabilistic (MRF) BTF model."""

    TITLE = "Models: MRF"
    ORDER = 55
    DESCRIPTION = "Probabilistic BTF model: per-subspace 2D CAR / 3D CAR / GMRF, syntheses, parameters, accept"
    #: the options the controls start from (those it does not show are passed as they are)
    DEFAULTS = MRFOptions()

    def __init__(self, ctx, parent=None):
        super().__init__(ctx, parent)
        self.ds = None
        self.model = None          # the ProbabilisticBTFModel shown
        self.accepted = False      # whether self.model is a stored version
        self.kinds: list[str] = []
        self.syntheses: list = []
        self.originals: list = []
        self.stops = 0.0
        self._reps: list = []
        self.synth_job = None
        self._build()
        self.follow_dataset()

    @property
    def busy(self) -> bool:
        """Whether a fit or an accept is running."""
        return self.running()

    # ------------------------------------------------------------------ layout
    def _build(self) -> None:
        top = QHBoxLayout()
        self.kind_combo = add_row(top, "Kind for all", combo_box(
            [(k, KIND_LABELS[k]) for k in KINDS],
            tooltip="set every subspace's kind (each can then be changed in the table)"))
        self.kind_combo.activated.connect(lambda _i: self.set_all_kinds(self.kind_combo.currentData()))
        d = self.DEFAULTS
        self.levels_spin = add_row(top, "Levels", spin_box(
            0, 6, _levels_to_spin(d.n_levels), special="auto",
            tooltip="Gaussian–Laplacian pyramid levels (thesis 7.3.4); auto: from the texture's correlation length"))
        self.orders_edit = add_row(top, "CAR orders", QLineEdit(",".join(str(o) for o in d.orders)), tooltip=(
            "candidate causal neighbourhood orders, chosen by D_j (order 3 = 6 pixels)"))
        self.orders_edit.setMaximumWidth(90)
        self.seed_spin = add_row(top, "Fit seed", spin_box(0, SEED_MAX, d.seed))
        self.fit_button = QPushButton("Fit")
        self.fit_button.clicked.connect(lambda: self.fit())
        top.addWidget(self.fit_button)
        top.addSpacing(12)
        self.synth_seed_spin = add_row(top, "Synthesis seed", spin_box(0, SEED_MAX, 0))
        self.synth_seed_spin.valueChanged.connect(lambda _v: self.refresh_syntheses())
        self.reseed_button = QPushButton("Re-seed")
        self.reseed_button.setToolTip("new syntheses from the same model")
        self.reseed_button.clicked.connect(self.reseed)
        top.addWidget(self.reseed_button)
        self.relight_check = QCheckBox("relight")
        self.relight_check.setToolTip("show the full render with the range-map bump filter for each representative")
        self.relight_check.toggled.connect(lambda _b: self.refresh_syntheses())
        top.addWidget(self.relight_check)
        top.addSpacing(12)
        self.accept_button = QPushButton("Accept")
        self.accept_button.setToolTip("store the model with the chosen kinds as a new version")
        self.accept_button.clicked.connect(lambda: self.accept())
        top.addWidget(self.accept_button)
        top.addStretch(1)

        vers = QHBoxLayout()
        vers.addWidget(QLabel("Stored models"))
        self.version_combo = QComboBox()
        self.version_combo.setMinimumWidth(380)
        self.version_combo.activated.connect(self._on_version_chosen)
        vers.addWidget(self.version_combo, 1)
        self.summary_label = QLabel("No model")
        self.summary_label.setTextInteractionFlags(Qt.TextSelectableByMouse)
        vers.addWidget(self.summary_label, 2)

        # left: table + parameters
        left, ll = column()
        self.table = QTableWidget(0, 6)
        self.table.setObjectName("subspace_table")
        self.table.setHorizontalHeaderLabels(["subspace", "representative", "kind", "regularised", "η (finest)",
                                              "parameters"])
        self.table.verticalHeader().setVisible(False)
        self.table.setSelectionBehavior(QAbstractItemView.SelectRows)
        self.table.setSelectionMode(QAbstractItemView.SingleSelection)
        self.table.setEditTriggers(QAbstractItemView.NoEditTriggers)
        self.table.horizontalHeader().setSectionResizeMode(QHeaderView.ResizeToContents)
        self.table.horizontalHeader().setStretchLastSection(True)
        self.table.currentCellChanged.connect(lambda r, *_: self.select_subspace(r))
        ll.addWidget(self.table, 2)
        ll.addWidget(QLabel("Parameters of the selected subspace"))
        self.params_text = QPlainTextEdit()
        self.params_text.setObjectName("params_text")
        self.params_text.setReadOnly(True)
        self.params_text.setLineWrapMode(QPlainTextEdit.NoWrap)
        f = self.params_text.font()
        f.setFamily("monospace")
        f.setStyleHint(f.StyleHint.Monospace)
        self.params_text.setFont(f)
        ll.addWidget(self.params_text, 3)

        # right: large original vs synthesis of the selected subspace
        right, rl = column()
        self.pair_label = QLabel("original representative | synthesis")
        rl.addWidget(self.pair_label)
        row = QHBoxLayout()
        self.original_view = ImageCanvas(min_size=200)
        self.original_view.placeholder = "original"
        self.synthesis_view = ImageCanvas(min_size=200)
        self.synthesis_view.placeholder = "fit a model"
        row.addWidget(self.original_view)
        row.addWidget(self.synthesis_view)
        rl.addLayout(row, 1)

        split = QSplitter(Qt.Horizontal)
        split.addWidget(left)
        split.addWidget(right)
        split.setStretchFactor(0, 1)
        split.setStretchFactor(1, 1)
        split.setSizes([700, 600])

        self.gallery = QListWidget()
        self.gallery.setObjectName("gallery")
        self.gallery.setViewMode(QListView.IconMode)
        self.gallery.setIconSize(QSize(150, 72))
        self.gallery.setFlow(QListView.LeftToRight)
        self.gallery.setWrapping(False)
        self.gallery.setMovement(QListView.Static)
        self.gallery.setFixedHeight(124)
        self.gallery.currentRowChanged.connect(self._on_gallery)

        lay = QVBoxLayout(self)
        lay.addLayout(top)
        lay.addLayout(vers)
        lay.addWidget(split, 1)
        lay.addWidget(QLabel("Per subspace: original representative | synthesis"))
        lay.addWidget(self.gallery)
        lay.addWidget(self.job_bar())
        self._update_buttons()

    # ------------------------------------------------------------------ dataset, versions
    def on_dataset(self, ds) -> None:
        self.ds = ds
        self.model = None
        self.accepted = False
        self.kinds = []
        self.syntheses, self.originals = [], []
        self._refresh_versions()
        if ds is None:
            self._refresh()
            return
        versions = self._stored()
        if versions:
            self.load_version(*versions[-1])
        else:
            self._init_kinds_from_segmentation()
            self._refresh()

    def _stored(self) -> list[tuple[str, int]]:
        """(product, version) of every stored MRF model of the dataset, oldest first by time."""
        if self.ds is None:
            return []
        out = []
        for name in PRODUCTS:
            if not self.ds.has_derived(name):
                continue
            for v in self.ds.derived_versions(name):
                d = self.ds.load_derived(name, v)
                if "kinds" in d.attrs:
                    out.append((d.meta.get("created", ""), name, int(v)))
        return [(n, v) for _, n, v in sorted(out)]

    def _refresh_versions(self) -> None:
        self.version_combo.clear()
        for name, v in reversed(self._stored()):
            d = self.ds.load_derived(name, v)
            a = d.attrs
            kb = a.get("model_bytes")
            self.version_combo.addItem(f"{name} v{v} · {a.get('subspaces')} subspaces · "
                                       f"{kb / 1024:.1f} KB" if kb else f"{name} v{v}", f"{name}/{v}")

    def _on_version_chosen(self, i: int) -> None:
        data = self.version_combo.itemData(i)
        if data:
            name, v = str(data).rsplit("/", 1)
            self.load_version(name, int(v))

    def load_version(self, name: str, version: int) -> None:
        """Show a stored model version."""
        d = self.ds.load_derived(name, version)
        self._show_model(load_btf_model(d.path), accepted=True)
        i = self.version_combo.findData(f"{name}/{int(version)}")
        if i >= 0:
            self.version_combo.setCurrentIndex(i)

    def _init_kinds_from_segmentation(self) -> None:
        from ...core import segment as S
        self.kinds = []
        if self.ds is not None and self.ds.has_derived(S.PRODUCT):
            seg, _ = S.load_segmentation(self.ds)
            self.kinds = [self.kind_combo.currentData()] * seg.n_clusters
            self._reps = seg.representatives.tolist()
            self.originals = [self.ds.read_image(int(v), int(l), allow_missing=True) for v, l in self._reps]
            if self.originals:
                self.stops = display.auto_exposure(np.stack(self.originals))
        else:
            self._reps = []

    # ------------------------------------------------------------------ fitting and accepting
    def _orders(self) -> tuple:
        try:
            orders = tuple(int(x) for x in self.orders_edit.text().split(",") if x.strip())
        except ValueError:
            orders = ()
        if not orders or min(orders) < 1:
            raise InputError("CAR orders", "comma-separated orders ≥ 1, e.g. 1,2,3", repr(self.orders_edit.text()))
        return orders

    def options(self) -> MRFOptions:
        """The fit options the controls say (the others as :attr:`DEFAULTS`); InputError for bad CAR orders."""
        return resolve(MRFOptions, self.DEFAULTS, n_levels=_levels_from_spin(self.levels_spin.value()), orders=self._orders(),
                       seed=self.seed_spin.value())

    def _fit_args(self, what: str):
        """(kinds, options) of the next fit or accept, or None (logged) when the CAR orders are bad."""
        try:
            return (list(self.kinds) if self.kinds else self.kind_combo.currentData()), self.options()
        except InputError as exc:
            self.ctx.log(f"MRF {what}: {exc}", "warning")
            return None

    def fit(self):
        """Fit with the kinds chosen per subspace, as a preview (not stored); returns the Job."""
        if self.ds is None:
            return None
        args = self._fit_args("fit")
        if args is None:
            return None
        kinds, o = args
        return self.run_job(fit_btf_model, str(self.ds.path), kinds, options=o, save=False, title="Fit MRF model",
                            what="MRF fit", done=lambda m: self._on_fitted(m, False))

    def accept(self):
        """Store the model with the chosen kinds as a new version; returns the Job.

        A preview fitted with the current settings is stored as it is (only subspaces whose kind was changed
        since are fitted again); otherwise (no preview, a loaded model, settings changed) the model is
        fitted with the current settings and stored."""
        if self.ds is None or (self.model is None and not self.kinds):
            return None
        args = self._fit_args("accept")
        if args is None:
            return None
        kinds, o = args
        m = self.model
        if m is not None and m.fit_options == o:
            return self.run_job(save_btf_model, str(self.ds.path), m, kinds, title="Accept MRF model",
                                what="MRF accept", done=lambda s: self._on_fitted(s, True))
        return self.run_job(fit_btf_model, str(self.ds.path), kinds, options=o, save=True, title="Accept MRF model",
                            what="MRF fit", done=lambda s: self._on_fitted(s, True))

    def _on_fitted(self, model, accepted: bool) -> None:
        if accepted:
            a = model.attrs
            self.ctx.log(f"MRF model stored as {model.path.parent.name} v{int(model.path.name)}: "
                         f"{a['model_bytes']} bytes, compression {a['compression']:.0f}:1")
            self._refresh_versions()
        else:
            self.ctx.log(f"MRF model fitted ({model.kind}, {model.n_subspaces} subspaces) in "
                         f"{model.attrs.get('fit_seconds', 0):.1f} s; not stored until accepted")
        self._show_model(model, accepted)
        if accepted:
            i = self.version_combo.findData(f"{model.path.parent.name}/{int(model.path.name)}")
            if i >= 0:
                self.version_combo.setCurrentIndex(i)


    # ------------------------------------------------------------------ showing
    def _show_model(self, model, accepted: bool) -> None:
        self.model = model
        self.accepted = accepted
        self.kinds = list(model.kinds)
        self._reps = list(model.attrs.get("representatives") or [])
        a = model.attrs
        self.levels_spin.setValue(_levels_to_spin(a.get("n_levels", _levels_from_spin(self.levels_spin.value()))))
        if a.get("orders"):
            self.orders_edit.setText(",".join(str(o) for o in a["orders"]))
        self.originals = [self.ds.read_image(int(v), int(l), allow_missing=True) for v, l in self._reps]
        if self.originals:
            self.stops = display.auto_exposure(np.stack(self.originals))
        self.syntheses = []
        self._refresh()
        self.refresh_syntheses()

    def set_all_kinds(self, kind: str) -> None:
        """Choose ``kind`` for every subspace."""
        self.kinds = [kind] * len(self.kinds)
        self._refresh()

    def set_kind(self, subspace: int, kind: str) -> None:
        """Choose the model kind of one subspace (used by the next fit / accept)."""
        if kind not in KINDS:
            raise InputError("model kind", f"one of {KINDS}", repr(kind))
        self.kinds[int(subspace)] = kind
        w = self.table.cellWidget(int(subspace), 2)
        if w is not None and w.currentData() != kind:
            w.blockSignals(True)
            w.setCurrentIndex(w.findData(kind))
            w.blockSignals(False)
        self._update_summary()

    def reseed(self) -> None:
        """New syntheses from the same model (synthesis seed + 1)."""
        self.synth_seed_spin.setValue(self.synth_seed_spin.value() + 1)

    def refresh_syntheses(self):
        """Synthesise every subspace at the measured size in a job; returns the Job (None without a model)."""
        if self.model is None or self.ds is None:
            return None
        size = (self.ds.height, self.ds.width)
        seed = self.synth_seed_spin.value()
        model = self.model
        return self.run_job(synthesize_subspaces, model, size, seed, self.relight_check.isChecked(),
                            title="MRF synthesis", slot="synth_job", done=lambda imgs: self._on_synth(model, imgs))

    def _on_synth(self, model, imgs) -> None:
        if model is not self.model:
            return
        self.syntheses = imgs
        self._refresh_gallery()
        self.select_subspace(max(self.table.currentRow(), 0))

    def _refresh(self) -> None:
        D = len(self.kinds)
        self.table.blockSignals(True)
        self.table.setRowCount(D)
        for k in range(D):
            sub = self.model.subspaces[k] if self.model is not None and k < self.model.n_subspaces else None
            rep = self._reps[k] if k < len(self._reps) else None
            self.table.setItem(k, 0, QTableWidgetItem(str(k)))
            self.table.setItem(k, 1, QTableWidgetItem(self._rep_text(rep)))
            combo = QComboBox()
            for kk in KINDS:
                combo.addItem(KIND_LABELS[kk], kk)
            combo.setCurrentIndex(combo.findData(self.kinds[k]))
            combo.currentIndexChanged.connect(lambda _i, k=k, c=combo: self.set_kind(k, c.currentData()))
            self.table.setCellWidget(k, 2, combo)
            fitted = sub is not None and sub.kind == self.kinds[k]
            self.table.setItem(k, 3, QTableWidgetItem(("yes" if sub.regularised else "no") if sub else "–"))
            self.table.setItem(k, 4, QTableWidgetItem("/".join(str(getattr(m, "eta", len(getattr(m, "a", []))))
                                                               for m in sub.levels[0]) if sub else "–"))
            self.table.setItem(k, 5, QTableWidgetItem(str(sub.n_parameters()) if sub else "–"))
            if sub is not None and not fitted:
                self.table.item(k, 0).setToolTip("kind changed: fit again to see this kind")
        self.table.blockSignals(False)
        if D and self.table.currentRow() < 0:
            self.table.setCurrentCell(0, 0)
        self._refresh_gallery()
        self._update_summary()
        self._update_buttons()

    def _rep_text(self, rep) -> str:
        if rep is None or self.ds is None:
            return "–"
        v, l = int(rep[0]), int(rep[1])
        tv, pv = self.ds.views.angles_deg[v]
        tl, pl = self.ds.lights.angles_deg[l]
        return f"v{v} (θ {tv:.0f}°, φ {pv:.0f}°) / l{l} (θ {tl:.0f}°, φ {pl:.0f}°)"

    def _update_summary(self) -> None:
        m = self.model
        if self.ds is None:
            self.summary_label.setText("No dataset open")
            return
        if m is None:
            self.summary_label.setText(f"No model: {len(self.kinds)} subspaces from the segmentation; Fit"
                                       if self.kinds else "No model and no segmentation: Fit segments first")
            return
        a = m.attrs
        changed = [k for k in range(min(len(self.kinds), m.n_subspaces)) if self.kinds[k] != m.kinds[k]]
        parts = [f"{m.kind} · {m.n_subspaces} subspaces · {sum(s.n_parameters() for s in m.subspaces)} parameters"]
        if self.accepted and a.get("model_bytes"):
            parts.append(f"{a['model_bytes'] / 1024:.1f} KB · compression {a['compression']:.0f}:1")
        else:
            parts.append("preview (not stored): Accept stores it")
        if changed:
            parts.append(f"kinds changed for {len(changed)} subspace(s): Fit to preview")
        n_reg = sum(bool(s.regularised) for s in m.subspaces)
        if n_reg:
            parts.append(f"{n_reg} regularised")
        self.summary_label.setText(" · ".join(parts))

    def _pair_icon(self, k: int) -> QIcon:
        a = display.to_display(self.originals[k], self.stops)
        if k < len(self.syntheses):
            b = display.to_display(self.syntheses[k], self.stops)
        else:
            b = np.full_like(a, 60)
        scale = max(1, 72 // max(a.shape[:2]))
        a, b = (np.repeat(np.repeat(x, scale, 0), scale, 1) for x in (a, b))
        gap = np.full((a.shape[0], 4, 3), 255, np.uint8)
        pm = QPixmap.fromImage(qimage_from_rgb8(np.ascontiguousarray(np.concatenate([a, gap, b], 1))))
        icon = QIcon(pm)
        icon.addPixmap(pm, QIcon.Selected)   # no selection tint: the colours are the point
        return icon

    def _refresh_gallery(self) -> None:
        cur = self.gallery.currentRow()
        self.gallery.blockSignals(True)
        self.gallery.clear()
        for k in range(min(len(self.originals), len(self.kinds))):
            it = QListWidgetItem(self._pair_icon(k), f"{k}: {KIND_LABELS.get(self.kinds[k], self.kinds[k])}")
            it.setToolTip(self._rep_text(self._reps[k]) if k < len(self._reps) else "")
            self.gallery.addItem(it)
        if self.gallery.count():
            self.gallery.setCurrentRow(min(max(cur, 0), self.gallery.count() - 1))
        self.gallery.blockSignals(False)

    def _on_gallery(self, row: int) -> None:
        if row >= 0 and row != self.table.currentRow():
            self.table.setCurrentCell(row, 0)

    def select_subspace(self, k: int) -> None:
        """Show subspace ``k``: its parameters and its original beside its synthesis."""
        if k is None or k < 0 or k >= len(self.kinds):
            return
        if self.gallery.currentRow() != k and k < self.gallery.count():
            self.gallery.blockSignals(True)
            self.gallery.setCurrentRow(k)
            self.gallery.blockSignals(False)
        if self.model is not None and k < self.model.n_subspaces:
            self.params_text.setPlainText(f"subspace {k} · representative {self._rep_text(self._reps[k])}\n"
                                          + describe_subspace(self.model.subspaces[k]))
        else:
            self.params_text.setPlainText(f"subspace {k}: not fitted yet")
        if k < len(self.originals):
            self.original_view.set_image(display.to_display(self.originals[k], self.stops))
        self.synthesis_view.set_image(display.to_display(self.syntheses[k], self.stops)
                                      if k < len(self.syntheses) else None)
        self.pair_label.setText(f"subspace {k}: original representative | synthesis (seed "
                                f"{self.synth_seed_spin.value()}{', relit' if self.relight_check.isChecked() else ''})")

    def update_controls(self) -> None:
        self._update_buttons()

    def _update_buttons(self) -> None:
        self.fit_button.setEnabled(self.ds is not None and not self.busy)
        self.accept_button.setEnabled(self.model is not None and not self.busy)
        self.reseed_button.setEnabled(self.model is not None)


PANEL = ModelsMRFPanel
