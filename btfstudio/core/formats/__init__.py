"""Exchange formats: UTIA folders, UBO2003 zips, UBO2014 ``.btf`` files.

Every importer streams one image at a time into a new dataset built in a hidden folder that is
renamed at the end (a failed import leaves nothing behind; a cancelled one is resumed by the same
call, skipping the images already written); corrupt or hostile input raises
:class:`~btfstudio.core.errors.FormatError` naming the file, what was expected and what was found.

>>> from btfstudio.core import formats
>>> formats.import_dataset("utia", "SRC", "out.btfd")          # doctest: +SKIP
>>> formats.export_dataset("out.btfd", "ubo2003", "out.zip")    # doctest: +SKIP
"""
from __future__ import annotations

from ..errors import InputError

IMPORTERS = ("utia", "ubo2003", "ubo2014")
EXPORTERS = ("utia", "ubo2003", "ubo2014")


def import_dataset(kind: str, src, out, **kwargs) -> dict:
    """Import ``src`` of format ``kind`` ('utia', 'ubo2003', 'ubo2014') into a new dataset ``out``.

    Keyword arguments go to :func:`.utia.import_utia`, :func:`.ubo2003.import_ubo2003` or
    :func:`.ubo2014.import_ubo2014` (``size``, ``resize``, ``dtype``, ``progress``, ...).
    """
    if kind == "utia":
        from .utia import import_utia as fn
    elif kind == "ubo2003":
        from .ubo2003 import import_ubo2003 as fn
    elif kind == "ubo2014":
        from .ubo2014 import import_ubo2014 as fn
    else:
        raise InputError("import format", f"one of {IMPORTERS}", repr(kind))
    return fn(src, out, **kwargs)


def export_dataset(dataset, kind: str, dst, **kwargs) -> dict:
    """Export ``dataset`` as format ``kind`` ('utia', 'ubo2003', 'ubo2014') to ``dst``."""
    if kind == "utia":
        from .utia import export_utia as fn
    elif kind == "ubo2003":
        from .ubo2003 import export_ubo2003 as fn
    elif kind == "ubo2014":
        from .ubo2014 import export_ubo2014 as fn
    else:
        raise InputError("export format", f"one of {EXPORTERS}", repr(kind))
    return fn(dataset, dst, **kwargs)


def detect(src) -> str | None:
    """Guess the format of ``src`` ('utia' folder, 'ubo2003' zip, 'ubo2014' file) or None."""
    from pathlib import Path
    p = Path(src)
    if p.is_dir():
        from .utia import VIEW_RE
        return "utia" if any(VIEW_RE.match(c.name) for c in p.iterdir()) else None
    if p.is_file():
        with open(p, "rb") as fh:
            head = fh.read(10)
        if head.startswith(b"PK"):
            return "ubo2003"
        if head.startswith(b"!"):
            return "ubo2014"
    return None
