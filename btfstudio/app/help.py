"""The workstation's getting-started page (Help ▸ Getting started, and the empty Data panel's link).

:data:`WORKFLOW` is the README's workflow table (``tests/app/test_help.py`` checks that they agree): each
step with the panel that does it and the command that does the same from the shell. The page shows it
with a link per panel (a click shows that panel), then how the panels hand results on and how the
image views are used.
"""
from __future__ import annotations

import html

from PySide6.QtCore import Qt, Signal
from PySide6.QtWidgets import QDialog, QDialogButtonBox, QTextBrowser, QVBoxLayout

#: (step, panel title or "", command) in workflow order: the README's table "The workflow".
WORKFLOW = [
    ("virtual materials with ground truth", "Materials",
     "btfstudio simulate --preset leather --size 128 --directions bonn81 --out leather.btfd"),
    ("rig: simulated devices, resumable capture", "Capture",
     "btfstudio rig-sim, btfstudio capture --sim --plan sparse --out session (--resume)"),
    ("raw decoding and rectification", "Rectify", "btfstudio rectify session --size 128 --out ds.btfd"),
    ("exchange formats", "Data",
     "btfstudio info SRC (before import), btfstudio import {utia,ubo2003,ubo2014} SRC --out ds.btfd, "
     "btfstudio export ds.btfd --format utia --out DST"),
    ("browse images and ABRDFs", "Data", "btfstudio gui ds.btfd, btfstudio info ds.btfd --json"),
    ("range maps", "Range maps", "btfstudio rangemap ds.btfd --view 0,0 --method dct --robust"),
    ("segmentation into subspaces", "Segmentation", "btfstudio segment ds.btfd --clusters auto"),
    ("reflectance models", "Models: reflectance", "btfstudio fit {lm,plm,plmc} ds.btfd"),
    ("probabilistic models", "Models: MRF", "btfstudio fit {car2d,car3d,gmrf} ds.btfd"),
    ("synthesis from a model", "",
     "btfstudio synth ds.btfd/derived/model-plm/001 --view 30,0 --light 45,90 --size 256 --out a.png"),
    ("materials on 3D objects", "Compare",
     "btfstudio render ds.btfd --source plm --mesh armrest --camera 60,250 --light 40,140,600 --size 1280x720 "
     "--out a.png (--scene s.json)"),
    ("blind comparison sessions", "Sessions",
     "btfstudio session new design.json --out s.sqlite, session run s.sqlite --observer P01 (or --simulate "
     "obs.json), session analyse s.sqlite --report rep, session export s.sqlite --csv"),
    ("many materials, many machines", "Batch",
     "btfstudio batch plan.toml --scheduler local:4 (or tcp://HOST:PORT; fit, rectify, segment take --scheduler "
     "too)"),
]


def page_html(panels=None) -> str:
    """The getting-started page as HTML; panels in ``panels`` (sidebar titles) become links ``panel:TITLE``."""
    have = set(panels or [p for _, p, _ in WORKFLOW if p])
    rows = []
    for i, (step, panel, cmd) in enumerate(WORKFLOW, 1):
        if panel and panel in have:
            cell = f'<a href="panel:{html.escape(panel)}">{html.escape(panel)}</a>'
        else:
            cell = html.escape(panel) or "<i>command line</i>"
        rows.append(f"<tr><td>{i}</td><td>{html.escape(step)}</td><td>{cell}</td>"
                    f"<td><code>{html.escape(cmd)}</code></td></tr>")
    return f"""
<h2>Getting started with BTF Studio</h2>
<p>A day's work goes down the sidebar: make or capture a sample, rectify it into a dataset, analyse it
(range map, segmentation) and fit models. Each panel runs the same computation as the command beside it,
as a background job with its own progress bar, ETA and <b>Cancel</b> in the panel; a long job that is
cancelled or interrupted <b>resumes</b> where it stopped when it is run again.</p>
<h3>The workflow</h3>
<table border="1" cellspacing="0" cellpadding="4">
<tr><th>#</th><th>step</th><th>panel</th><th>command</th></tr>
{''.join(rows)}
</table>
<h3>Results are handed on</h3>
<ul>
<li><b>Materials</b>: the material you preview (preset, size, seed) is offered to <b>Capture</b>'s simulated rig;
<i>Simulate dataset</i> makes a dataset with ground truth directly and opens it.</li>
<li><b>Capture</b>: the session you captured is offered to <b>Rectify</b>, with a matching output dataset
beside it.</li>
<li><b>Rectify</b>: the dataset it writes (white-balanced colour by default) is opened for every analysis
panel.</li>
<li><b>Range maps</b> and <b>Segmentation</b> store versions in the dataset; the model panels let you pick
which versions a fit uses (the reviewed segmentation by default), warn about doubtful inputs (a flat range
map, an unreviewed segmentation when a reviewed one exists) and record them in the model
(<code>btfstudio info DATASET/derived/model-KIND/NNN</code> shows them).</li>
</ul>
<h3>Images and plots</h3>
<ul>
<li>Mouse wheel zooms, a left drag pans, a double click fits the picture to its pane again (at an integer
zoom, so small textures keep square pixels); the line under each picture reads the pixel under the
cursor. Right click: fit, 1:1, save or copy the picture.</li>
<li>Scalar maps (heights, errors, ground-truth parameters) carry a colour bar with their units.</li>
</ul>
<h3>Where to start</h3>
<ol>
<li>No rig at hand? Open <b>Materials</b>, pick a preset and press <i>Simulate dataset</i> (sparse directions
take seconds).</li>
<li>Or open an existing dataset (<i>File ▸ Open dataset</i>, Ctrl+O) or import a UTIA / UBO2003 / UBO2014 source
(<i>File ▸ Import</i>, Ctrl+I) in <b>Data</b>.</li>
<li>Without a display, <code>btfstudio demo --quick</code> runs the whole pipeline headless and writes a report.</li>
</ol>
"""


class GettingStartedDialog(QDialog):
    """The getting-started page in a non-modal window; a click on a panel's name emits :attr:`panel_requested`."""

    panel_requested = Signal(str)

    def __init__(self, parent=None, panels=None):
        super().__init__(parent)
        self.setWindowTitle("Getting started — BTF Studio")
        self.setObjectName("getting_started")
        self.resize(900, 640)
        self.setModal(False)
        lay = QVBoxLayout(self)
        self.browser = QTextBrowser()
        self.browser.setObjectName("help_browser")
        self.browser.setOpenLinks(False)
        self.browser.anchorClicked.connect(self._on_link)
        self.browser.setHtml(page_html(panels))
        lay.addWidget(self.browser, 1)
        box = QDialogButtonBox(QDialogButtonBox.Close)
        box.rejected.connect(self.close)
        lay.addWidget(box)
        self.setAttribute(Qt.WA_DeleteOnClose, False)

    def _on_link(self, url) -> None:
        s = url.toString()
        if s.startswith("panel:"):
            self.panel_requested.emit(s[len("panel:"):])
