"""The Sessions panel: design a blind comparison session, run it, see the analysis (issue 16).

* **Design** (over the open dataset): the protocol, the sources (the original and every stored model,
  :func:`~btfstudio.core.sessions.design.dataset_sources`), one flat-sample scene (view, light), trials,
  catch and practice trials, balanced or active pairs, seed, blank and time limit. **Save design…**
  writes the JSON that ``btfstudio session new`` reads; **Create session…** renders the stimuli ahead
  in a background job (:func:`~btfstudio.core.sessions.runner.new_session`) and opens the new file.
* **Run**: an observer id, the screen, **Start observer window** (full screen, :mod:`btfstudio.app.observer`;
  the same as ``btfstudio session run S --observer ID``); **Simulate…** answers with the simulated
  observers of a JSON file in a job (``--simulate``).
* **Analysis**: **Analyse** runs :func:`~btfstudio.core.sessions.report.analyse_session` in a job, writes
  the report beside the session file (``NAME.report/``) and shows it; **Export CSV…** writes the answers.
"""
from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import Qt, QUrl
from PySide6.QtGui import QGuiApplication
from PySide6.QtWidgets import (QCheckBox, QComboBox, QFileDialog, QFormLayout, QGroupBox, QHBoxLayout, QLabel,
                               QLineEdit, QListWidget, QListWidgetItem, QPushButton, QSplitter, QTextBrowser,
                               QVBoxLayout, QWidget)

from ...core.errors import BTFStudioError, InputError
from ...core.sessions.analysis import AnalysisOptions
from ...core.sessions.design import PAIR_MODES, PROTOCOLS, DesignOptions, dataset_sources, design_for_dataset
from ..forms import SEED_MAX, add_row, combo_box, spin_box
from .base import Panel

PROTOCOL_LABELS = {"2afc-reference": "2AFC with reference", "2afc-noreference": "2AFC without reference (which is real?)",
                   "rating": "rating 1–5 against the reference"}


def _angles(text: str, what: str) -> tuple[float, float]:
    try:
        a, b = (float(x) for x in text.split(","))
    except ValueError:
        raise InputError(what, "θ,φ in degrees", repr(text)) from None
    return a, b


def offer_scene_renderer() -> None:
    """Register the viewport's 'scene' stimulus renderer (objects in a session; the app may import render)."""
    from ...render.stimuli import register
    register()


def report_dir(session_path) -> Path:
    p = Path(session_path)
    return p.with_name(p.stem + ".report")


class SessionsPanel(Panel):
    """Design, run and analyse blind comparison sessions."""

    TITLE = "Sessions"
    ORDER = 70
    DESCRIPTION = "Blind comparison sessions: design, observer window, simulated observers, JOD analysis"

    def __init__(self, ctx, parent=None):
        super().__init__(ctx, parent)
        self.session_path: Path | None = None
        self.analysis: dict | None = None
        self.observer_window = None
        self.ds_path: Path | None = None
        self._build()
        self.follow_dataset()
        if ctx.dataset is None:
            self.on_dataset(None)

    # ------------------------------------------------------------------ layout
    def _build(self) -> None:
        d = DesignOptions()
        design = QGroupBox("Design (over the open dataset)")
        f = QFormLayout(design)
        self.name_edit = add_row(f, "Name", QLineEdit("session"))
        self.protocol_combo = add_row(f, "Protocol", combo_box([(p, PROTOCOL_LABELS[p]) for p in PROTOCOLS],
                                                               d.protocol))
        self.sources_list = QListWidget()
        self.sources_list.setObjectName("sources_list")
        self.sources_list.setMaximumHeight(110)
        add_row(f, "Sources", self.sources_list, tooltip="the original (the reference) and the stored models")
        row = QHBoxLayout()
        from ...render.mesh import SHAPES
        self.object_combo = add_row(row, "object", combo_box(
            [("", "flat sample")] + [(k, k) for k in SHAPES if k != "plane"], ""),
            tooltip="flat sample: the sample at the view and light; an object: the scene viewport draws it wearing "
                    "each source, the camera at the view, a point light from the light direction at 600 mm")
        self.view_edit = add_row(row, "view", QLineEdit("0,0"), tooltip="view (camera) direction θ,φ in degrees")
        self.light_edit = add_row(row, "light", QLineEdit("45,0"), tooltip="light direction θ,φ in degrees")
        f.addRow("Scene", row)
        row = QHBoxLayout()
        self.trials_spin = add_row(row, "trials", spin_box(1, 10000, d.trials, tooltip="test trials per observer"))
        self.catch_spin = add_row(row, "catch", spin_box(0, 1000, d.catch, tooltip="catch trials per observer"))
        self.practice_spin = add_row(row, "practice", spin_box(0, 100, d.practice, tooltip="practice trials"))
        f.addRow("Per observer", row)
        row = QHBoxLayout()
        self.pairs_combo = combo_box([(p, {"balanced": "balanced pairs", "asap": "active selection (ASAP-style)"}[p])
                                      for p in PAIR_MODES], d.pairs)
        row.addWidget(self.pairs_combo)
        self.seed_spin = add_row(row, "seed", spin_box(0, SEED_MAX, d.seed))
        f.addRow("Pairs", row)
        row = QHBoxLayout()
        self.blank_spin = add_row(row, "blank ms", spin_box(0, 10000, d.blank_ms))
        self.limit_spin = add_row(row, "time limit ms", spin_box(0, 600000, 0, special="none",
                                                                 tooltip="presentation time limit (none: until "
                                                                         "the answer)"))
        f.addRow("Timing", row)
        row = QHBoxLayout()
        self.save_design_button = QPushButton("Save design…")
        self.save_design_button.clicked.connect(lambda: self.save_design_dialog())
        self.create_button = QPushButton("Create session…")
        self.create_button.setToolTip("render every stimulus ahead (headless) and write a session file")
        self.create_button.clicked.connect(lambda: self.create_dialog())
        row.addWidget(self.save_design_button)
        row.addWidget(self.create_button)
        f.addRow(row)
        self.design_hint = QLabel("")
        self.design_hint.setWordWrap(True)
        f.addRow(self.design_hint)

        run = QGroupBox("Session and run")
        g = QFormLayout(run)
        self.session_label = QLabel("No session open")
        self.session_label.setWordWrap(True)
        self.session_label.setTextInteractionFlags(Qt.TextSelectableByMouse)
        open_button = QPushButton("Open…")
        open_button.clicked.connect(lambda: self.open_dialog())
        g.addRow(self.session_label)
        g.addRow("Session file", open_button)
        self.observer_edit = add_row(g, "Observer", QLineEdit())
        self.observer_edit.setPlaceholderText("an id, e.g. P01 (no name)")
        row = QHBoxLayout()
        self.screen_combo = combo_box([(k, f"{k}: {sc.name()} {sc.size().width()}×{sc.size().height()}")
                                       for k, sc in enumerate(QGuiApplication.screens())])
        self.windowed_check = QCheckBox("windowed")
        row.addWidget(self.screen_combo, 1)
        row.addWidget(self.windowed_check)
        g.addRow("Screen", row)
        row = QHBoxLayout()
        self.run_button = QPushButton("Start observer window")
        self.run_button.clicked.connect(lambda: self.start_observer())
        self.simulate_button = QPushButton("Simulate…")
        self.simulate_button.setToolTip("answer with the simulated observers of a JSON file")
        self.simulate_button.clicked.connect(lambda: self.simulate_dialog())
        row.addWidget(self.run_button)
        row.addWidget(self.simulate_button)
        g.addRow(row)
        row = QHBoxLayout()
        self.bootstrap_spin = add_row(row, "bootstrap", spin_box(10, 100000, AnalysisOptions().bootstrap,
                                                                 tooltip="replicates of the bootstrap over observers"))
        self.keep_flagged_check = QCheckBox("keep flagged observers")
        row.addWidget(self.keep_flagged_check)
        g.addRow("Analysis", row)
        row = QHBoxLayout()
        self.analyse_button = QPushButton("Analyse")
        self.analyse_button.clicked.connect(lambda: self.analyse())
        self.export_button = QPushButton("Export CSV…")
        self.export_button.clicked.connect(lambda: self.export_dialog())
        row.addWidget(self.analyse_button)
        row.addWidget(self.export_button)
        g.addRow(row)
        self.summary_label = QLabel("")
        self.summary_label.setWordWrap(True)
        self.summary_label.setObjectName("summary_label")
        g.addRow(self.summary_label)

        left = QWidget()
        ll = QVBoxLayout(left)
        ll.setContentsMargins(0, 0, 0, 0)
        ll.addWidget(design)
        ll.addWidget(run)
        ll.addStretch(1)
        self.report_view = QTextBrowser()
        self.report_view.setObjectName("report_view")
        self.report_view.setOpenExternalLinks(False)
        self.report_view.setPlaceholderText("Analyse a session to see its report here.")
        split = QSplitter(Qt.Horizontal)
        split.addWidget(left)
        split.addWidget(self.report_view)
        split.setStretchFactor(0, 0)
        split.setStretchFactor(1, 1)
        split.setSizes([430, 900])
        lay = QVBoxLayout(self)
        lay.addWidget(split, 1)
        lay.addWidget(self.job_bar())
        self.update_controls()

    # ------------------------------------------------------------------ design
    def on_dataset(self, ds) -> None:
        self.sources_list.clear()
        self.ds_path = None if ds is None else Path(ds.path)
        if ds is None:
            self.design_hint.setText("Open a dataset to design a session over it (or open a session file).")
        else:
            try:
                sources = dataset_sources(ds.path)
            except BTFStudioError as exc:
                sources = [{"id": "original", "kind": "original", "label": "original (measured)"}]
                self.ctx.log(f"Sessions: {exc}", "warning")
            for s in sources:
                it = QListWidgetItem(s["label"])
                it.setData(Qt.UserRole, s)
                it.setFlags(it.flags() | Qt.ItemIsUserCheckable)
                it.setCheckState(Qt.Checked)
                if s["kind"] == "original":
                    it.setFlags(it.flags() & ~Qt.ItemIsUserCheckable)   # the reference is always in
                self.sources_list.addItem(it)
            self.name_edit.setText(f"{ds.material or Path(ds.path).stem} models")
            n = len(sources) - 1
            self.design_hint.setText(f"{n} stored model(s) of {Path(ds.path).name}" if n else
                                     "This dataset has no stored model yet: fit one (Models panels) to compare it.")
        self.update_controls()

    def design_dict(self) -> dict:
        """The design the controls describe (raises InputError for bad angles or too few sources)."""
        if self.ds_path is None:
            raise InputError("Sessions panel", "an open dataset to design over", "none")
        sources = [self.sources_list.item(k).data(Qt.UserRole) for k in range(self.sources_list.count())
                   if self.sources_list.item(k).checkState() == Qt.Checked]
        if len(sources) < 2:
            raise InputError("sources", "the original and at least one model", f"{len(sources)} source(s)")
        opts = DesignOptions(protocol=self.protocol_combo.currentData(), trials=self.trials_spin.value(),
                             pairs=self.pairs_combo.currentData(), catch=self.catch_spin.value(),
                             practice=self.practice_spin.value(), seed=self.seed_spin.value(),
                             blank_ms=self.blank_spin.value(), time_limit_ms=self.limit_spin.value() or None)
        return design_for_dataset(self.ds_path, sources, opts, view=_angles(self.view_edit.text(), "view"),
                                  light=_angles(self.light_edit.text(), "light"), name=self.name_edit.text(),
                                  mesh=self.object_combo.currentData() or None)

    def save_design(self, path) -> Path:
        import json
        from ...core import atomic
        atomic.write_text(path, json.dumps(self.design_dict(), indent=1))
        self.ctx.log(f"design written to {path} (btfstudio session new {path} --out S.sqlite)")
        return Path(path)

    def save_design_dialog(self):
        p, _ = QFileDialog.getSaveFileName(self, "Save session design", "design.json", "JSON (*.json)")
        if p:
            try:
                self.save_design(p)
            except BTFStudioError as exc:
                self.ctx.log(f"Sessions: {exc}", "error")

    def create(self, out, overwrite: bool = False):
        """Create a session file from the controls in a job (stimuli rendered ahead); returns the Job."""
        from ...core.sessions.runner import new_session
        offer_scene_renderer()
        try:
            d = self.design_dict()
        except BTFStudioError as exc:
            self.ctx.log(f"Sessions: {exc}", "error")
            self.design_hint.setText(str(exc))
            return None
        return self.run_job(new_session, d, str(out), overwrite=overwrite, title="Render session stimuli",
                            done=self._on_created, failed=self._on_failed)

    def create_dialog(self):
        p, _ = QFileDialog.getSaveFileName(self, "New session file", "session.sqlite", "Session (*.sqlite)")
        if p:
            return self.create(p, overwrite=Path(p).exists())
        return None

    def _on_created(self, info) -> None:
        self.design_hint.setText(f"created {Path(info['path']).name}")
        self.ctx.log(f"session {info['path']}: {info['conditions']} conditions, {info['stimuli']} stimuli rendered "
                     f"in {info['render_ms']:.0f} ms")
        self.open_session(info["path"])

    # ------------------------------------------------------------------ session file
    def open_session(self, path) -> bool:
        from ...core.sessions.store import open_session
        try:
            with open_session(path) as st:
                info = st.info()
                n_ans = {o["id"]: st.n_answered(o["id"]) for o in st.observers()}
        except BTFStudioError as exc:
            self.ctx.log(f"Sessions: {exc}", "error")
            return False
        self.session_path = Path(path)
        self.session_label.setText(f"{Path(path).name}: “{info['name']}”, {info['protocol']}, {info['conditions']} "
                                   f"conditions, {info['observers']} observers, {info['responses']} answers")
        self.session_label.setToolTip("\n".join(f"{k}: {v} answers" for k, v in n_ans.items()) or str(path))
        rep = report_dir(path) / "index.html"
        if rep.exists():
            self.show_report(rep)
        self.update_controls()
        return True

    def open_dialog(self):
        p, _ = QFileDialog.getOpenFileName(self, "Open session", "", "Session (*.sqlite);;All files (*)")
        if p:
            self.open_session(p)

    # ------------------------------------------------------------------ run
    def start_observer(self, observer: str | None = None, fullscreen: bool | None = None):
        """Open the observer window for ``observer`` (default: the id typed); returns the window."""
        from ..observer import ObserverWindow
        offer_scene_renderer()   # a live session renders at the trials
        obs = (observer or self.observer_edit.text()).strip()
        if self.session_path is None or not obs:
            self.ctx.log("Sessions: open a session and type an observer id first", "warning")
            return None
        full = (not self.windowed_check.isChecked()) if fullscreen is None else fullscreen
        try:
            w = ObserverWindow(self.session_path, obs, screen=self.screen_combo.currentData(), fullscreen=full)
        except BTFStudioError as exc:
            self.ctx.log(f"Sessions: {exc}", "error")
            return None
        w.setAttribute(Qt.WA_DeleteOnClose)
        w.finished.connect(self._on_observer_done)
        self.observer_window = w
        w.open()
        return w

    def _on_observer_done(self, res) -> None:
        self.observer_window = None
        self.ctx.log(f"observer {res['observer']}: {res['answered']} of {res['total']} trials answered")
        if self.session_path is not None:
            self.open_session(self.session_path)

    def simulate(self, observers_json):
        """Answer the session with the simulated observers of ``observers_json`` in a job; returns the Job."""
        from ...core.sessions.runner import simulate_session
        from ...core.sessions.simulate import load_observers
        if self.session_path is None:
            return None
        try:
            pop = load_observers(observers_json)
        except BTFStudioError as exc:
            self.ctx.log(f"Sessions: {exc}", "error")
            return None
        return self.run_job(simulate_session, str(self.session_path), pop, title="Simulated observers",
                            done=self._on_simulated, failed=self._on_failed)

    def simulate_dialog(self):
        p, _ = QFileDialog.getOpenFileName(self, "Simulated observers", "", "JSON (*.json)")
        if p:
            return self.simulate(p)
        return None

    def _on_simulated(self, res) -> None:
        self.ctx.log(f"{res['observers']} simulated observers: {res['responses']} answers stored")
        self.open_session(self.session_path)

    # ------------------------------------------------------------------ analysis
    def analyse(self):
        """Analyse the open session in a job and show the report; returns the Job."""
        from ...core.sessions.report import analyse_session
        if self.session_path is None:
            return None
        opts = AnalysisOptions(bootstrap=self.bootstrap_spin.value(),
                               exclude_flagged=not self.keep_flagged_check.isChecked())
        return self.run_job(analyse_session, str(self.session_path), str(report_dir(self.session_path)), opts,
                            title="Analyse session", done=self._on_analysed, failed=self._on_failed)

    def _on_analysed(self, res) -> None:
        self.analysis = res
        parts = [f"{len(res['observers'])} observers, {res['main_responses']} answers; flagged: "
                 f"{', '.join(res['flagged']) or 'none'}"]
        m = res["metrics"]
        if m.get("spearman_score_texsim") is not None:
            parts.append(f"Spearman {res['score'].upper()} vs texture similarity {m['spearman_score_texsim']:.2f}")
        self.summary_label.setText("; ".join(parts))
        self.show_report(res["report"])
        self.ctx.log(f"session analysed: report {res['report']}")

    def show_report(self, index_html) -> None:
        p = Path(index_html).resolve()
        self.report_view.setSearchPaths([str(p.parent)])
        self.report_view.setSource(QUrl.fromLocalFile(str(p)))

    def export(self, out) -> dict:
        from ...core.sessions.report import export_csv
        from ...core.sessions.store import open_session
        with open_session(self.session_path) as st:
            res = export_csv(st, out)
        self.ctx.log(f"{res['rows']} answers written to {out}")
        return res

    def export_dialog(self):
        if self.session_path is None:
            return
        p, _ = QFileDialog.getSaveFileName(self, "Export answers", str(self.session_path.with_suffix(".csv")),
                                           "CSV (*.csv)")
        if p:
            self.export(p)

    # ------------------------------------------------------------------ state
    def _on_failed(self, exc) -> None:
        self.summary_label.setText(str(exc))

    def update_controls(self) -> None:
        busy = self.running()
        has_ds = self.ds_path is not None
        n_src = self.sources_list.count()
        self.create_button.setEnabled(has_ds and n_src >= 2 and not busy)
        self.save_design_button.setEnabled(has_ds and n_src >= 2)
        has = self.session_path is not None
        for b in (self.run_button, self.simulate_button, self.analyse_button, self.export_button):
            b.setEnabled(has and not busy)

    def shutdown(self) -> None:
        if self.observer_window is not None:
            self.observer_window.close()


PANEL = SessionsPanel
