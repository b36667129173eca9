"""The Segmentation panel: cluster the BTF into subspaces and review the result (thesis ch. 6, 7.1).

* **Run** segments the current dataset in a background job (:func:`btfstudio.core.segment.segment_path`)
  with the chosen number of clusters (0 = auto), bins and seed; every stored version is listed and
  can be loaded.
* The **cluster index** is drawn as thesis fig. 6.2: lights down, views across, one distinct colour
  per cluster. Hovering shows a cell's image, angles and cluster; a click selects the cell (Ctrl+click
  adds or removes cells, Shift+click selects the cell's whole cluster) and keeps its image shown.
* The **representatives** are a gallery of thumbnails framed in their cluster colour; a click makes
  that cluster current.
* Editing (all undoable, Ctrl+Z / Ctrl+Shift+Z): move the selected cells to another (or a new)
  cluster, merge another cluster into the current one, split the current cluster by K-means, make the
  clicked image the representative of its cluster.
* **Save reviewed version** stores a new version with the reviewer's name, the time, the note and the
  list of edits; earlier versions stay.

All computation is in :mod:`btfstudio.core.segment` (the review model is
:class:`~btfstudio.core.segment.SegmentationReview`).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from PySide6.QtCore import QSize, Qt
from PySide6.QtGui import QColor, QIcon, QKeySequence, QPixmap, QShortcut
from PySide6.QtWidgets import (QComboBox, QFormLayout, QGridLayout, QGroupBox, QHBoxLayout, QLabel, QLineEdit,
                               QListView, QListWidget, QListWidgetItem, QMessageBox, QPlainTextEdit,
                               QPushButton, QVBoxLayout, QWidget)

from ...core import display
from ...core import segment as S
from ...core.errors import BTFStudioError
from ...core.options import resolve
from ...core.segment.options import SegmentOptions
from ..forms import SEED_MAX, add_row, caption, spin_box, splitter
from ..widgets import ImageCanvas, qimage_from_rgb8
from .base import Panel

NEW_CLUSTER = -1


class SegmentationPanel(Panel):
    """Segment a dataset into subspaces and review the cluster index."""

    TITLE = "Segmentation"
    ORDER = 40
    DESCRIPTION = "Cluster the images into subspaces (Lab histograms, K-means) and review the cluster index"
    #: the options the controls start from (those it does not show are passed as they are)
    DEFAULTS = SegmentOptions()

    def __init__(self, ctx, parent=None):
        super().__init__(ctx, parent)
        self.ds = None
        self.review: S.SegmentationReview | None = None
        self.version: int | None = None
        self.selection: set[tuple[int, int]] = set()
        self.current: tuple[int, int] | None = None
        self.hovered: tuple[int, int] | None = None
        self.cell = 4
        self.stops = 0.0
        self._thumbs: dict = {}
        self._build()
        self.follow_dataset()

    # ------------------------------------------------------------------ layout
    def _build(self) -> None:
        top = QHBoxLayout()
        d = self.DEFAULTS
        self.clusters_spin = add_row(top, "Clusters (0 = auto)", spin_box(
            0, 64, 0 if d.clusters == "auto" else int(d.clusters),
            tooltip="0: D from splitting the cluster of largest inner variance (6.2)", name="clusters_spin"))
        self.bins_spin = add_row(top, "Bins", spin_box(8, 1024, d.bins, name="bins_spin"))
        from ..quality import connect_quality, quality_combo
        self.quality_combo = add_row(top, "Quality", quality_combo("segment"))
        connect_quality(self, self.quality_combo, lambda t: t == "segment")
        self.seed_spin = add_row(top, "Seed", spin_box(0, SEED_MAX, d.seed, name="seed_spin"))
        self.run_button = QPushButton("Run segmentation")
        self.run_button.clicked.connect(lambda: self.run_segmentation())
        top.addWidget(self.run_button)
        top.addSpacing(16)
        top.addWidget(QLabel("Version"))
        self.version_combo = QComboBox()
        self.version_combo.setObjectName("version_combo")
        self.version_combo.setMinimumContentsLength(24)
        self.version_combo.setSizeAdjustPolicy(QComboBox.AdjustToMinimumContentsLengthWithIcon)
        self.version_combo.activated.connect(self._on_version_chosen)
        top.addWidget(self.version_combo, 1)
        self.persist(self.clusters_spin, self.bins_spin, self.seed_spin)

        # centre: index picture + info
        centre = QWidget()
        cl = QVBoxLayout(centre)
        cl.setContentsMargins(0, 0, 0, 0)
        self.summary_label = caption("No segmentation")
        cl.addWidget(self.summary_label)
        self.index_canvas = ImageCanvas(x_label="view index", y_label="light index", min_size=160)
        self.index_canvas.setObjectName("index_canvas")
        self.index_canvas.placeholder = "no segmentation: run one"
        self.index_canvas.setFocusPolicy(Qt.StrongFocus)  # so Ctrl+Z reaches the panel after a click
        self.index_canvas.value_text = self._readout
        self.index_canvas.pixel_hovered.connect(self._on_hover)
        self.index_canvas.pixel_clicked.connect(self._on_click)
        cl.addWidget(self.index_canvas, 1)
        self.hover_label = caption(" ")
        self.hover_label.setObjectName("hover_label")
        cl.addWidget(self.hover_label)

        # right: image preview, clusters, edits, save (a splitter: the cluster list grows with the pane)
        pv = QWidget()
        pl = QVBoxLayout(pv)
        pl.setContentsMargins(0, 0, 0, 0)
        self.preview_label = caption("image")
        pl.addWidget(self.preview_label)
        self.preview = ImageCanvas(min_size=90)
        self.preview.placeholder = "hover or click a cell"
        pl.addWidget(self.preview, 1)
        cw = QWidget()
        cwl = QVBoxLayout(cw)
        cwl.setContentsMargins(0, 0, 0, 0)
        cwl.addWidget(QLabel("Clusters (id: images · representative); ids stay until Renumber"))
        self.cluster_list = QListWidget()
        self.cluster_list.setObjectName("cluster_list")
        self.cluster_list.setMinimumHeight(60)
        self.cluster_list.currentRowChanged.connect(lambda _r: self._update_buttons())
        cwl.addWidget(self.cluster_list, 1)

        edit = QGroupBox("Edit")
        g = QGridLayout(edit)
        g.setVerticalSpacing(3)
        self.selection_label = QLabel("no cells selected")
        g.addWidget(self.selection_label, 0, 0, 1, 2)
        self.other_combo = QComboBox()
        self.other_combo.setObjectName("other_combo")
        self.other_combo.setToolTip("the other cluster of Move and Merge")
        g.addWidget(QLabel("other:"), 0, 2, Qt.AlignRight)
        g.addWidget(self.other_combo, 0, 3, 1, 3)
        self.reassign_button = QPushButton("Move to other")
        self.reassign_button.setToolTip("move the selected cells to the other cluster (or a new one)")
        self.reassign_button.clicked.connect(lambda: self.reassign_selection())
        g.addWidget(self.reassign_button, 1, 0, 1, 2)
        self.merge_button = QPushButton("Merge other in")
        self.merge_button.setToolTip("merge the other cluster into the current one (the current keeps its id)")
        self.merge_button.clicked.connect(lambda: self.merge_clusters())
        g.addWidget(self.merge_button, 1, 2, 1, 2)
        self.select_cluster_button = QPushButton("Select cluster")
        self.select_cluster_button.setToolTip("select every cell of the current cluster")
        self.select_cluster_button.clicked.connect(self._select_current_cluster)
        g.addWidget(self.select_cluster_button, 1, 4, 1, 2)
        self.split_button = QPushButton("Split into")
        self.split_button.clicked.connect(lambda: self.split_cluster())
        g.addWidget(self.split_button, 2, 0, 1, 2)
        self.split_spin = spin_box(2, 16, 2, suffix=" parts")
        g.addWidget(self.split_spin, 2, 2)
        self.split_seed = spin_box(0, SEED_MAX, 0, prefix="seed ")
        g.addWidget(self.split_seed, 2, 3)
        self.rep_button = QPushButton("Set representative")
        self.rep_button.setToolTip("make the clicked image the representative of its cluster")
        self.rep_button.clicked.connect(lambda: self.set_representative())
        g.addWidget(self.rep_button, 2, 4, 1, 2)
        self.undo_button = QPushButton("Undo")
        self.undo_button.clicked.connect(self.undo)
        self.redo_button = QPushButton("Redo")
        self.redo_button.clicked.connect(self.redo)
        self.renumber_button = QPushButton("Renumber")
        self.renumber_button.setToolTip("close the gaps left by emptied clusters (ids 0..D-1); saving does it too")
        self.renumber_button.clicked.connect(lambda: self.renumber())
        g.addWidget(self.undo_button, 3, 0, 1, 2)
        g.addWidget(self.redo_button, 3, 2, 1, 2)
        g.addWidget(self.renumber_button, 3, 4, 1, 2)

        save = QGroupBox("Review")
        f = QFormLayout(save)
        self.reviewer_edit = QLineEdit(str(self.ctx.settings.value("segmentation/reviewer", "") or ""))
        self.reviewer_edit.setObjectName("reviewer_edit")
        self.reviewer_edit.setPlaceholderText("your name (needed to save)")
        self.reviewer_edit.textChanged.connect(lambda _t: self._update_buttons())
        f.addRow("Reviewer", self.reviewer_edit)
        self.note_edit = QPlainTextEdit()
        self.note_edit.setPlaceholderText("note on this review")
        self.note_edit.setMaximumHeight(52)
        self.note_edit.textChanged.connect(self._on_note)
        f.addRow("Note", self.note_edit)
        self.save_button = QPushButton("Save reviewed version")
        self.save_button.clicked.connect(lambda: self.save_review())
        f.addRow(self.save_button)
        right = QWidget()
        rl = QVBoxLayout(right)
        rl.setContentsMargins(0, 0, 0, 0)
        rl.addWidget(splitter(Qt.Vertical, pv, cw, stretch=(2, 3), sizes=(200, 260)), 1)
        rl.addWidget(edit)
        right.setMinimumWidth(300)

        # bottom: representatives gallery
        gal = QWidget()
        gl = QVBoxLayout(gal)
        gl.setContentsMargins(0, 0, 0, 0)
        gl.addWidget(QLabel("Representatives (image nearest each cluster centre; frame = cluster colour)"))
        self.gallery = QListWidget()
        self.gallery.setObjectName("gallery")
        self.gallery.setViewMode(QListView.IconMode)
        self.gallery.setIconSize(QSize(72, 72))
        self.gallery.setFlow(QListView.LeftToRight)
        self.gallery.setWrapping(False)
        self.gallery.setMovement(QListView.Static)
        self.gallery.setMinimumHeight(60)
        self.gallery.currentRowChanged.connect(self._on_gallery)
        gl.addWidget(self.gallery, 1)

        split = splitter(Qt.Horizontal, centre, right, stretch=(3, 2), sizes=(640, 480))
        bottom = splitter(Qt.Horizontal, gal, save, stretch=(3, 2), sizes=(640, 480))
        vsplit = splitter(Qt.Vertical, split, bottom, stretch=(1, 0), sizes=(540, 140))
        lay = QVBoxLayout(self)
        lay.setContentsMargins(4, 4, 4, 4)
        lay.addLayout(top)
        lay.addWidget(vsplit, 1)
        lay.addWidget(self.job_bar())

        for seq, fn in ((QKeySequence.Undo, self.undo), (QKeySequence.Redo, self.redo),
                        (QKeySequence("Ctrl+Shift+Z"), self.redo)):
            sc = QShortcut(seq, self)
            sc.setContext(Qt.WidgetWithChildrenShortcut)
            sc.activated.connect(fn)
        self._update_buttons()

    # ------------------------------------------------------------------ dataset and versions
    def on_dataset(self, ds) -> None:
        self.ds = ds
        self.review = None
        self.version = None
        self.selection.clear()
        self.current = self.hovered = None
        self._thumbs.clear()
        self.stops = 0.0
        self.clear_message()
        self._refresh_versions()
        if ds is not None and ds.has_derived(S.PRODUCT):
            v = self.ctx.offered_version("segmentation", ds)
            self.load_version(v if v is not None else S.default_version(ds))
        else:
            self._refresh()

    def _refresh_versions(self) -> None:
        self.version_combo.clear()
        if self.ds is None:
            return
        for v in reversed(self.ds.derived_versions(S.PRODUCT)):
            try:
                self.version_combo.addItem(S.version_label(self.ds.load_derived(S.PRODUCT, v)), v)
            except BTFStudioError as exc:
                self.version_combo.addItem(f"v{v}: unreadable ({exc})", v)
        if self.version is not None:
            i = self.version_combo.findData(self.version)
            if i >= 0:
                self.version_combo.setCurrentIndex(i)

    def _on_version_chosen(self, i: int) -> None:
        v = self.version_combo.itemData(i)
        if v is not None and v != self.version:
            if self.review is not None and self.review.modified and not self._confirm_discard():
                self._refresh_versions()
                return
            self.load_version(int(v))

    def _confirm_discard(self) -> bool:
        if not self.isVisible():
            return True
        r = QMessageBox.question(self, "Segmentation", "Discard the unsaved edits of this review?")
        return r == QMessageBox.Yes

    def load_version(self, version: int | None) -> bool:
        """Load a stored segmentation version (None = latest) for review; offer it to the model panels. A
        damaged version gives a message naming its file (and False); the panel keeps what it showed."""
        try:
            seg, d = S.load_segmentation(self.ds, version)
        except BTFStudioError as exc:
            self.show_error(exc, f"Loading segmentation v{version}" if version else "Loading the segmentation")
            self._refresh_versions()
            self._refresh()
            return False
        self.version = d.version
        self.review = S.SegmentationReview(seg, base_version=d.version, stable_ids=True)
        self.review.listeners.append(lambda _r: self._refresh())
        self.note_edit.blockSignals(True)
        self.note_edit.setPlainText("")
        self.note_edit.blockSignals(False)
        self.selection.clear()
        self.current = None
        V, L = seg.shape
        self.cell = max(1, min(8, 480 // max(V, L)))
        self._auto_stops(seg)
        self._refresh_versions()
        self._refresh()
        self.ctx.log(f"segmentation v{d.version} loaded: {seg.n_clusters} clusters "
                     f"(PCA estimate {seg.clusters_pca}, splitting estimate {seg.clusters_split})")
        self.ctx.offer("segmentation", {"dataset": str(Path(self.ds.path).resolve()), "version": int(d.version)})
        return True

    def _auto_stops(self, seg) -> None:
        imgs = [self.ds.read_image(int(v), int(l), allow_missing=True) for v, l in seg.representatives[:8]]
        self.stops = display.auto_exposure(np.stack(imgs)) if imgs else 0.0

    # ------------------------------------------------------------------ running
    def quality_target(self) -> str:
        return "segment"

    def set_controls(self, options: dict) -> None:
        """Show segmentation options (a quality preset or a trade point): the bins (the pixel step, restarts
        and dimensionality estimate have no control and reach the job through :attr:`DEFAULTS`)."""
        if "bins" in options:
            self.bins_spin.setValue(int(options["bins"]))

    def options(self) -> SegmentOptions:
        """The segmentation options the controls say (the others as :attr:`DEFAULTS`)."""
        k = self.clusters_spin.value()
        return resolve(SegmentOptions, self.DEFAULTS, clusters="auto" if k == 0 else k, bins=self.bins_spin.value(),
                       seed=self.seed_spin.value())

    def run_segmentation(self, clusters: int | None = None):
        """Segment the current dataset in a job; returns the Job (None without a dataset)."""
        if self.ds is None:
            return None
        o = self.options()
        if clusters is not None:
            o = resolve(SegmentOptions, o, clusters="auto" if int(clusters) == 0 else int(clusters))
        return self.run_job(S.segment_path, str(self.ds.path), options=o, title="Segmentation", what="segmentation",
                            done=self.load_version)

    # ------------------------------------------------------------------ picture and lists
    def cell_position(self, view: int, light: int):
        """Widget position of the centre of cell (view, light) in the index picture (for tests)."""
        c = self.cell
        return self.index_canvas.pixel_to_widget(light * c + c // 2, view * c + c // 2).toPoint()

    def _cell_at(self, row: int, col: int):
        if self.review is None or row < 0:
            return None
        V, L = self.review.shape
        v, l = col // self.cell, row // self.cell
        return (v, l) if 0 <= v < V and 0 <= l < L else None

    def _picture(self) -> np.ndarray:
        r = self.review
        c = self.cell
        img = S.index_image(r.index, c, grid=c >= 5)
        for v, l in self.selection:
            blk = img[l * c:(l + 1) * c, v * c:(v + 1) * c]
            if c >= 3:
                blk[0, :] = blk[-1, :] = blk[:, 0] = blk[:, -1] = (0, 0, 0)
                blk[1:-1, 1:-1] = 255 - (255 - blk[1:-1, 1:-1]) // 3
            else:
                blk[:] = 255 - blk
        for v, l in r.representatives:
            if c >= 5:
                blk = img[l * c:(l + 1) * c, v * c:(v + 1) * c]
                m = c // 2
                blk[m - 1:m + 1, m - 1:m + 1] = (255, 255, 255)
        return img

    def _refresh(self) -> None:
        r = self.review
        if r is None:
            self.index_canvas.set_image(None)
            self.summary_label.setText("No segmentation" if self.ds is not None else "No dataset open")
            self.cluster_list.clear()
            self.other_combo.clear()
            self.gallery.clear()
            self.preview.set_image(None)
            self._update_buttons()
            return
        b = r.base
        live = r.live_clusters()
        d = self.ds.load_derived(S.PRODUCT, self.version) if self.version is not None else None
        reviewed = d is not None and d.attrs.get("reviewed")
        self.summary_label.setText(
            f"v{self.version}" + (f" (reviewed by {d.attrs.get('reviewer')})" if reviewed else " (not reviewed)")
            + f": {len(live)} clusters · PCA estimate (F = {b.params.get('energy', 0.9)}) "
            f"{b.clusters_pca} · splitting estimate {b.clusters_split}"
            + (f" · {len(r.edits)} unsaved edit(s)" if r.modified else "")
            + (f" · ids {', '.join(map(str, live))} (gaps: Renumber or Save closes them)" if r.has_gaps else ""))
        self.index_canvas.set_image(self._picture())
        if self.index_canvas._scale[0] != 1.0 / self.cell:
            self.index_canvas.set_axis_scale(1.0 / self.cell, origin=(-0.5, -0.5))
        colours = S.cluster_colours(r.n_clusters)
        sizes = r.sizes()
        cur = self.current_cluster()
        other = self.other_combo.currentData()
        self.cluster_list.blockSignals(True)
        self.cluster_list.clear()
        self.other_combo.clear()
        for c in live:
            icon = self._swatch(colours[c])
            v, l = r.representatives[c]
            it = QListWidgetItem(icon, f"{c}: {sizes[c]} images · representative v{v} l{l}")
            it.setData(Qt.UserRole, int(c))
            self.cluster_list.addItem(it)
            self.other_combo.addItem(icon, f"cluster {c}", c)
        self.other_combo.addItem("new cluster", NEW_CLUSTER)
        self._set_current_cluster(cur if cur in live else (live[0] if live else None))
        self.cluster_list.blockSignals(False)
        if other is not None:
            i = self.other_combo.findData(other)
            self.other_combo.setCurrentIndex(i if i >= 0 else 0)
        self._refresh_gallery(colours)
        self._show_cell(self.current)
        if self.hovered is not None:          # the hover label follows the edit (the cell's cluster may have changed)
            self.hover_label.setText(self._describe(*self.hovered))
        self._update_buttons()

    # ------------------------------------------------------------------ clusters by id
    def current_cluster(self) -> int | None:
        """The id of the cluster selected in the list (ids are stable: not the row)."""
        it = self.cluster_list.currentItem()
        return None if it is None else int(it.data(Qt.UserRole))

    def _set_current_cluster(self, c) -> None:
        for row in range(self.cluster_list.count()):
            if int(self.cluster_list.item(row).data(Qt.UserRole)) == c:
                self.cluster_list.setCurrentRow(row)
                return

    def cluster_ids(self) -> list[int]:
        """The ids listed, in order."""
        return [int(self.cluster_list.item(r).data(Qt.UserRole)) for r in range(self.cluster_list.count())]

    def _readout(self, row: int, col: int) -> str:
        cell = self._cell_at(row, col)
        return "" if cell is None else self._describe(*cell)

    @staticmethod
    def _swatch(rgb) -> QIcon:
        pm = QPixmap(14, 14)
        pm.fill(QColor(int(rgb[0]), int(rgb[1]), int(rgb[2])))
        return QIcon(pm)

    def _thumb(self, v: int, l: int, rgb) -> QIcon:
        key = (int(v), int(l), tuple(int(x) for x in rgb))
        if key not in self._thumbs:
            img = self.ds.read_image(int(v), int(l), allow_missing=True)
            step = max(1, max(img.shape[:2]) // 64)
            pic = display.to_display(img[::step, ::step], self.stops)
            up = max(1, 64 // max(pic.shape[:2]))
            if up > 1:  # small images: enlarge, nearest neighbour
                pic = np.repeat(np.repeat(pic, up, axis=0), up, axis=1)
            framed = np.empty((pic.shape[0] + 6, pic.shape[1] + 6, 3), np.uint8)
            framed[:] = np.asarray(rgb, np.uint8)
            framed[3:-3, 3:-3] = pic
            self._thumbs[key] = QIcon(QPixmap.fromImage(qimage_from_rgb8(framed)))
        return self._thumbs[key]

    def _refresh_gallery(self, colours) -> None:
        r = self.review
        self.gallery.blockSignals(True)
        self.gallery.clear()
        for c in r.live_clusters():
            v, l = r.representatives[c]
            it = QListWidgetItem(self._thumb(v, l, colours[c]), f"{c}")
            it.setData(Qt.UserRole, int(c))
            it.setToolTip(self._describe(int(v), int(l)))
            self.gallery.addItem(it)
        self.gallery.blockSignals(False)

    def _describe(self, v: int, l: int) -> str:
        tv, pv = self.ds.views.angles_deg[v]
        tl, pl = self.ds.lights.angles_deg[l]
        c = self.review.cluster_of(v, l)
        rep = tuple(self.review.representatives[c]) == (v, l)
        return (f"view {v} (θ {tv:.0f}°, φ {pv:.0f}°) · light {l} (θ {tl:.0f}°, φ {pl:.0f}°) · cluster {c}"
                + (" · representative" if rep else ""))

    def _show_cell(self, cell) -> None:
        if cell is None or self.review is None:
            return
        v, l = cell
        self.preview.set_image(display.to_display(self.ds.read_image(v, l, allow_missing=True), self.stops))
        self.preview_label.setText(self._describe(v, l))

    def update_controls(self) -> None:
        self._update_buttons()

    def _update_buttons(self) -> None:
        r = self.review
        have = r is not None
        self.run_button.setEnabled(self.ds is not None and not self.running())
        self.reassign_button.setEnabled(have and bool(self.selection))
        self.select_cluster_button.setEnabled(have)
        self.merge_button.setEnabled(have and len(r.live_clusters()) > 1)
        self.renumber_button.setEnabled(have and r.has_gaps)
        self.split_button.setEnabled(have and r.base.features is not None)
        self.rep_button.setEnabled(have and self.current is not None)
        self.undo_button.setEnabled(have and r.can_undo)
        self.redo_button.setEnabled(have and r.can_redo)
        named = bool(self.reviewer_edit.text().strip())
        self.save_button.setEnabled(have and named)
        self.save_button.setToolTip("store the review as a new version" if named else
                                    "enter the reviewer's name to save")
        n = len(self.selection)
        self.selection_label.setText(f"{n} cell(s) selected" if n else "no cells selected")

    # ------------------------------------------------------------------ interaction
    def _on_hover(self, row: int, col: int) -> None:
        """The preview follows the mouse over the index; off the picture it returns to the clicked cell."""
        cell = self._cell_at(row, col)
        if cell == self.hovered:
            return
        self.hovered = cell
        if cell is None:
            self.hover_label.setText(" ")
            self._show_cell(self.current)
            return
        self.hover_label.setText(self._describe(*cell))
        self._show_cell(cell)

    def _on_click(self, row: int, col: int) -> None:
        from PySide6.QtWidgets import QApplication
        cell = self._cell_at(row, col)
        if cell is None:
            return
        mods = QApplication.keyboardModifiers()
        if mods & Qt.ShiftModifier:
            c = self.review.cluster_of(*cell)
            self.selection = {tuple(map(int, x)) for x in np.argwhere(self.review.index == c)}
        elif mods & Qt.ControlModifier:
            self.selection ^= {cell}
        else:
            self.selection = {cell}
        self.select_cell(*cell, keep_selection=True)

    def select_cell(self, view: int, light: int, *, keep_selection: bool = False) -> None:
        """Make (view, light) the clicked cell: show its image, make its cluster current."""
        cell = (int(view), int(light))
        if not keep_selection:
            self.selection = {cell}
        self.current = cell
        self._set_current_cluster(self.review.cluster_of(*cell))
        self.index_canvas.set_image(self._picture())
        self._show_cell(cell)
        self._update_buttons()

    def _select_current_cluster(self) -> None:
        c = self.current_cluster()
        if self.review is None or c is None:
            return
        self.selection = {tuple(map(int, x)) for x in np.argwhere(self.review.index == c)}
        self.index_canvas.set_image(self._picture())
        self._update_buttons()

    def _on_gallery(self, row: int) -> None:
        if self.review is None or row < 0:
            return
        c = int(self.gallery.item(row).data(Qt.UserRole))
        self._set_current_cluster(c)
        v, l = self.review.representatives[c]
        self.current = (int(v), int(l))
        self._show_cell(self.current)
        self._update_buttons()

    def _on_note(self) -> None:
        if self.review is not None:
            self.review.note = self.note_edit.toPlainText()

    def _guard(self, fn, *args):
        try:
            return fn(*args)
        except BTFStudioError as exc:
            self.show_message(f"Segmentation review: {exc}", "warning")
            return None

    def reassign_selection(self, cluster: int | None = None):
        """Move the selected cells to ``cluster`` (default: the 'other cluster' choice; -1 = new)."""
        if self.review is None or not self.selection:
            return None
        target = self.other_combo.currentData() if cluster is None else int(cluster)
        if target == NEW_CLUSTER:
            target = self.review.n_clusters
        cells = sorted(self.selection)
        res = self._guard(self.review.reassign, cells, target)
        if res is not None:
            self.ctx.log(f"moved {len(cells)} cell(s) to cluster {res}")
        return res

    def merge_clusters(self, current: int | None = None, other: int | None = None):
        """Merge ``other`` (default: the 'other cluster' choice) into ``current`` (default: the list's)."""
        if self.review is None:
            return None
        a = self.current_cluster() if current is None else int(current)
        b = self.other_combo.currentData() if other is None else int(other)
        if b == NEW_CLUSTER:
            return None
        res = self._guard(self.review.merge, a, b)
        if res is not None:
            self._set_current_cluster(res)
        return res

    def split_cluster(self, cluster: int | None = None, k: int | None = None, seed: int | None = None):
        """Split ``cluster`` (default: the current one) into ``k`` parts by K-means."""
        if self.review is None:
            return None
        c = self.current_cluster() if cluster is None else int(cluster)
        k = self.split_spin.value() if k is None else int(k)
        seed = self.split_seed.value() if seed is None else int(seed)
        return self._guard(self.review.split, c, k, seed)

    def set_representative(self, cell=None):
        """Make ``cell`` (default: the clicked one) the representative of its cluster."""
        if self.review is None:
            return None
        cell = self.current if cell is None else tuple(int(x) for x in cell)
        if cell is None:
            return None
        c = self.review.cluster_of(*cell)
        self._guard(self.review.set_representative, c, cell)
        return c

    def renumber(self) -> dict:
        """Close the gaps of emptied clusters (ids 0..D-1, undoable); returns {old id: new id}."""
        if self.review is None:
            return {}
        m = self.review.renumber()
        if m:
            self.ctx.log("clusters renumbered: " + ", ".join(f"{a}→{b}" for a, b in m.items() if a != b))
        return m

    def undo(self) -> None:
        if self.review is not None:
            self.review.undo()

    def redo(self) -> None:
        if self.review is not None:
            self.review.redo()

    def save_review(self, reviewer: str | None = None, note: str | None = None):
        """Store the review as a new version; returns the version number (None when refused)."""
        if self.review is None:
            return None
        reviewer = self.reviewer_edit.text() if reviewer is None else reviewer
        if not reviewer.strip():
            self.show_message("Enter the reviewer's name to save the review.", "warning")
            return None
        if note is not None:
            self.note_edit.setPlainText(note)
        v = self._guard(S.save_review, str(self.ds.path), self.review, reviewer, self.note_edit.toPlainText())
        if v is None:
            return None
        self.ctx.settings.setValue("segmentation/reviewer", reviewer.strip())
        self.ctx.log(f"segmentation review saved as v{v} by {reviewer.strip()}")
        self.load_version(v)
        return v


PANEL = SegmentationPanel
