"""The Models panel, reflectance part: fit LM / PLM / PLM-C and compare them with the original (thesis ch. 8).

* **Fit** runs :func:`btfstudio.core.models.reflectance.fitting.fit_model_path` in a background job (progress,
  ETA, cancel; an interrupted fit resumes) with the chosen kind, clusters, iteration budget and seed.
* The **MAE curve** over the reflectance fields (thesis fig. 8.5) of every stored model: LM blue,
  PLM red, PLM-C orange (:func:`~btfstudio.core.models.reflectance.fitting.stored_curves`), with axes,
  ticks and a legend.
* Every model's **size on disk and compression** (raw 8-bit data of the views it models / model) is shown
  beside it, and a model larger than the raw data is said to be.
* **Views** chooses the reflectance fields fitted (default all); what a model was fitted on is shown.
* **Original and models side by side** for the chosen view and light (or the worst image of the
  chosen view), with the per-image MAE of each model.

All computation is in :mod:`btfstudio.core.models.reflectance`.
"""
from __future__ import annotations

import numpy as np
from PySide6.QtCore import Qt
from PySide6.QtGui import QColor
from PySide6.QtWidgets import (QComboBox, QGridLayout, QGroupBox, QHBoxLayout, QLabel, QLineEdit, QPushButton,
                               QSizePolicy, QVBoxLayout, QWidget)

from ...core.colour import to_srgb8
from ...core.models.reflectance.choices import DOMAINS
from ...core.models.reflectance.options import OPTIONS, PLMCOptions
from ...core.errors import BTFStudioError, InputError
from ...core.options import as_dict
from ..forms import SEED_MAX, add_row, caption, combo_box, spin_box, splitter
from ..widgets import CurvePlot, ImageCanvas, size_text
from .base import Panel

COLOURS = {"LM": QColor(40, 90, 220), "PLM": QColor(220, 40, 40), "PLM-C": QColor(230, 150, 20)}
KIND_NAMES = {"lm": "LM", "plm": "PLM", "plmc": "PLM-C"}
KINDS = (("plm", "PLM (LM + mappings)"), ("plmc", "PLM-C (clustered)"), ("lm", "LM (one lobe)"))


def mae_plot(parent=None) -> CurvePlot:
    """The MAE-per-reflectance-field plot (thesis fig. 8.5): view index on x, MAE of 8-bit sRGB on y."""
    p = CurvePlot(parent, x_label="reflectance field (view index)", y_label="MAE",
                  colours=COLOURS, empty_text="no fitted model: press Fit", min_height=110)
    p.setObjectName("mae_plot")
    return p


def model_size(model) -> dict:
    """``bytes`` on disk, ``raw_bytes`` of the views it models (8-bit), ``compression`` (raw / model) of a
    stored reflectance model; ``text``: e.g. '41.2 KiB, 1.8:1' or '... 0.71:1: LARGER than the raw data'."""
    from ...core.models.reflectance.evaluate import disk_bytes
    nbytes = disk_bytes(model.path) if getattr(model, "path", None) else None
    raw = model.attrs.get("raw_bytes")
    if not nbytes:
        return {"bytes": None, "raw_bytes": raw, "compression": None, "text": "size unknown"}
    c = raw / nbytes if raw else None
    text = f"{size_text(nbytes)}" + (f", {c:.2g}:1" if c else "")
    if c is not None and c < 1:
        text += ": LARGER than the raw data"
    return {"bytes": nbytes, "raw_bytes": raw, "compression": c, "text": text}


class ModelsReflectancePanel(Panel):
    """Fit reflectance models and compare them with the original images."""

    TITLE = "Models: reflectance"
    ORDER = 50
    DESCRIPTION = "One-lobe Lafortune (LM), polynomial (PLM) and clustered (PLM-C) models: fit, MAE, compare"
    #: the options the controls start from (PLM-C's hold every kind's); those it does not show are passed as they are
    DEFAULTS = PLMCOptions()

    def __init__(self, ctx, parent=None):
        super().__init__(ctx, parent)
        self.ds = None
        self.models: dict = {}
        self.sizes: dict = {}
        self.last_result: dict | None = None
        self._build()
        self.follow_dataset()

    # ------------------------------------------------------------------ layout
    def _build(self) -> None:
        top = QHBoxLayout()
        d = self.DEFAULTS
        self.kind_combo = add_row(top, "Model", combo_box(KINDS))
        self.clusters_spin = add_row(top, "Clusters", spin_box(
            2, 4096, d.clusters, tooltip="PLM-C clusters per reflectance field (thesis: 256)"))
        self.refine_spin = add_row(top, "Refine", spin_box(
            0, 10, d.refine, tooltip="rounds of joint lobe/mapping refinement for PLM and PLM-C "
                              "(0 = the thesis's two-step estimate; each round costs about one LM fit)"))
        labels = {"both": "both", "linear": "least squares", "encoded": "8-bit L2", "encoded-l1": "8-bit L1"}
        self.domain_combo = add_row(top, "in", combo_box(
            [(m, labels[m]) for m in sorted(DOMAINS, key=lambda m: m != d.refine_domain)], current=d.refine_domain,
            tooltip="how refinement refits the lobes: plain least squares (as the LM stage), on the 8-bit codes "
                    "the MAE measures (L2 or reweighted L1), or both, keeping the better per pixel (twice the cost)"))
        top2 = QHBoxLayout()
        self.iter_spin = add_row(top2, "LM iterations", spin_box(1, 500, d.max_iter, name="iter_spin"))
        self.seed_spin = add_row(top2, "Seed", spin_box(0, SEED_MAX, d.seed, name="seed_spin"))
        from ..quality import connect_quality, quality_combo
        self.quality_combo = add_row(top2, "Quality", quality_combo("fit plm"))
        connect_quality(self, self.quality_combo, lambda t: t in ("fit lm", "fit plm", "fit plmc"))
        self.views_edit = add_row(top2, "Views", QLineEdit(""), tooltip=(
            "which reflectance fields (view indices) to fit, e.g. 0-7,12; empty: all views"))
        self.views_edit.setObjectName("views_edit")
        self.views_edit.setPlaceholderText("all")
        self.views_edit.setMaximumWidth(140)
        self.fit_button = QPushButton("Fit")
        self.fit_button.clicked.connect(lambda: self.run_fit())
        top2.addWidget(self.fit_button)
        top2.addStretch(1)
        for w, n in ((self.kind_combo, "kind_combo"), (self.clusters_spin, "clusters_spin"),
                     (self.refine_spin, "refine_spin"), (self.domain_combo, "domain_combo")):
            w.setObjectName(n)
        self.persist(self.kind_combo, self.clusters_spin, self.refine_spin, self.domain_combo, self.iter_spin,
                     self.seed_spin)

        self.status_label = caption("open a dataset")
        self.status_label.setObjectName("status_label")
        self.plot = mae_plot()

        cmp_box = QGroupBox("Original and models")
        cl = QVBoxLayout(cmp_box)
        sel = QHBoxLayout()
        sel.addWidget(QLabel("View"))
        self.view_combo = QComboBox()
        self.view_combo.currentIndexChanged.connect(lambda _i: self.update_comparison())
        sel.addWidget(self.view_combo, 1)
        sel.addWidget(QLabel("Light"))
        self.light_combo = QComboBox()
        self.light_combo.currentIndexChanged.connect(lambda _i: self.update_comparison())
        sel.addWidget(self.light_combo, 1)
        cl.addLayout(sel)
        grid = QGridLayout()
        self.canvases = {}
        self.captions = {}
        for col, name in enumerate(("original", "LM", "PLM", "PLM-C")):
            cap = QLabel(name)
            cap.setAlignment(Qt.AlignCenter)
            cap.setWordWrap(True)
            # the captions carry MAE figures of different lengths: they must not widen their column
            cap.setSizePolicy(QSizePolicy.Ignored, QSizePolicy.Preferred)
            grid.setColumnStretch(col, 1)
            cv = ImageCanvas(min_size=90)
            cv.placeholder = "not fitted" if name != "original" else "no dataset"
            grid.addWidget(cap, 0, col)
            grid.addWidget(cv, 1, col)
            self.canvases[name] = cv
            self.captions[name] = cap
        grid.setRowStretch(1, 1)
        cl.addLayout(grid, 1)
        pw = QWidget()
        pl = QVBoxLayout(pw)
        pl.setContentsMargins(0, 0, 0, 0)
        pl.addWidget(QLabel("MAE per reflectance field (eq. 8.15 on 8-bit sRGB; thesis fig. 8.5)"))
        pl.addWidget(self.plot, 1)

        lay = QVBoxLayout(self)
        lay.setContentsMargins(4, 4, 4, 4)
        lay.addLayout(top)
        lay.addLayout(top2)
        lay.addWidget(self.status_label)
        lay.addWidget(self.job_bar())
        lay.addWidget(splitter(Qt.Vertical, pw, cmp_box, stretch=(1, 2), sizes=(230, 400)), 1)

    # ------------------------------------------------------------------ dataset
    def on_dataset(self, ds) -> None:
        self.ds = ds
        self.view_combo.blockSignals(True)
        self.light_combo.blockSignals(True)
        self.view_combo.clear()
        self.light_combo.clear()
        if ds is not None:
            for v, (t, p) in enumerate(ds.views.angles_deg):
                self.view_combo.addItem(f"{v}: θ {t:.0f}°, φ {p:.0f}°", v)
            for l, (t, p) in enumerate(ds.lights.angles_deg):
                self.light_combo.addItem(f"{l}: θ {t:.0f}°, φ {p:.0f}°", l)
            self.light_combo.setCurrentIndex(int(np.argmin(np.abs(ds.lights.angles_deg[:, 0] - 45))))
        self.view_combo.blockSignals(False)
        self.light_combo.blockSignals(False)
        self.reload_models()

    def reload_models(self) -> None:
        from ...core.models.reflectance.fitting import stored_curves
        from ...core.models.reflectance.model import load_model
        self.models = {}
        if self.ds is None:
            self.plot.set_curves({})
            self.status_label.setText("open a dataset")
            self.update_comparison()
            return
        for kind in ("lm", "plm", "plmc"):
            if self.ds.has_derived(f"model-{kind}"):
                try:
                    self.models[kind] = load_model(self.ds.path, kind)
                except BTFStudioError as exc:
                    self.ctx.log(f"model-{kind}: {exc}")
        curves = stored_curves(self.ds)
        self.plot.set_curves({k: (curves.get(k + "_views", range(len(v))), v)
                              for k, v in curves.items() if not k.endswith("_views")})
        parts = []
        self.sizes = {}
        for k, m in self.models.items():
            a = m.attrs
            sz = self.sizes[k] = model_size(m)
            n_l = len(a.get("lights", [])) or self.ds.n_lights
            parts.append(f"<b>{KIND_NAMES[k]}</b>: MAE {a.get('mae', float('nan')):.4f}, {sz['text']}, fitted on "
                         f"{len(a.get('view_indices', []))} views × {n_l} lights"
                         + (f", mask {a['mask']}" if a.get("mask") not in (None, "none") else ""))
        bigger = [KIND_NAMES[k] for k, z in self.sizes.items() if z["compression"] is not None and z["compression"] < 1]
        txt = "; ".join(parts) if parts else "no fitted model"
        if bigger:
            txt += (f". <span style='color:#a00000'>{' and '.join(bigger)} "
                    f"{'is' if len(bigger) == 1 else 'are'} larger than the 8-bit raw data it models</span> "
                    "(few lights: per-pixel parameters cost more than the images)")
        self.status_label.setText(txt)
        self.update_comparison()

    # ------------------------------------------------------------------ fitting
    def quality_target(self) -> str:
        return f"fit {self.kind_combo.currentData()}"

    def set_controls(self, options: dict) -> None:
        """Show fit options (a quality preset or a trade point) in the controls: the kind (of the applied
        target), clusters, refinement rounds and domain, LM iterations."""
        target = getattr(self, "applied_target", None)
        if target and target.startswith("fit "):
            i = self.kind_combo.findData(target.split()[1])
            if i >= 0:
                self.kind_combo.setCurrentIndex(i)
            self.applied_target = None
        for key, spin in (("clusters", self.clusters_spin), ("refine", self.refine_spin), ("max_iter", self.iter_spin)):
            if key in options:
                spin.setValue(int(options[key]))
        if "refine_domain" in options:
            i = self.domain_combo.findData(options["refine_domain"])
            if i >= 0:
                self.domain_combo.setCurrentIndex(i)

    def options(self, kind: str):
        """The options of a ``kind`` fit the controls say (the others as :attr:`DEFAULTS`)."""
        cls = OPTIONS[kind]
        shown = {"seed": self.seed_spin.value(), "max_iter": self.iter_spin.value(), "clusters": self.clusters_spin.value(),
                 "refine": self.refine_spin.value(), "refine_domain": self.domain_combo.currentData()}
        values = {k: v for k, v in as_dict(self.DEFAULTS).items() if k in cls.__dataclass_fields__}
        values.update({k: v for k, v in shown.items() if k in cls.__dataclass_fields__})
        return cls(**values)

    def run_fit(self, kind: str | None = None, **overrides):
        """Start a fit of ``kind`` (default: the combo's) as a background job; returns the job."""
        from ...core.models.reflectance.fitting import fit_model_path
        if self.ds is None:
            self.status_label.setText("open a dataset first")
            return None
        kind = kind or self.kind_combo.currentData()
        try:
            views = self.views()
        except InputError as exc:
            self.show_error(exc, "Reflectance fit")
            return None
        if views is not None and "views" not in overrides:
            overrides["views"] = views
        self.status_label.setText(f"fitting {kind}…")
        return self.run_job(fit_model_path, self.ds.path, kind, options=self.options(kind), title=f"fit {kind}",
                            done=self._on_done,
                            failed=lambda exc: self.status_label.setText(f"fit failed: {exc}"),
                            cancelled=lambda _e: self.status_label.setText("fit cancelled (run Fit again to resume)"),
                            **overrides)

    def views(self) -> list[int] | None:
        """The view indices typed in *Views* (None: all); InputError when they do not parse or are out of range."""
        text = self.views_edit.text().strip()
        if not text or text.lower() == "all":
            return None
        out = []
        try:
            for part in text.replace(" ", "").split(","):
                if "-" in part:
                    a, b = (int(x) for x in part.split("-", 1))
                    out += list(range(a, b + 1))
                elif part:
                    out.append(int(part))
        except ValueError:
            raise InputError("Views", "view indices like 0-7,12 (or empty for all)", repr(text)) from None
        n = self.ds.n_views if self.ds is not None else 0
        bad = [v for v in out if not 0 <= v < n]
        if bad or not out:
            raise InputError("Views", f"view indices in 0..{n - 1}", repr(text))
        return sorted(set(out))

    def cancel(self) -> None:
        self.cancel_job()

    def update_controls(self) -> None:
        self.fit_button.setEnabled(not self.running())

    def _on_done(self, result) -> None:
        model = result.get("model")
        result = dict(result)
        result.pop("model", None)
        self.last_result = result
        self.ctx.log(f"fit {result['kind']}: MAE {result['mae']:.4f}, compression {result.get('compression', 0):.2f}:1")
        self.reload_models()
        if model is not None and getattr(model, "path", None):
            self.ctx.offer("model", {"path": str(model.path), "kind": result["kind"],
                                     "dataset": str(self.ds.path.resolve())})

    # ------------------------------------------------------------------ comparison
    def update_comparison(self) -> None:
        from ...core.models.reflectance.evaluate import mae_image
        if self.ds is None or self.view_combo.count() == 0:
            for cv in self.canvases.values():
                cv.set_image(None)
            return
        v = int(self.view_combo.currentData())
        l = int(self.light_combo.currentData())
        orig = self.ds.read_image(v, l, allow_missing=True)
        self.canvases["original"].set_image(to_srgb8(np.nan_to_num(orig)))
        images = {}
        lm_label = "LM"
        if "lm" in self.models:
            images["LM"] = self.models["lm"]
        elif "plm" in self.models:
            # without an LM model, show PLM's lobes without their mappings: the plain LM when PLM was
            # fitted in the thesis's two steps, refined lobes otherwise (say so)
            images["LM"] = ("lm-of", self.models["plm"])
            if int(self.models["plm"].attrs.get("settings", {}).get("refine", 0) or 0) > 0:
                lm_label = "PLM lobes (refined, no mapping)"
        if "plm" in self.models:
            images["PLM"] = self.models["plm"]
        if "plmc" in self.models:
            images["PLM-C"] = self.models["plmc"]
        for name in ("LM", "PLM", "PLM-C"):
            src = images.get(name)
            if src is None:
                self.canvases[name].set_image(None)
                self.captions[name].setText(name)
                continue
            lm_only = isinstance(src, tuple)
            m = src[1] if lm_only else src
            vi = m.attrs.get("view_indices", list(range(m.n_views)))
            if v not in vi:
                self.canvases[name].set_image(None)
                self.captions[name].setText(f"{name} (view not modelled)")
                continue
            k = vi.index(v)
            img = m.lm_images(k, [l])[0] if lm_only else m.image(k, l)
            self.canvases[name].set_image(to_srgb8(img))
            label = lm_label if name == "LM" else name
            kind = {"LM": "lm", "PLM": "plm", "PLM-C": "plmc"}[name]
            sz = self.sizes.get(kind if not lm_only else "plm", {}).get("text", "")
            self.captions[name].setText(f"<b>{label}</b>  MAE {mae_image(orig, img):.4f}"
                                        + (f"<br>{sz}" if sz and not lm_only else ""))


PANEL = ModelsReflectancePanel
