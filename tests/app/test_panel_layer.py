"""The thin layer every panel shares: the form helpers (app/forms.py) and Panel.run_job (busy state, the
panel's own job bar with progress, ETA and Cancel, failure and cancellation)."""
from __future__ import annotations

import threading
import time

import pytest
from PySide6.QtCore import Qt
from PySide6.QtWidgets import QFormLayout, QGridLayout, QHBoxLayout, QPushButton, QVBoxLayout, QWidget

pytestmark = pytest.mark.gui


def _steps(n, delay=0.0, fail_at=None, gate=None, progress=None):
    for i in range(n):
        if gate is not None:
            gate.wait(10)
        if delay:
            time.sleep(delay)
        if fail_at == i:
            raise ValueError(f"broke at {i}")
        progress.update(i + 1, n, f"step {i + 1}")
    return n


@pytest.fixture
def panel(qtbot, ctx):
    from btfstudio.app.panels.base import Panel

    class Probe(Panel):
        TITLE = "Probe"

        def __init__(self, ctx):
            super().__init__(ctx)
            self.button = QPushButton("Run")
            self.calls = []
            lay = QVBoxLayout(self)
            lay.addWidget(self.button)
            lay.addWidget(self.job_bar())
            self.update_controls()

        def update_controls(self):
            self.calls.append(self.running())
            self.button.setEnabled(not self.running())

    p = Probe(ctx)
    qtbot.addWidget(p)
    p.show()
    qtbot.waitExposed(p)
    return p


def test_spin_box_and_combo_box(qapp):
    from btfstudio.app.forms import combo_box, spin_box
    s = spin_box(8, 1024, 256, tooltip="bins", suffix=" px")
    assert type(s).__name__ == "QSpinBox" and (s.minimum(), s.maximum(), s.value()) == (8, 1024, 256)
    assert s.toolTip() == "bins" and s.suffix() == " px"
    d = spin_box(0.0, 5.0, 1.0, step=0.25, special="flat")
    assert type(d).__name__ == "QDoubleSpinBox" and d.singleStep() == 0.25 and d.specialValueText() == "flat"
    assert spin_box(0, 10).value() == 0                             # default: the minimum
    assert type(spin_box(0, 1, 0, decimals=4)).__name__ == "QDoubleSpinBox"
    c = combo_box([("dct", "Poisson"), ("fc", "Frankot")], current="fc", tooltip="method")
    assert c.currentData() == "fc" and c.currentText() == "Frankot" and c.count() == 2 and c.toolTip() == "method"
    plain = combo_box(["a", "b"])
    assert plain.currentData() == "a" and plain.itemText(1) == "b"


def test_add_row_in_each_layout(qtbot):
    from btfstudio.app.forms import add_row, spin_box
    w = QWidget()
    qtbot.addWidget(w)
    box, grid, form = QHBoxLayout(), QGridLayout(), QFormLayout()
    a = add_row(box, "A", spin_box(0, 9, 1), tooltip="tip")
    assert box.count() == 2 and box.itemAt(0).widget().text() == "A" and box.itemAt(1).widget() is a
    assert a.toolTip() == "tip"
    g0 = add_row(grid, "first", spin_box(0, 9))
    g1 = add_row(grid, "second", spin_box(0, 9))
    g2 = add_row(grid, "beside", spin_box(0, 9), row=1, col=2)
    assert grid.itemAtPosition(0, 1).widget() is g0 and grid.itemAtPosition(1, 1).widget() is g1
    assert grid.itemAtPosition(1, 2).widget().text() == "beside" and grid.itemAtPosition(1, 3).widget() is g2
    f = add_row(form, "F", spin_box(0, 9))
    assert form.rowCount() == 1 and form.itemAt(0, QFormLayout.FieldRole).widget() is f
    with pytest.raises(TypeError):
        add_row(object(), "x", spin_box(0, 1))


def test_run_job_busy_state_and_job_bar(qtbot, panel):
    p = panel
    gate = threading.Event()
    got = []
    job = p.run_job(_steps, 50, 0.002, gate=gate, title="probe job", done=got.append)
    assert p.job is job and p.running() and not p.button.isEnabled()
    bar = p.job_bar()
    assert bar.isVisible() and bar.job is job and "probe job" in bar.title_label.text()
    gate.set()
    qtbot.waitUntil(lambda: job.fraction > 0.1, timeout=30000)
    assert 0 < bar.bar.value() <= 1000 and bar.eta_label.text().startswith("ETA ")
    assert job.wait(30)
    assert got == [50] and not p.running() and p.button.isEnabled() and p.job is job   # the last job stays
    assert bar.isHidden()
    assert p.calls[-1] is False and True in p.calls


def test_run_job_failure_is_logged_and_handed_over(qtbot, panel, ctx):
    p = panel
    failed, cancelled = [], []
    job = p.run_job(_steps, 10, fail_at=2, title="probe job", what="probing", failed=failed.append,
                    cancelled=cancelled.append, done=lambda r: pytest.fail("done after a failure"))
    assert job.wait(30)
    assert len(failed) == 1 and "broke at 2" in str(failed[0]) and cancelled == []
    assert any(lvl == "error" and "probing failed: broke at 2" in msg for _, lvl, msg, _ in ctx.records)
    assert p.button.isEnabled() and not p.job_bar().isVisible()


def test_cancel_from_the_panel_job_bar(qtbot, panel, ctx):
    p = panel
    failed, cancelled = [], []
    gate = threading.Event()
    job = p.run_job(_steps, 10_000, 0.001, gate=gate, title="long probe", failed=failed.append,
                    cancelled=cancelled.append)
    gate.set()
    qtbot.waitUntil(lambda: job.fraction > 0.001, timeout=30000)
    qtbot.mouseClick(p.job_bar().cancel_button, Qt.LeftButton)
    assert job.wait(30)
    assert len(cancelled) == 1 and failed == [] and job.state == "cancelled"
    assert not any("long probe failed" in msg for _, _, msg, _ in ctx.records)
    assert p.button.isEnabled() and p.job_bar().isHidden()


def test_slots_keep_jobs_apart(qtbot, panel):
    p = panel
    gate = threading.Event()
    main = p.run_job(_steps, 5, gate=gate, title="main")
    side = p.run_job(_steps, 3, title="side", slot="side_job", bar=False)
    assert p.job is main and p.side_job is side and p.job_bar().job is main
    assert side.wait(30) and p.running() and not p.running("side_job")
    gate.set()
    assert main.wait(30) and not p.running()
