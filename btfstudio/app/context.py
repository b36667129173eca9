"""The application context shared by the main window and every panel.

:class:`AppContext` holds what panels have in common: the job runner, the current dataset (with a
signal when it changes), the log, settings and the recent-files list. Panels receive it as ``ctx``.

Hand-offs: the result of one workflow step is *offered* to the next (:meth:`AppContext.offer`,
:meth:`AppContext.offered`, signal :attr:`AppContext.handoff_changed`): the ``material`` previewed in
Materials (preset, size, seed, relief) to Capture's simulated rig, the ``session`` last captured to
Rectify, the ``dataset`` last written (rectified, simulated, imported; opening one makes it current too) to
every analysis panel, the ``range_map`` and ``segmentation`` versions chosen (computed, picked or reviewed)
in their panels to the model panels, the ``model`` last fitted or accepted to whatever shows models. Offers persist in the
settings, so the next start picks up where the day stopped; a panel fills its paths from them instead of
keeping a path typed for another session.
"""
from __future__ import annotations

import collections
import logging
import threading
import time
from pathlib import Path

from PySide6.QtCore import QObject, QSettings, Signal

from ..core.store import BTFDataset, open_dataset
from .jobs import JobRunner

log = logging.getLogger("btfstudio.app")

ORGANISATION = "BTFStudio"
APPLICATION = "BTFStudio"
LEVELS = {"debug": logging.DEBUG, "info": logging.INFO, "warning": logging.WARNING,
          "error": logging.ERROR, "critical": logging.CRITICAL}


class QtLogHandler(logging.Handler):
    """A :mod:`logging` handler that forwards records to :attr:`AppContext.message_logged`.

    Safe from any thread: the signal is queued to the GUI thread.
    """

    def __init__(self, ctx: "AppContext", level: int = logging.INFO):
        super().__init__(level)
        self.ctx = ctx
        self.setFormatter(logging.Formatter("%(message)s"))

    def emit(self, record: logging.LogRecord) -> None:
        try:
            msg = self.format(record)
            self.ctx._record(record.levelname.lower(), msg, record.created, record.name)
        except RuntimeError:  # the context's C++ object is gone (application shutting down)
            pass
        except Exception:
            self.handleError(record)


class AppContext(QObject):
    """State shared by the workstation's panels.

    Parameters
    ----------
    settings : QSettings, optional
        Default: ``QSettings("BTFStudio", "BTFStudio")`` (native format). Tests pass an INI-file
        QSettings in a temporary folder.
    jobs : JobRunner, optional
        Default: a new runner.
    capture_logging : bool
        Attach a handler to the root logger so that Python logging (``btfstudio.*`` at the level of the
        ``btfstudio`` logger, INFO by default; everything else at WARNING and above) reaches
        :attr:`message_logged` and the log dock.
    parent : QObject, optional

    Signals
    -------
    dataset_changed(object)
        The new current :class:`~btfstudio.core.store.BTFDataset`, or None when closed.
    message_logged(level: str, message: str, time: float, source: str)
        Every log message (from :meth:`log` or Python logging), on the GUI thread.
    recent_files_changed(list)
        The recent-files list after a change.
    options_applied(str, object)
        A target (``"rectify"``, ``"rangemap"``, ``"segment"``, ``"fit lm"``, ``"fit plm"``, ``"fit plmc"``) and
        options (a dict) to put in that panel's controls: a point chosen on a trade front, or a quality preset
        (see :meth:`apply_options`).
    """

    dataset_changed = Signal(object)
    message_logged = Signal(str, str, float, str)
    recent_files_changed = Signal(list)
    handoff_changed = Signal(str, object)

    #: What one step offers the next (see the module docstring).
    HANDOFF_KINDS = ("material", "session", "dataset", "range_map", "segmentation", "model")
    options_applied = Signal(str, object)

    MAX_RECENT = 10

    def __init__(self, settings: QSettings | None = None, jobs: JobRunner | None = None,
                 capture_logging: bool = True, parent: QObject | None = None):
        super().__init__(parent)
        self.settings = settings if settings is not None else QSettings(ORGANISATION, APPLICATION)
        self.jobs = jobs if jobs is not None else JobRunner(parent=self)
        self.dataset: BTFDataset | None = None
        self.records: collections.deque = collections.deque(maxlen=5000)
        self._records_lock = threading.Lock()
        self._handler: QtLogHandler | None = None
        self._handoffs: dict = {}

        if capture_logging:
            self.attach_logging()

    # ------------------------------------------------------------------ hand-offs
    def offer(self, kind: str, value) -> None:
        """Offer ``value`` as the current ``kind`` ('material': dict of preset, size, seed, relief;
        'session' and 'dataset': a folder path; 'range_map' and 'segmentation': dict of ``dataset`` and
        ``version``, the version chosen in its panel; 'model': dict with ``path``, ``kind``, ``dataset``) to
        the panels of the next steps; emits :attr:`handoff_changed` when it changed."""
        if kind not in self.HANDOFF_KINDS:
            raise ValueError(f"hand-off kind must be one of {self.HANDOFF_KINDS}, not {kind!r}")
        if isinstance(value, Path):
            value = str(value.resolve())
        old = self.offered(kind)
        self._handoffs[kind] = value
        import json
        self.settings.setValue(f"current/{kind}", json.dumps(value, default=str))
        if value != old:
            self.handoff_changed.emit(kind, value)

    def offered(self, kind: str, default=None):
        """The current ``kind`` offered by an earlier step (or kept from the last run), else ``default``."""
        if kind in self._handoffs:
            return self._handoffs[kind]
        raw = self.settings.value(f"current/{kind}")
        if raw in (None, ""):
            return default
        import json
        try:
            value = json.loads(raw)
        except (TypeError, ValueError):
            return default
        self._handoffs[kind] = value
        return value

    def offered_version(self, kind: str, ds) -> int | None:
        """The version of product ``kind`` ('range_map', 'segmentation') offered for the dataset ``ds``
        (None when the offer is for another dataset, or there is none, or it no longer exists)."""
        v = self.offered(kind)
        if not isinstance(v, dict) or ds is None:
            return None
        try:
            same = Path(v.get("dataset", "")).resolve() == Path(ds.path).resolve()
        except OSError:
            same = False
        if same and int(v.get("version", 0)) in ds.derived_versions(kind):
            return int(v["version"])
        return None
    def work_dir(self) -> Path:
        """Where new sessions and datasets go by default (setting ``paths/work``, default ``~/BTF Studio``)."""
        return Path(str(self.setting("paths/work", str(Path.home() / "BTF Studio"), str))).expanduser()

    # ------------------------------------------------------------------ logging
    def log(self, msg: str, level: str = "info") -> None:
        """Log ``msg`` at ``level`` ('debug', 'info', 'warning', 'error') to the log dock and Python logging."""
        lv = LEVELS.get(str(level).lower())
        if lv is None:
            raise ValueError(f"log level must be one of {sorted(LEVELS)}, not {level!r}")
        log.log(lv, msg)   # with logging captured, the handler records it (if the level is enabled)
        if self._handler is None:
            self._record(str(level).lower(), msg, time.time(), log.name)

    def _record(self, level: str, msg: str, created: float, source: str) -> None:
        with self._records_lock:
            self.records.append((created, level, msg, source))
        self.message_logged.emit(level, msg, created, source)

    def attach_logging(self) -> None:
        """Forward Python logging to :attr:`message_logged` (idempotent)."""
        if self._handler is not None:
            return
        self._handler = QtLogHandler(self, logging.DEBUG)
        self._handler.addFilter(_level_filter)
        root = logging.getLogger()
        root.addHandler(self._handler)
        pkg = logging.getLogger("btfstudio")
        if pkg.level == logging.NOTSET or pkg.level > logging.INFO:
            pkg.setLevel(logging.INFO)
        self.destroyed.connect(_detach_handler(self._handler))

    def detach_logging(self) -> None:
        """Stop forwarding Python logging (the main window does it on close)."""
        if self._handler is not None:
            logging.getLogger().removeHandler(self._handler)
            self._handler = None

    def apply_options(self, target: str, options: dict, source: str = "") -> None:
        """Ask the panel of ``target`` to take ``options`` into its controls (:attr:`options_applied`)."""
        self.log(f"{target}: settings applied{f' from {source}' if source else ''}: "
                 + ", ".join(f"{k}={v}" for k, v in options.items()))
        self.options_applied.emit(target, dict(options))

    # ------------------------------------------------------------------ dataset
    def open_dataset(self, path) -> BTFDataset:
        """Open the dataset folder ``path`` read-only, make it current and add it to the recent files.

        Opening is lazy (metadata and write mask only), so it runs on the GUI thread.

        Raises
        ------
        btfstudio.core.errors.DatasetError
            When ``path`` is not a readable dataset (the current dataset stays).
        """
        path = Path(path)
        try:
            ds = open_dataset(path, "r")
        except Exception as exc:
            self.log(f"could not open {path}: {exc}", "error")
            raise
        self.set_dataset(ds)
        self.add_recent_file(path)
        self.offer("dataset", path)
        info = ds.info()
        self.log(f"opened {path} ({info['views']} views × {info['lights']} lights, "
                 f"{info['height']}×{info['width']} px, {info['material'] or 'unnamed material'})")
        return ds

    def open_dataset_job(self, path, on_done=None, on_error=None):
        """Open ``path`` in a background job, then make it current (on the GUI thread).

        Use for datasets on slow or network storage. ``on_done(ds)`` / ``on_error(exc)`` follow; an error
        is logged either way. Returns the :class:`~btfstudio.app.jobs.Job`.
        """
        path = Path(path)

        def done(ds):
            self.set_dataset(ds)
            self.add_recent_file(path)
            self.offer("dataset", path)
            self.log(f"opened {path}")
            if on_done is not None:
                on_done(ds)

        def failed(exc):
            self.log(f"could not open {path}: {exc}", "error")
            if on_error is not None:
                on_error(exc)

        job = self.jobs.submit(_open_checked, str(path), title=f"Open {path.name}", on_done=done, on_error=failed)
        job.quiet = True
        return job

    def set_dataset(self, ds: BTFDataset | None) -> None:
        """Make ``ds`` (an open dataset, or None) current and emit :attr:`dataset_changed`."""
        old = self.dataset
        self.dataset = ds
        if old is not None and old is not ds:
            try:
                old.close()
            except Exception as exc:  # closing a read-only dataset should not fail; never block the switch
                log.warning("closing %s: %s", old.path, exc)
        self.dataset_changed.emit(ds)

    def close_dataset(self) -> None:
        self.set_dataset(None)

    # ------------------------------------------------------------- recent files
    def recent_files(self) -> list[str]:
        """Recently opened datasets, most recent first (at most :attr:`MAX_RECENT`)."""
        value = self.settings.value("recent_files", [])
        if value is None:
            return []
        if isinstance(value, str):
            value = [value] if value else []
        return [str(v) for v in value][: self.MAX_RECENT]

    def add_recent_file(self, path) -> list[str]:
        p = str(Path(path).resolve())
        files = [p] + [f for f in self.recent_files() if f != p]
        return self._set_recent(files[: self.MAX_RECENT])

    def remove_recent_file(self, path) -> list[str]:
        p = str(Path(path).resolve())
        return self._set_recent([f for f in self.recent_files() if f != p and f != str(path)])

    def clear_recent_files(self) -> list[str]:
        return self._set_recent([])

    def _set_recent(self, files: list[str]) -> list[str]:
        self.settings.setValue("recent_files", files)
        self.settings.sync()
        self.recent_files_changed.emit(list(files))
        return files

    # ----------------------------------------------------------------- settings
    def setting(self, key: str, default=None, type=None):
        """``settings.value(key, default)`` converted to ``type`` (bool/int/float/str) when given."""
        v = self.settings.value(key, default)
        if type is None or v is None:
            return v
        if type is bool:
            return v if isinstance(v, bool) else str(v).lower() in ("1", "true", "yes", "on")
        return type(v)

    def shutdown(self) -> None:
        """Cancel jobs, wait for the workers, close the dataset and stop capturing logging."""
        self.jobs.shutdown()
        if self.dataset is not None:
            try:
                self.dataset.close()
            except Exception:
                pass
        self.detach_logging()


def _level_filter(record: logging.LogRecord) -> bool:
    # btfstudio's own loggers are filtered by their level (the "Log level" setting); other libraries
    # reach the dock from WARNING up
    if record.name == "btfstudio" or record.name.startswith("btfstudio."):
        return True
    return record.levelno >= logging.WARNING


def _detach_handler(handler: logging.Handler):
    def detach(*_):
        logging.getLogger().removeHandler(handler)
    return detach


def _open_checked(path, progress=None):
    """Open a dataset read-only (job body of :meth:`AppContext.open_dataset_job`)."""
    if progress is not None:
        progress.update(0, 1, f"opening {path}")
    ds = open_dataset(path, "r")
    if progress is not None:
        progress.update(1, 1, "opened")
    return ds
