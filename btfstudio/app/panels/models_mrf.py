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

from pathlib import Path

import numpy as np
from PySide6.QtCore import QSize, Qt
from PySide6.QtGui import QIcon, QPixmap
from PySide6.QtWidgets import (QAbstractItemView, QCheckBox, QComboBox, QHBoxLayout, QHeaderView, QLabel,
                               QLineEdit, QListView, QListWidget, QListWidgetItem, QPushButton,
                               QTableWidget, QTableWidgetItem, QVBoxLayout, QWidget)

from ...core import display
from ...core.errors import BTFStudioError, InputError
from ...core.models.mrf.car import CARModel
from ...core.models.mrf.model import fit_btf_model, load_btf_model, save_btf_model, synthesize_subspaces  # noqa: F401
from ...core.models.mrf.options import MRFOptions
from ...core.models.mrf.subspace import KINDS
from ...core.options import resolve
from ..forms import SEED_MAX, add_row, caption, column, combo_box, spin_box, splitter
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


PARAM_COLUMNS = ("level", "plane", "model", "η", "ψ", "D_j", "σ / Σ", "regularised", "neighbourhood I_r",
                 "Θ / a (coefficients)")


def parameter_rows(sub) -> list[tuple]:
    """One row per pyramid level and plane of a subspace model, in :data:`PARAM_COLUMNS` order (strings)."""
    rows = []
    if getattr(sub, "tiled", False):
        t = sub.tiles
        rows.append(("–", "–", "tiles", "–", "–", "–", "–", "–",
                     f"{len(t)} seamless tile(s) of {t.shape[1]}²" if t is not None else "tiles",
                     f"instead of {KIND_LABELS.get(sub.kind, sub.kind)}: {sub.fallback}"))
    for k, lv in enumerate(sub.levels):
        for c, m in enumerate(lv):
            plane = str(c) if (len(lv) > 1 or sub.kind != "car3d") else "RGB"
            if isinstance(m, CARModel):
                offs = " ".join(f"({dy},{dx})" for dy, dx in m.offsets.tolist())
                th = np.array2string(np.asarray(m.theta), precision=3, suppress_small=True, max_line_width=10_000)
                sg = (np.array2string(m.sigma, max_line_width=10_000, formatter={"float_kind": lambda x: f"{x:.3g}"})
                      if m.d > 1 else f"{np.sqrt(max(m.sigma[0, 0], 0.0)):.3g}")
                rows.append((str(k), plane, "3D CAR" if m.d > 1 else "CAR", str(m.eta), f"{m.psi:g}",
                             f"{m.statistic:.1f}", sg.replace("\n", " "),
                             f"yes (×{m.shrink:.3f})" if m.regularised else "no", offs, th.replace("\n", " ")))
            else:
                lags = " ".join(f"±({dy},{dx})" for dy, dx in m.lags.tolist())
                rows.append((str(k), plane, "GMRF", str(len(m.a)), "–", "–", f"{np.sqrt(max(m.sigma2, 0)):.4g}",
                             f"yes (×{m.shrink:.3f})" if m.regularised else "no", lags or "(none)",
                             np.array2string(np.asarray(m.a), precision=3, suppress_small=True, max_line_width=10_000)))
    return rows


def size_text_of(model) -> str:
    """Size and compression of a model: measured on disk when stored, else estimated from its parameters."""
    from ..widgets import size_text
    a = model.attrs
    raw = a.get("raw_bytes_8bit")
    if a.get("model_bytes"):
        b = int(a["model_bytes"])
        return (f"{size_text(b)} on disk, compression {a['compression']:.0f}:1"
                + (f" of the 8-bit raw data ({size_text(raw)})" if raw else ""))
    est = sum(v.nbytes for v in model.to_arrays().values())
    return (f"about {size_text(est)} of parameters (not stored)"
            + (f", about {raw / max(est, 1):.0f}:1 of the 8-bit raw data ({size_text(raw)})" if raw else ""))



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
        self._seg_info: dict = {}
        self._rm_info: dict = {}
        self._chosen: dict = {}       # the inputs the user picked here (kept over hand-offs until the dataset changes)
        self._build()
        self.follow_dataset()
        self.ctx.handoff_changed.connect(self._on_handoff)

    def _on_handoff(self, kind: str, _value) -> None:
        if kind in ("segmentation", "range_map") and self.ds is not None and not self.busy:
            self._refresh_inputs()
            if self.model is None:
                self._init_kinds_from_segmentation()
                self._refresh()

    def activated(self) -> None:
        """Shown: list the inputs again (the other panels may have stored new versions)."""
        if self.ds is not None and not self.busy:
            self._refresh_inputs()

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
        top.addStretch(1)
        top2 = QHBoxLayout()
        self.synth_seed_spin = add_row(top2, "Synthesis seed", spin_box(0, SEED_MAX, 0))
        self.synth_seed_spin.valueChanged.connect(lambda _v: self.refresh_syntheses())
        self.reseed_button = QPushButton("Re-seed")
        self.reseed_button.setToolTip("new syntheses from the same model")
        self.reseed_button.clicked.connect(self.reseed)
        top2.addWidget(self.reseed_button)
        self.relight_check = QCheckBox("relight")
        self.relight_check.setToolTip("show the full render with the range-map bump filter for each representative")
        self.relight_check.toggled.connect(lambda _b: self.refresh_syntheses())
        top2.addWidget(self.relight_check)
        top2.addSpacing(12)
        self.accept_button = QPushButton("Accept")
        self.accept_button.setToolTip("store the model with the chosen kinds as a new version")
        self.accept_button.clicked.connect(lambda: self.accept())
        top2.addWidget(self.accept_button)
        top2.addSpacing(12)
        top2.addWidget(QLabel("Stored models"))
        self.version_combo = QComboBox()
        self.version_combo.setObjectName("version_combo")
        self.version_combo.setMinimumContentsLength(28)
        self.version_combo.setSizeAdjustPolicy(QComboBox.AdjustToMinimumContentsLengthWithIcon)
        self.version_combo.activated.connect(self._on_version_chosen)
        top2.addWidget(self.version_combo, 1)

        # inputs: which segmentation and range map the fit uses (recorded in the model)
        inputs = QHBoxLayout()
        self.seg_combo = add_row(inputs, "Segmentation", QComboBox(), tooltip=(
            "the stored segmentation the subspaces come from (default: the reviewed one)"))
        self.seg_combo.setObjectName("seg_combo")
        self.seg_combo.setMinimumContentsLength(22)
        self.seg_combo.setSizeAdjustPolicy(QComboBox.AdjustToMinimumContentsLengthWithIcon)
        self.seg_combo.activated.connect(lambda _i: self._inputs_changed("segmentation"))
        self.rm_combo = add_row(inputs, "Range map", QComboBox(), tooltip=(
            "the stored range map the model's relighting uses (default: the one offered by Range maps)"))
        self.rm_combo.setObjectName("rm_combo")
        self.rm_combo.setMinimumContentsLength(22)
        self.rm_combo.setSizeAdjustPolicy(QComboBox.AdjustToMinimumContentsLengthWithIcon)
        self.rm_combo.activated.connect(lambda _i: self._inputs_changed("range_map"))
        inputs.setStretch(1, 1)
        inputs.setStretch(3, 1)
        self.flags_label = caption("")
        self.flags_label.setObjectName("input_flags")
        self.flags_label.setStyleSheet("color: #a06000")
        self.summary_label = caption("No model")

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
        self.table.setMinimumHeight(70)
        ll.addWidget(self.table, 2)
        self.params_label = caption("Parameters of the selected subspace")
        ll.addWidget(self.params_label)
        self.params_table = QTableWidget(0, len(PARAM_COLUMNS))
        self.params_table.setObjectName("params_table")
        self.params_table.setHorizontalHeaderLabels(list(PARAM_COLUMNS))
        self.params_table.verticalHeader().setVisible(False)
        self.params_table.setEditTriggers(QAbstractItemView.NoEditTriggers)
        self.params_table.horizontalHeader().setSectionResizeMode(QHeaderView.ResizeToContents)
        self.params_table.setMinimumHeight(70)
        ll.addWidget(self.params_table, 3)

        # right: large original vs synthesis of the selected subspace
        right, rl = column()
        self.pair_label = QLabel("original representative | synthesis")
        rl.addWidget(self.pair_label)
        row = QHBoxLayout()
        self.original_view = ImageCanvas(min_size=120)
        self.original_view.placeholder = "original"
        self.synthesis_view = ImageCanvas(min_size=120)
        self.synthesis_view.placeholder = "fit a model"
        row.addWidget(self.original_view)
        row.addWidget(self.synthesis_view)
        rl.addLayout(row, 1)

        split = splitter(Qt.Horizontal, left, right, stretch=(1, 1), sizes=(620, 560))

        self.gallery = QListWidget()
        self.gallery.setObjectName("gallery")
        self.gallery.setViewMode(QListView.IconMode)
        self.gallery.setIconSize(QSize(150, 72))
        self.gallery.setFlow(QListView.LeftToRight)
        self.gallery.setWrapping(False)
        self.gallery.setMovement(QListView.Static)
        self.gallery.setMinimumHeight(60)
        self.gallery.currentRowChanged.connect(self._on_gallery)
        gal = QWidget()
        gl = QVBoxLayout(gal)
        gl.setContentsMargins(0, 0, 0, 0)
        gl.addWidget(QLabel("Per subspace: original representative | synthesis"))
        gl.addWidget(self.gallery, 1)

        lay = QVBoxLayout(self)
        lay.setContentsMargins(4, 4, 4, 4)
        lay.addLayout(top)
        lay.addLayout(top2)
        lay.addLayout(inputs)
        lay.addWidget(self.flags_label)
        lay.addWidget(self.summary_label)
        lay.addWidget(splitter(Qt.Vertical, split, gal, stretch=(1, 0), sizes=(520, 130)), 1)
        lay.addWidget(self.job_bar())
        self._update_buttons()

    # ------------------------------------------------------------------ dataset, versions
    def on_dataset(self, ds) -> None:
        self.ds = ds
        self.model = None
        self.accepted = False
        self.kinds = []
        self.syntheses, self.originals = [], []
        self._chosen = {}
        self.clear_message()
        self._refresh_inputs()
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

    # ------------------------------------------------------------------ inputs
    def _refresh_inputs(self) -> None:
        """List the stored segmentations and range maps; choose the defaults: the segmentation and range map
        offered by their panels for this dataset, else the latest reviewed segmentation and the latest range
        map that is not flat."""
        from ...core import rangemap as R
        from ...core import segment as S
        self._seg_info, self._rm_info = {}, {}
        for combo in (self.seg_combo, self.rm_combo):
            combo.blockSignals(True)
            combo.clear()
        try:
            if self.ds is None:
                return
            for v in reversed(self.ds.derived_versions(S.PRODUCT)):
                try:
                    i = S.segmentation_inputs(self.ds.load_derived(S.PRODUCT, v))
                except BTFStudioError as exc:
                    self.seg_combo.addItem(f"v{v}: unreadable ({exc})", None)
                    continue
                self._seg_info[v] = i
                self.seg_combo.addItem(f"v{v}: {i['clusters']} clusters, "
                                       + (f"reviewed by {i['reviewer']}" if i["reviewed"] else "NOT reviewed"), v)
            if not self._seg_info:
                self.seg_combo.addItem("none: Fit segments the dataset first", None)
            for v in reversed(self.ds.derived_versions("range_map")):
                try:
                    i = R.range_map_inputs(self.ds.load_derived("range_map", v))
                except BTFStudioError as exc:
                    self.rm_combo.addItem(f"v{v}: unreadable ({exc})", None)
                    continue
                self._rm_info[v] = i
                self.rm_combo.addItem(f"v{v}: {i['method']}, " + ("FLAT (no relief)" if i["flat"] else
                                                                   f"relief {i['height_ptp_px']:.3g} px"), v)
            if not self._rm_info:
                self.rm_combo.addItem("none: Fit estimates one (head-on view)", None)
            seg = self.ctx.offered_version("segmentation", self.ds)
            if seg is None or (not self._seg_info.get(seg, {}).get("reviewed")
                               and any(i["reviewed"] for i in self._seg_info.values())):
                seg = S.default_version(self.ds)
            rm = self.ctx.offered_version("range_map", self.ds)
            if rm is None:
                good = [v for v, i in self._rm_info.items() if not i["flat"]]
                rm = max(good) if good else (max(self._rm_info) if self._rm_info else None)
            if self._chosen.get("segmentation") in self._seg_info:     # what was picked here stays picked
                seg = self._chosen["segmentation"]
            if self._chosen.get("range_map") in self._rm_info:
                rm = self._chosen["range_map"]
            for combo, v in ((self.seg_combo, seg), (self.rm_combo, rm)):
                j = combo.findData(v) if v is not None else -1
                if j >= 0:
                    combo.setCurrentIndex(j)
        finally:
            for combo in (self.seg_combo, self.rm_combo):
                combo.blockSignals(False)
            self._update_flags()

    def segmentation_version(self) -> int | None:
        return self.seg_combo.currentData()

    def range_map_version(self) -> int | None:
        return self.rm_combo.currentData()

    def input_problems(self) -> list[str]:
        """What looks wrong with the chosen inputs: a flat range map; an unreviewed segmentation while a
        reviewed one exists."""
        out = []
        rm = self._rm_info.get(self.range_map_version()) if self.range_map_version() is not None else None
        if rm is not None and rm["flat"]:
            out.append(f"range map v{rm['version']} is flat ({rm['method']}, heights span "
                       f"{rm['height_ptp_px']:.3g} px): the model would have no relief")
        sv = self.segmentation_version()
        seg = self._seg_info.get(sv) if sv is not None else None
        reviewed = [v for v, i in self._seg_info.items() if i["reviewed"]]
        if seg is not None and not seg["reviewed"] and reviewed:
            out.append(f"segmentation v{sv} is not reviewed, but v{max(reviewed)} is")
        return out

    def _update_flags(self) -> None:
        probs = self.input_problems() if self.ds is not None else []
        self.flags_label.setText(("⚠ " + "; ".join(probs) + ".") if probs else "")
        self.flags_label.setVisible(bool(probs))

    def _inputs_changed(self, which: str) -> None:
        combo = self.seg_combo if which == "segmentation" else self.rm_combo
        self._chosen[which] = combo.currentData()
        self._update_flags()
        if self.model is None:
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
        try:
            d = self.ds.load_derived(name, version)
            model = load_btf_model(d.path)
        except (BTFStudioError, KeyError, ValueError) as exc:
            self.show_error(exc, f"Loading {name} v{version}")
            return
        self._show_model(model, accepted=True)
        i = self.version_combo.findData(f"{name}/{int(version)}")
        if i >= 0:
            self.version_combo.setCurrentIndex(i)

    def _init_kinds_from_segmentation(self) -> None:
        from ...core import segment as S
        self.kinds = []
        if self.ds is not None and self.ds.has_derived(S.PRODUCT):
            try:
                seg, _ = S.load_segmentation(self.ds, self.segmentation_version())
            except BTFStudioError as exc:
                self.show_error(exc, "Loading the segmentation")
                self._reps = []
                return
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
        """(kinds, options, inputs) of the next fit or accept (``inputs``: the chosen segmentation and range map
        versions), or None (said in the message bar) when the CAR orders are bad."""
        try:
            return ((list(self.kinds) if self.kinds else self.kind_combo.currentData()), self.options(),
                    {"segmentation_version": self.segmentation_version(),
                     "range_map_version": self.range_map_version()})
        except InputError as exc:
            self.show_error(exc, f"MRF {what}")
            return None

    def _inputs_ok(self, confirm) -> bool:
        """Whether to go ahead with the chosen inputs: with a problem (flat range map, unreviewed segmentation
        while a reviewed one exists), ``confirm=True`` goes ahead, ``False`` refuses, None asks (a dialog) when
        the panel is visible and refuses otherwise. A refusal is said in the message bar."""
        probs = self.input_problems()
        if not probs:
            return True
        if confirm is None:
            from PySide6.QtWidgets import QMessageBox
            confirm = self.isVisible() and QMessageBox.question(
                self, "Models: MRF", "The chosen inputs look wrong:\n\n• " + "\n• ".join(probs)
                + "\n\nFit with them anyway?", QMessageBox.Yes | QMessageBox.No, QMessageBox.No) == QMessageBox.Yes
        if not confirm:
            self.show_message("Not fitted: " + "; ".join(probs) + ". Choose other inputs above, or confirm.",
                              "warning")
            return False
        self.ctx.log("MRF fit with inputs confirmed despite: " + "; ".join(probs), "warning")
        return True

    def fit(self, confirm: bool | None = None):
        """Fit with the kinds chosen per subspace and the chosen inputs, as a preview (not stored); returns the
        Job (None when refused: bad settings, or doubtful inputs not confirmed, see :meth:`_inputs_ok`)."""
        if self.ds is None:
            return None
        args = self._fit_args("fit")
        if args is None or not self._inputs_ok(confirm):
            return None
        kinds, o, inp = args
        return self.run_job(fit_btf_model, str(self.ds.path), kinds, options=o, save=False, title="Fit MRF model",
                            what="MRF fit", done=lambda m: self._on_fitted(m, False), **inp)

    def accept(self, confirm: bool | None = None):
        """Store the model with the chosen kinds as a new version; returns the Job.

        A preview fitted with the current settings is stored as it is (only subspaces whose kind was changed
        since are fitted again); otherwise (no preview, a loaded model, settings changed) the model is
        fitted with the current settings and stored."""
        if self.ds is None or (self.model is None and not self.kinds):
            return None
        args = self._fit_args("accept")
        if args is None:
            return None
        kinds, o, inp = args
        m = self.model
        used_inputs = (m.attrs.get("inputs") or {}) if m is not None else {}
        used = ((used_inputs.get("segmentation") or {}).get("version"),
                (used_inputs.get("range_map") or {}).get("version"))
        same_inputs = used == (inp["segmentation_version"], inp["range_map_version"]) or (
            inp["range_map_version"] is None and used[0] == inp["segmentation_version"])
        same = m is not None and m.fit_options == o and same_inputs
        if not same and not self._inputs_ok(confirm):
            return None
        if same:
            return self.run_job(save_btf_model, str(self.ds.path), m, kinds, title="Accept MRF model",
                                what="MRF accept", done=lambda s: self._on_fitted(s, True))
        return self.run_job(fit_btf_model, str(self.ds.path), kinds, options=o, save=True, title="Accept MRF model",
                            what="MRF fit", done=lambda s: self._on_fitted(s, True), **inp)

    def _on_fitted(self, model, accepted: bool) -> None:
        if accepted:
            a = model.attrs
            self.ctx.log(f"MRF model stored as {model.path.parent.name} v{int(model.path.name)}: "
                         f"{a['model_bytes']} bytes, compression {a['compression']:.0f}:1")
            self._refresh_versions()
            self._refresh_inputs()          # the fit may have stored a segmentation or range map
            self.ctx.offer("model", {"path": str(model.path), "kind": model.kind,
                                     "dataset": str(Path(self.ds.path).resolve())})
            self.show_message(f"Stored {model.path.parent.name} v{int(model.path.name)}: {size_text_of(model)}; "
                              f"{self._inputs_text(model)}.", "success")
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
            if sub is None:
                eta = "–"
            elif getattr(sub, "tiled", False) or not sub.levels:
                eta = "tiled"            # no MRF reproduced this subspace: its seamless tiles stand for it
            else:
                eta = "/".join(str(getattr(m, "eta", len(getattr(m, "a", [])))) for m in sub.levels[0])
            self.table.setItem(k, 4, QTableWidgetItem(eta))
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
            parts.append(f"{a['model_bytes'] / 1024:.1f} KB · compression {a['compression']:.0f}:1 "
                         f"of the 8-bit raw data")
        else:
            parts.append(f"preview (not stored): Accept stores it · {size_text_of(m)}")
        parts.append(self._inputs_text(m))
        if changed:
            parts.append(f"kinds changed for {len(changed)} subspace(s): Fit to preview")
        n_reg = sum(bool(s.regularised) for s in m.subspaces)
        if n_reg:
            parts.append(f"{n_reg} regularised")
        self.summary_label.setText(" · ".join(parts))

    @staticmethod
    def _inputs_text(m) -> str:
        """'from segmentation v2 (reviewed by Ada), range map v3 (dct)' — what the model was fitted from."""
        inp = m.attrs.get("inputs") or {}
        seg, rm = inp.get("segmentation"), inp.get("range_map")
        if not inp:
            v = m.attrs.get("segmentation_version")
            return f"from segmentation v{v}, range map v{m.attrs.get('range_map_version')}" if v else "inputs not recorded"
        s = (f"from segmentation v{seg['version']} (" + (f"reviewed by {seg['reviewer']}" if seg.get("reviewed")
                                                          else "not reviewed") + ")") if seg else "no segmentation"
        r = (f"range map v{rm['version']} ({rm.get('method')}" + (", FLAT" if rm.get("flat") else "") + ")") if rm \
            else "no range map (no relighting)"
        return f"{s}, {r}"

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
            sub = self.model.subspaces[k]
            rows = parameter_rows(sub)
            self.params_table.setRowCount(len(rows))
            for r, row in enumerate(rows):
                for c, text in enumerate(row):
                    it = QTableWidgetItem(text)
                    it.setToolTip(text)
                    self.params_table.setItem(r, c, it)
            head = describe_subspace(sub).split("\n", 1)[0]
            kl = (" · K-L transform T = " + np.array2string(sub.kl.T, precision=3, suppress_small=True)
                  .replace("\n", "")) if sub.kl is not None else ""
            self.params_label.setText(f"Subspace {k} · representative {self._rep_text(self._reps[k])} · {head}{kl}")
            self.params_label.setToolTip(describe_subspace(sub))
        else:
            self.params_table.setRowCount(0)
            self.params_label.setText(f"Subspace {k}: not fitted yet")
        if k < len(self.originals):
            self.original_view.set_image(display.to_display(self.originals[k], self.stops))
        self.synthesis_view.set_image(display.to_display(self.syntheses[k], self.stops)
                                      if k < len(self.syntheses) else None)
        self.pair_label.setText(f"subspace {k}: original representative | synthesis (seed "
                                f"{self.synth_seed_spin.value()}{', relit' if self.relight_check.isChecked() else ''})")

    def update_controls(self) -> None:
        self._update_buttons()

    def params_text(self) -> str:
        """The parameters of the subspace shown, as text (the table's rows, tab-separated; for copying)."""
        rows = ["\t".join(PARAM_COLUMNS)]
        for r in range(self.params_table.rowCount()):
            rows.append("\t".join(self.params_table.item(r, c).text() for c in range(self.params_table.columnCount())))
        return self.params_label.text() + "\n" + "\n".join(rows)

    def _update_buttons(self) -> None:
        self.fit_button.setEnabled(self.ds is not None and not self.busy)
        self.accept_button.setEnabled(self.model is not None and not self.busy)
        self.reseed_button.setEnabled(self.model is not None)


PANEL = ModelsMRFPanel
