"""The observer window of a blind comparison session (issue 16).

Full screen on a chosen screen, a neutral grey surround (the design's ``surround`` 8-bit code), the
stimuli drawn at one integer magnification (nearest neighbour, every pixel as rendered):

* 2AFC with reference: the reference above, the two candidates below; ← / → answer;
* 2AFC without reference: two images side by side; ← / → answer;
* rating: the reference left, the stimulus right, keys 1–5.

The run: an instructions screen (the design's text or the protocol's prompt; Space starts), the
practice trials (marked "Practice", stored but never analysed), a "practice over" screen, then the
trials. Between trials a blank grey screen of ``blank_ms``; no key counts before the stimulus is on
screen. With ``time_limit_ms`` the stimuli are replaced by the grey surround after that time and the
answer is still taken (``presented_ms`` and ``timed_out`` are stored). The response time is measured
with a monotonic clock from the stimulus onset to the key press. P or Esc pauses (the trial on screen
is withdrawn and shown again from the start after Space; its ``pauses`` count is stored); Q while
paused closes the window: every answer so far is stored, and running the same observer again resumes
at the first unanswered trial. Each answer is stored in its own transaction
(:class:`~btfstudio.core.sessions.runner.SessionRunner`).
"""
from __future__ import annotations

import time

from PySide6.QtCore import QElapsedTimer, QRect, Qt, QTimer, Signal
from PySide6.QtGui import QColor, QFont, QGuiApplication, QPainter
from PySide6.QtWidgets import QApplication, QWidget

from ..core.sessions.design import KEYS, PROMPTS
from ..core.sessions.runner import SessionRunner
from ..core.sessions.store import open_session
from .widgets import qimage_from_rgb8

__all__ = ["ObserverWindow", "run_observer_window"]

INSTRUCTIONS, BLANK, STIMULUS, RESPONSE, PAUSED, PRACTICE_DONE, DONE = (
    "instructions", "blank", "stimulus", "response", "paused", "practice-done", "done")
RATING_KEYS = {Qt.Key_1: "1", Qt.Key_2: "2", Qt.Key_3: "3", Qt.Key_4: "4", Qt.Key_5: "5"}


class ObserverWindow(QWidget):
    """One observer's run of a session file (see the module doc).

    Signals
    -------
    state_changed(str)
        The new state ('instructions', 'blank', 'stimulus', 'response', 'paused', 'practice-done', 'done').
    answered(int, str)
        A trial index and its stored answer.
    finished(dict)
        When the window closes: {'observer', 'answered', 'total', 'done'}.
    """

    state_changed = Signal(str)
    answered = Signal(int, str)
    finished = Signal(dict)

    def __init__(self, session_path, observer: str, *, name: str | None = None, screen: int | None = None,
                 fullscreen: bool = True, parent=None):
        super().__init__(parent)
        self.setObjectName("observer_window")
        self.store = open_session(session_path)
        self.runner = SessionRunner(self.store, observer, name=name, kind="person")
        self.design = self.store.design
        o = self.design.options
        self.grey = QColor(o.surround, o.surround, o.surround)
        self.text_colour = QColor(230, 230, 230) if o.surround < 140 else QColor(25, 25, 25)
        self.setWindowTitle(f"Session {self.design.name}: observer {observer}")
        self.setCursor(Qt.BlankCursor)
        self.setFocusPolicy(Qt.StrongFocus)
        self.state = INSTRUCTIONS
        self.trial = None
        self.images: dict = {}
        self.frame_ms = None
        self.pauses = 0
        self.shown_at = None
        self.presented_ms = None
        self.timed_out = False
        self._clock = QElapsedTimer()
        self._limit = QTimer(self)
        self._limit.setSingleShot(True)
        self._limit.timeout.connect(self._time_up)
        self._blank = QTimer(self)
        self._blank.setSingleShot(True)
        self._blank.timeout.connect(self._show_trial)
        self._closed = False
        self._screen = screen
        self._fullscreen = fullscreen
        self._last_block = None
        done = self.runner.answered()
        self.resumed = done > 0
        self.message = self._instructions(done)

    # ------------------------------------------------------------------ showing
    def open(self) -> None:
        """Show on the chosen screen, full screen unless windowed."""
        screens = QGuiApplication.screens()
        scr = screens[self._screen] if self._screen is not None and 0 <= self._screen < len(screens) else \
            QGuiApplication.primaryScreen()
        if scr is not None:
            self.setGeometry(scr.geometry())
        if self._fullscreen:
            self.showFullScreen()
        else:
            self.resize(1280, 800) if scr is None else self.resize(min(1280, scr.size().width()),
                                                                     min(800, scr.size().height()))
            self.show()
        if scr is not None and self.windowHandle() is not None:
            self.windowHandle().setScreen(scr)
        self.activateWindow()
        self.setFocus()

    def _instructions(self, done: int) -> str:
        d, o = self.design, self.design.options
        text = d.instructions or PROMPTS[d.protocol]
        lines = [text, "", f"Answer with {KEYS[d.protocol]}.", "Answer as soon as you have decided; there is no "
                 "right or wrong in the comparisons.", "P or Esc pauses."]
        if o.time_limit_ms:
            lines.append(f"The images are shown for {o.time_limit_ms / 1000:.1f} s; you can still answer afterwards.")
        total = self.runner.total
        if done:
            lines += ["", f"Welcome back: {done} of {total} trials are done; the session continues where it stopped."]
        elif o.practice:
            lines += ["", f"The first {o.practice} trials are practice."]
        lines += ["", "Press Space to start."]
        return "\n".join(lines)

    def _set_state(self, s: str) -> None:
        self.state = s
        self.update()
        self.state_changed.emit(s)

    def start(self) -> None:
        """Leave the instructions (or a pause screen) and go to the next trial after a blank."""
        self._next()

    def _next(self) -> None:
        t = self.runner.next_trial()
        if t is None:
            self.trial = None
            self.message = "Thank you: the session is complete.\n\nPress any key to close."
            self._set_state(DONE)
            return
        if self._last_block == "practice" and t.block == "main" and self.state != PRACTICE_DONE:
            self.trial = None
            self.message = "Practice over. The session begins now.\n\nPress Space to continue."
            self._last_block = "main"
            self._set_state(PRACTICE_DONE)
            return
        self.trial = t
        self._last_block = t.block
        s = self.runner.stimuli(t)
        self.images = {k: qimage_from_rgb8(v) for k, v in s.items() if k in ("left", "right", "reference")
                       and v is not None}
        self.frame_ms = s.get("frame_ms")
        self._set_state(BLANK)
        self._blank.start(int(self.design.options.blank_ms))

    def _show_trial(self) -> None:
        if self.state != BLANK or self.trial is None:
            return
        self.presented_ms = None
        self.timed_out = False
        self._set_state(STIMULUS)
        self.repaint()                      # onset: painted before the clock starts
        self._clock.start()
        self.shown_at = time.time()
        lim = self.design.options.time_limit_ms
        if lim:
            self._limit.start(int(lim))

    def _time_up(self) -> None:
        if self.state == STIMULUS:
            self.presented_ms = float(self._clock.nsecsElapsed()) / 1e6
            self.timed_out = True
            self._set_state(RESPONSE)

    # ------------------------------------------------------------------ answers, pause
    def answer(self, ans: str) -> None:
        """Take an answer ('left', 'right' or '1'…'5') for the trial on screen."""
        if self.state not in (STIMULUS, RESPONSE) or self.trial is None:
            return
        rt = float(self._clock.nsecsElapsed()) / 1e6
        self._limit.stop()
        if self.presented_ms is None:
            self.presented_ms = rt
        t = self.trial
        self.runner.record(t, ans, rt, shown_at=self.shown_at, answered_at=time.time(),
                           presented_ms=self.presented_ms, timed_out=self.timed_out, pauses=self.pauses,
                           frame_ms=self.frame_ms)
        self.pauses = 0
        self.answered.emit(int(t.index), ans)
        self._next()

    def pause(self) -> None:
        if self.state in (DONE, PAUSED):
            return
        self._blank.stop()
        self._limit.stop()
        if self.trial is not None and self.state in (BLANK, STIMULUS, RESPONSE):
            self.pauses += 1
        self.message = ("Paused. The trial on screen will be shown again.\n\nPress Space to continue, Q to stop "
                        "(your answers are saved; the session can be resumed later).")
        self._set_state(PAUSED)

    def resume(self) -> None:
        if self.state != PAUSED:
            return
        if self.trial is not None:
            self._set_state(BLANK)
            self._blank.start(int(self.design.options.blank_ms))
        else:
            self._next()

    def keyPressEvent(self, ev) -> None:
        k = ev.key()
        if self.state == DONE:
            self.close()
            return
        if k in (Qt.Key_P, Qt.Key_Escape) and self.state not in (INSTRUCTIONS, PRACTICE_DONE):
            self.pause()
            return
        if self.state == PAUSED:
            if k == Qt.Key_Space:
                self.resume()
            elif k == Qt.Key_Q:
                self.close()
            return
        if self.state in (INSTRUCTIONS, PRACTICE_DONE):
            if k == Qt.Key_Space:
                self.start()
            elif k in (Qt.Key_Escape, Qt.Key_Q):
                self.close()
            return
        if self.state not in (STIMULUS, RESPONSE) or self.trial is None:
            return
        if self.trial.right is None:
            if k in RATING_KEYS:
                self.answer(RATING_KEYS[k])
        elif k == Qt.Key_Left:
            self.answer("left")
        elif k == Qt.Key_Right:
            self.answer("right")

    # ------------------------------------------------------------------ painting
    def _layout(self) -> dict:
        """Target rectangles of the images: one integer magnification for all."""
        W, H = self.width(), self.height()
        img = next(iter(self.images.values()), None)
        if img is None:
            return {}
        w, h = img.width(), img.height()
        gap = max(16, W // 40)
        proto = self.design.protocol
        cols, rows = 2, (2 if proto == "2afc-reference" else 1)
        avail_w, avail_h = W - 2 * gap, H - 120
        k = max(1, min((avail_w - gap) // (cols * w), (avail_h - gap * (rows - 1)) // (rows * h)))
        sw, sh = w * k, h * k
        top = (H - 60 - rows * sh - (rows - 1) * gap) // 2
        cx = W // 2
        out = {}
        if proto == "2afc-reference":
            out["reference"] = QRect(cx - sw // 2, top, sw, sh)
            y = top + sh + gap
        else:
            y = top
        if proto == "rating":
            out["reference"] = QRect(cx - gap // 2 - sw, y, sw, sh)
            out["left"] = QRect(cx + gap // 2, y, sw, sh)
        else:
            out["left"] = QRect(cx - gap // 2 - sw, y, sw, sh)
            out["right"] = QRect(cx + gap // 2, y, sw, sh)
        return out

    def paintEvent(self, ev) -> None:
        p = QPainter(self)
        p.fillRect(self.rect(), self.grey)
        p.setRenderHint(QPainter.SmoothPixmapTransform, False)
        p.setPen(self.text_colour)
        f = QFont(self.font())
        f.setPointSize(max(11, self.height() // 60))
        p.setFont(f)
        if self.state in (INSTRUCTIONS, PAUSED, PRACTICE_DONE, DONE):
            r = self.rect().adjusted(self.width() // 6, self.height() // 5, -self.width() // 6, -self.height() // 5)
            p.drawText(r, Qt.AlignCenter | Qt.TextWordWrap, self.message)
        elif self.state == STIMULUS:
            for key, rect in self._layout().items():
                if key in self.images:
                    p.drawImage(rect, self.images[key])
        if self.state in (STIMULUS, RESPONSE) and self.trial is not None:
            lay = self._layout()
            bottom = max(r.bottom() for r in lay.values()) if lay else self.height() // 2
            small = QFont(f)
            small.setPointSize(max(9, self.height() // 80))
            p.setFont(small)
            line = PROMPTS[self.design.protocol] + "    " + KEYS[self.design.protocol]
            p.drawText(QRect(0, bottom + 16, self.width(), 60), Qt.AlignHCenter | Qt.AlignTop | Qt.TextWordWrap, line)
            tag = "Practice" if self.trial.block == "practice" else \
                f"{self.runner.answered() + 1} / {self.runner.total}"
            p.drawText(QRect(0, self.height() - 40, self.width() - 20, 30), Qt.AlignRight | Qt.AlignVCenter, tag)
            if "reference" in lay and self.state == STIMULUS:
                r = lay["reference"]
                if self.design.protocol == "2afc-reference":
                    p.drawText(QRect(r.right() + 12, r.top(), 200, 30), Qt.AlignLeft | Qt.AlignTop, "reference")
                else:
                    p.drawText(QRect(r.left(), r.top() - 34, r.width(), 30), Qt.AlignHCenter | Qt.AlignBottom,
                               "reference")
        p.end()

    def closeEvent(self, ev) -> None:
        if not self._closed:
            self._closed = True
            self._blank.stop()
            self._limit.stop()
            res = {"observer": self.runner.observer, "answered": self.runner.answered(), "total": self.runner.total,
                   "done": self.state == DONE}
            self.store.close()
            self.finished.emit(res)
        super().closeEvent(ev)


def _exec(app) -> int:
    """Run the event loop (a seam for tests, as :func:`btfstudio.app.main._exec`)."""
    return int(app.exec())


def run_observer_window(session_path, observer: str, *, name: str | None = None, screen: int | None = None,
                        fullscreen: bool = True) -> dict:
    """Open the observer window and run the Qt event loop until it closes; returns its summary."""
    app = QApplication.instance() or QApplication(["btfstudio-session"])
    win = ObserverWindow(session_path, observer, name=name, screen=screen, fullscreen=fullscreen)
    out = {}
    win.finished.connect(out.update)
    win.open()
    _exec(app)
    return out or {"observer": observer, "answered": 0, "total": 0, "done": False}
