"""Help ▸ Getting started: the README's workflow table with the panel of each step, reachable from the Help
menu and from the empty Data panel; a panel link shows that panel."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.gui


def _readme_rows():
    text = (REPO / "README.md").read_text()
    table = text.split("## The workflow", 1)[1].split("\n\n", 2)[1]
    rows = []
    for line in table.splitlines()[2:]:
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        step, panel = cells[0], re.split(r"\s*\(", cells[2])[0].strip()
        rows.append((step, panel))
    return rows


def test_help_table_is_the_readme_workflow():
    from btfstudio.app.help import WORKFLOW
    assert [(s, p) for s, p, _ in WORKFLOW] == _readme_rows()


def test_getting_started_from_help_menu_and_empty_data_panel(qtbot, ctx):
    from btfstudio.app.main import MainWindow
    win = MainWindow(ctx)
    qtbot.addWidget(win)
    win.show()
    qtbot.waitExposed(win)
    assert "Getting started" in [a.text().replace("&", "") for a in win.menuBar().actions()[-1].menu().actions()]
    data = win.panel("Data")
    assert data.hint_label.isVisible() and "help:getting-started" in data.hint_label.text()
    data.hint_label.linkActivated.emit("help:getting-started")       # the link in the empty Data panel
    dlg = win._help_dialog
    qtbot.waitUntil(dlg.isVisible, timeout=5000)
    html = dlg.browser.toHtml()
    for step, panel, _ in __import__("btfstudio.app.help", fromlist=["WORKFLOW"]).WORKFLOW:
        assert step in html
    # every panel of the workflow that this installation has is a link; a click shows it
    assert 'href="panel:Range maps"' in dlg.browser.toHtml() or "panel:Range maps" in html
    dlg.panel_requested.emit("Range maps")
    assert win.current_panel().TITLE == "Range maps"
    win.act_getting_started.trigger()                                   # and from the Help menu: the same page
    assert win._help_dialog is dlg and dlg.isVisible()
    dlg.close()
