"""Which dataset importers and exporters of :mod:`btfstudio.core.formats` are installed, and running one.

The File ▸ Import and Export dialogs list the formats whose module imports and provides the
function; :func:`run_import` and :func:`run_export` are the job bodies (they only dispatch to core).
"""
from __future__ import annotations

import importlib
import inspect
from dataclasses import dataclass

from ..core.errors import InputError


@dataclass(frozen=True)
class ImportFormat:
    """A dataset format the workstation can import.

    Attributes
    ----------
    name : str
        Module name in :mod:`btfstudio.core.formats` (also the CLI's ``btfstudio import NAME``).
    label : str
        Shown in the dialog.
    source_kind : str
        'folder' or 'file': what the user picks as the source.
    file_filter : str
        Qt file-dialog filter for file sources.
    """

    name: str
    label: str
    source_kind: str
    file_filter: str = "All files (*)"


KNOWN_FORMATS = (
    ImportFormat("utia", "UTIA folder (PNG / EXR)", "folder"),
    ImportFormat("ubo2003", "UBO2003 zip (JPEG)", "file", "UBO2003 archives (*.zip);;All files (*)"),
    ImportFormat("ubo2014", "UBO2014 .btf (Bonn)", "file", "Bonn BTF files (*.btf);;All files (*)"),
)

#: Names tried, in order, for a format module's import function ``fn(src, out, progress=...)``.
_FUNCTION_NAMES = ("import_{name}", "import_dataset", "import_to_dataset", "read_{name}", "import_")


def find_importer(name: str):
    """The import function of ``btfstudio.core.formats.<name>``, or None when it is not installed."""
    try:
        mod = importlib.import_module(f"btfstudio.core.formats.{name}")
    except ImportError:
        return None
    for pattern in _FUNCTION_NAMES:
        fn = getattr(mod, pattern.format(name=name), None)
        if callable(fn):
            return fn
    return None


def detect_format(src) -> str | None:
    """The format name of ``src`` by its content (``btfstudio.core.formats.detect``), or None."""
    try:
        from ..core import formats
        detect = getattr(formats, "detect", None)
        return detect(src) if callable(detect) else None
    except Exception:   # an unreadable source is reported by the import itself
        return None


def describe_source(src, kind: str | None = None) -> str:
    """One line on what ``src`` holds (``btfstudio.core.formats.describe``), or why it cannot be read."""
    from .widgets import size_text
    try:
        from ..core import formats
        d = formats.describe(src, kind)
    except InputError as exc:
        return f"cannot be read: {exc}"
    except Exception as exc:      # a reader bug must not break the dialog; the import reports it in full
        return f"cannot be read: {type(exc).__name__}: {exc}"
    return (f"{d['format']}: {d['views']} views × {d['lights']} lights of {d['height']}×{d['width']} px, "
            f"θv {d['theta_v_deg'][0]:g}–{d['theta_v_deg'][1]:g}°, θl {d['theta_l_deg'][0]:g}–{d['theta_l_deg'][1]:g}°; "
            f"{size_text(d['raw_bytes'])} at 8 bits per channel")


def available_formats() -> list[ImportFormat]:
    """The known formats whose reader is installed."""
    return [f for f in KNOWN_FORMATS if find_importer(f.name) is not None]


def run_import(name: str, src, out, progress=None, **options):
    """Import ``src`` (format ``name``) into a new dataset folder ``out``; returns the folder path.

    Parameters
    ----------
    name : str
        A format of :data:`KNOWN_FORMATS`.
    src, out : path
        Source file or folder, and the dataset folder to create.
    progress : btfstudio.core.progress.Progress, optional
    **options
        Passed to the reader (those it accepts).
    """
    fn = find_importer(name)
    if fn is None:
        raise InputError(f"btfstudio.core.formats.{name}", "an installed reader for this format",
                         "no such reader")
    try:
        params = inspect.signature(fn).parameters
    except (TypeError, ValueError):
        params = {}
    kwargs = {k: v for k, v in options.items() if k in params}
    if "progress" in params:
        kwargs["progress"] = progress
    result = fn(src, out, **kwargs)
    if isinstance(result, dict):      # a summary of the import
        return str(result.get("dataset") or result.get("path") or out)
    close = getattr(result, "close", None)   # an open dataset
    if callable(close):
        close()
    return str(getattr(result, "path", None) or out)


@dataclass(frozen=True)
class ExportFormat:
    """A format a dataset can be exported to: ``target_kind`` 'folder' or 'file' (with ``suffix``)."""

    name: str
    label: str
    target_kind: str
    suffix: str = ""


KNOWN_EXPORTS = (
    ExportFormat("utia", "UTIA folder (PNG / EXR)", "folder"),
    ExportFormat("ubo2003", "UBO2003 zip (JPEG)", "file", ".zip"),
    ExportFormat("ubo2014", "UBO2014 .btf (DFMF)", "file", ".btf"),
)


def find_exporter(name: str):
    """The export function ``export_<name>(dataset, dst, ...)`` of the format module, or None."""
    try:
        mod = importlib.import_module(f"btfstudio.core.formats.{name}")
    except ImportError:
        return None
    fn = getattr(mod, f"export_{name}", None)
    return fn if callable(fn) else None


def available_exports() -> list[ExportFormat]:
    return [f for f in KNOWN_EXPORTS if find_exporter(f.name) is not None]


def run_export(name: str, dataset_path, dst, progress=None, **options):
    """Export the dataset folder ``dataset_path`` as format ``name`` to ``dst``; returns ``dst``.

    The dataset is opened read-only by the job itself (its own file handles, safe beside the GUI's).
    Options the writer does not accept are ignored.
    """
    fn = find_exporter(name)
    if fn is None:
        raise InputError(f"btfstudio.core.formats.{name}", "an installed writer for this format",
                         "no such writer")
    try:
        params = inspect.signature(fn).parameters
    except (TypeError, ValueError):
        params = {}
    kwargs = {k: v for k, v in options.items() if k in params}
    if "progress" in params:
        kwargs["progress"] = progress
    fn(str(dataset_path), dst, **kwargs)
    return str(dst)
