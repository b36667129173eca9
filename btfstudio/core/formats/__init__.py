"""Exchange formats: UTIA folders, UBO2003 zips, UBO2014 ``.btf`` files, photometric-stereo sets
(DiLiGenT, Seitz/psmImages and a generic CSV layout; :mod:`.photometric`), single photographs with their
light direction (:mod:`.image`, thesis 7.4.2).

Every importer streams one image at a time into a new dataset built in a hidden folder that is
renamed at the end (a failed import leaves nothing behind; a cancelled one is resumed by the same
call, skipping the images already written); corrupt or hostile input raises
:class:`~btfstudio.core.errors.FormatError` naming the file, what was expected and what was found.

>>> from btfstudio.core import formats
>>> formats.import_dataset("utia", "SRC", "out.btfd")          # doctest: +SKIP
>>> formats.export_dataset("out.btfd", "ubo2003", "out.zip")    # doctest: +SKIP
>>> formats.describe("SRC")                                      # doctest: +SKIP

:func:`describe` says what a source holds before it is imported (``btfstudio info SRC``).
"""
from __future__ import annotations

from ..errors import InputError

IMPORTERS = ("utia", "ubo2003", "ubo2014", "photometric", "image")
EXPORTERS = ("utia", "ubo2003", "ubo2014", "diligent")


def importer(kind: str):
    """The import function ``fn(src, out, **options)`` of format ``kind`` (one of :data:`IMPORTERS`)."""
    if kind == "utia":
        from .utia import import_utia as fn
    elif kind == "ubo2003":
        from .ubo2003 import import_ubo2003 as fn
    elif kind == "ubo2014":
        from .ubo2014 import import_ubo2014 as fn
    elif kind == "photometric":
        from .photometric import import_photometric as fn
    elif kind == "image":
        from .image import import_image as fn
    else:
        raise InputError("import format", f"one of {IMPORTERS}", repr(kind))
    return fn


def exporter(kind: str):
    """The export function ``fn(dataset, dst, **options)`` of format ``kind`` (one of :data:`EXPORTERS`)."""
    if kind == "utia":
        from .utia import export_utia as fn
    elif kind == "ubo2003":
        from .ubo2003 import export_ubo2003 as fn
    elif kind == "ubo2014":
        from .ubo2014 import export_ubo2014 as fn
    elif kind == "diligent":
        from .photometric import export_diligent as fn
    else:
        raise InputError("export format", f"one of {EXPORTERS}", repr(kind))
    return fn


def import_dataset(kind: str, src, out, **kwargs) -> dict:
    """Import ``src`` of format ``kind`` (one of :data:`IMPORTERS`) into a new dataset ``out``.

    Keyword arguments go to :func:`.utia.import_utia`, :func:`.ubo2003.import_ubo2003`,
    :func:`.ubo2014.import_ubo2014`, :func:`.photometric.import_photometric` or :func:`.image.import_image`
    (``size``, ``resize``, ``dtype``, ``encoding``, ``progress``, ...; ``light`` and ``view`` for a photograph).
    """
    return importer(kind)(src, out, **kwargs)


def export_dataset(dataset, kind: str, dst, **kwargs) -> dict:
    """Export ``dataset`` as format ``kind`` (one of :data:`EXPORTERS`) to ``dst``."""
    return exporter(kind)(dataset, dst, **kwargs)


def detect(src) -> str | None:
    """Guess the format of ``src`` ('utia' folder, 'ubo2003' zip, 'ubo2014' file, 'photometric' folder) or None."""
    from pathlib import Path
    p = Path(src)
    if p.is_dir():
        from .utia import VIEW_RE
        if any(VIEW_RE.match(c.name) for c in p.iterdir()):
            return "utia"
        from .photometric import detect_photometric
        return "photometric" if detect_photometric(p) else None
    if p.is_file():
        with open(p, "rb") as fh:
            head = fh.read(10)
        if head.startswith(b"PK"):
            return "ubo2003"
        if head.startswith(b"!"):
            return "ubo2014"
    return None


def describe(src, kind: str | None = None) -> dict:
    """What an exchange-format source holds, without importing it.

    The same keys as a dataset's ``info()`` where they apply: ``format``, ``path``, ``views``,
    ``lights``, ``height``, ``width``, ``images`` (stored), ``raw_bytes`` (views × lights × H × W × 3
    at 8 bits per channel, the size compression ratios are measured against), the θ ranges of the
    views and lights, and ``ignored`` (names that do not follow the format's pattern). The listing is
    validated as an import would validate it (missing or duplicate directions raise
    :class:`~btfstudio.core.errors.FormatError`); only the first image is decoded (UTIA, UBO2003), for
    its size, and nothing is decoded for UBO2014, whose header holds it. ``kind`` skips the detection
    when the caller has already run :func:`detect`.
    """
    from pathlib import Path

    import numpy as np

    p = Path(src)
    kind = kind or detect(p)
    if kind is None:
        raise InputError(p, "a UTIA folder (tv###_pv### sub-folders), a UBO2003 zip, a UBO2014 .btf file or a "
                         "photometric-stereo folder (DiLiGenT, Seitz, CSV)",
                         "none of these" if p.exists() else "no such file or folder")
    if kind == "photometric":
        from .photometric import describe_photometric
        return describe_photometric(p)
    extra: dict = {}
    if kind == "utia":
        from .utia import _read, scan_utia
        sc = scan_utia(p)
        first, finfo = _read(sc["files"][(0, 0)], sc["ext"])
        extra["source_encoding"] = finfo["encoding"]
        views, lights, (h, w) = sc["views"], sc["lights"], first.shape[:2]
        images, ignored = len(sc["files"]), len(sc["ignored"])
        extra["image_format"] = sc["ext"]
    elif kind == "ubo2003":
        import zipfile

        from .ubo2003 import MAX_ENTRY_BYTES, _read_entry, scan_ubo2003
        sc = scan_ubo2003(p)
        with zipfile.ZipFile(p) as zf:
            first, finfo = _read_entry(zf, sc["entries"][(0, 0)], p, MAX_ENTRY_BYTES, "auto", True)
        extra["source_encoding"] = finfo["encoding"]
        views, lights, (h, w) = sc["views"], sc["lights"], first.shape[:2]
        images, ignored = len(sc["entries"]), len(sc["ignored"])
        extra["image_format"] = "jpeg"
    else:
        from .ubo2014 import read_header
        f = read_header(p)
        views, lights, h, w = f.views_deg.tolist(), f.lights_deg.tolist(), f.height, f.width
        images, ignored = len(views) * len(lights), 0
        extra.update(f.summary())
        for k in ("views", "lights", "height", "width"):
            extra.pop(k, None)
    v = np.asarray(views, float).reshape(-1, 2)
    l_ = np.asarray(lights, float).reshape(-1, 2)
    out = {"format": kind, "path": str(p), "views": len(v), "lights": len(l_), "height": int(h), "width": int(w),
           "images": int(images), "raw_bytes": int(len(v) * len(l_) * int(h) * int(w) * 3),
           "theta_v_deg": [float(v[:, 0].min()), float(v[:, 0].max())],
           "theta_l_deg": [float(l_[:, 0].min()), float(l_[:, 0].max())],
           "ignored": int(ignored)}
    out.update(extra)
    return out
