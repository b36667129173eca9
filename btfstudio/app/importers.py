"""The dataset formats of :mod:`btfstudio.core.formats` as the File ▸ Import and Export dialogs list them,
and the job bodies that run one.

The formats are the ones ``core.formats`` names (:data:`~btfstudio.core.formats.IMPORTERS`,
:data:`~btfstudio.core.formats.EXPORTERS`), with a label and the kind of source or target for the dialogs;
:func:`run_import` and :func:`run_export` call the format's :func:`~btfstudio.core.formats.importer` or
:func:`~btfstudio.core.formats.exporter`, as ``btfstudio import`` and ``btfstudio export`` do, with the
options it accepts.
"""
from __future__ import annotations

import inspect
from dataclasses import dataclass

from ..core import formats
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
    ImportFormat("photometric", "Photometric-stereo set (DiLiGenT / Seitz / CSV folder)", "folder"),
)

def detect_format(src) -> str | None:
    """The format name of ``src`` by its content (``btfstudio.core.formats.detect``), or None."""
    try:
        return formats.detect(src)
    except Exception:   # an unreadable source is reported by the import itself
        return None


def describe_source(src, kind: str | None = None) -> str:
    """One line on what ``src`` holds (``btfstudio.core.formats.describe``), or why it cannot be read."""
    from .widgets import size_text
    try:
        d = formats.describe(src, kind)
    except InputError as exc:
        return f"cannot be read: {exc}"
    except Exception as exc:      # a reader bug must not break the dialog; the import reports it in full
        return f"cannot be read: {type(exc).__name__}: {exc}"
    return (f"{d['format']}: {d['views']} views × {d['lights']} lights of {d['height']}×{d['width']} px, "
            f"θv {d['theta_v_deg'][0]:g}–{d['theta_v_deg'][1]:g}°, θl {d['theta_l_deg'][0]:g}–{d['theta_l_deg'][1]:g}°; "
            f"{size_text(d['raw_bytes'])} at 8 bits per channel")


def available_formats() -> list[ImportFormat]:
    """The known formats that :mod:`btfstudio.core.formats` imports."""
    return [f for f in KNOWN_FORMATS if f.name in formats.IMPORTERS]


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
        Passed to the reader, :func:`btfstudio.core.formats.importer` (those it accepts: ``size``,
        ``resize``, ``dtype``, ...).
    """
    fn = formats.importer(name)
    result = fn(src, out, progress=progress, **_accepted(fn, options))
    return str(result.get("dataset") or out)


def _accepted(fn, options: dict) -> dict:
    """The ``options`` that ``fn`` takes as keywords (all of them when it takes ``**kwargs``)."""
    params = inspect.signature(fn).parameters
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
        return dict(options)
    return {k: v for k, v in options.items() if k in params}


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
    ExportFormat("diligent", "DiLiGenT folder (one view, 16-bit linear PNG)", "folder"),
)


def available_exports() -> list[ExportFormat]:
    """The known formats that :mod:`btfstudio.core.formats` exports."""
    return [f for f in KNOWN_EXPORTS if f.name in formats.EXPORTERS]


def run_export(name: str, dataset_path, dst, progress=None, **options):
    """Export the dataset folder ``dataset_path`` as format ``name`` to ``dst``; returns ``dst``.

    The dataset is opened read-only by the job itself (its own file handles, safe beside the GUI's);
    ``options`` go to the writer, :func:`btfstudio.core.formats.exporter` (those it accepts).
    """
    fn = formats.exporter(name)
    fn(str(dataset_path), dst, progress=progress, **_accepted(fn, options))
    return str(dst)
