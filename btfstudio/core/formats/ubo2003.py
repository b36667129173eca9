"""UBO2003 BTF zips (Bonn BTF database, 2003): import into a dataset and export from one.

Layout
------
A zip archive whose entries are JPEG images named::

    tl{θl:03} pl{φl:03} tv{θv:03} pv{φv:03}.jpg        (8-bit sRGB; spaces between the fields)

possibly inside one folder of the archive (the name is matched on its last path component).
Angles are integral degrees. Entries that are not ``.jpg`` are ignored. The archive is read entry by
entry without extracting anything; still, an entry name with ``..`` components, an absolute path, a
drive letter or a backslash is refused as hostile, as are encrypted entries, entries larger than
``max_entry_bytes``, duplicate directions, views with missing lights and images of inconsistent size
(:class:`FormatError`, nothing written). Pixels are linearised on import.

JPEG is lossy: an export followed by an import reproduces the pixels within the JPEG tolerance of
the chosen ``quality`` (measured in the tests and the demo report).
"""
from __future__ import annotations

import re
import zipfile
import zlib
from pathlib import Path, PurePosixPath

import cv2
import numpy as np

from .. import atomic
from ..colour import to_srgb8
from ..errors import FormatError, InputError
from ..imageio import decode_image
from ..progress import report
from ..store import create_dataset, open_dataset, provenance_step
from ._common import EncodingTally, angle_tag, check_finite, check_image_shape, make_sampling, parse_size, resize_image, public_mode, select, sort_directions, source_key, staged_dataset

ENTRY_RE = re.compile(r"^tl(\d{3}) pl(\d{3}) tv(\d{3}) pv(\d{3})\.jpe?g$", re.IGNORECASE)
MAX_ENTRY_BYTES = 256 << 20

__all__ = ["scan_ubo2003", "import_ubo2003", "export_ubo2003", "entry_name"]


def entry_name(theta_l, phi_l, theta_v, phi_v) -> str:
    return (f"tl{angle_tag(theta_l, 'light θ'):03d} pl{angle_tag(phi_l, 'light φ'):03d} "
            f"tv{angle_tag(theta_v, 'view θ'):03d} pv{angle_tag(phi_v, 'view φ'):03d}.jpg")


def _check_entry_name(src, name: str) -> None:
    p = PurePosixPath(name)
    if (name.startswith("/") or "\\" in name or ".." in p.parts or re.match(r"^[A-Za-z]:", name)
            or "\x00" in name):
        raise FormatError(src, "zip entries with relative names inside the archive",
                          f"hostile entry name {name!r}")


def scan_ubo2003(src, *, max_entry_bytes: int = MAX_ENTRY_BYTES) -> dict:
    """Index a UBO2003 zip without decoding images: views, lights, entries {(v, l): ZipInfo}, ignored."""
    src = Path(src)
    if not src.is_file():
        raise FormatError(src, "a UBO2003 zip file", "no such file" if not src.exists() else "a folder")
    try:
        zf = zipfile.ZipFile(src)
    except (zipfile.BadZipFile, OSError, ValueError) as exc:
        raise FormatError(src, "a zip archive", f"unreadable ({exc})") from exc
    with zf:
        infos = zf.infolist()
    per: dict = {}
    ignored = []
    for info in infos:
        _check_entry_name(src, info.filename)
        if info.is_dir():
            continue
        base = PurePosixPath(info.filename).name
        m = ENTRY_RE.match(base)
        if not m:
            if base.lower().endswith((".jpg", ".jpeg")):
                raise FormatError(src, "JPEG entries named 'tl### pl### tv### pv###.jpg'", repr(info.filename))
            ignored.append(info.filename)
            continue
        if info.flag_bits & 0x1:
            raise FormatError(src, "unencrypted zip entries", f"encrypted entry {info.filename!r}")
        if info.file_size > max_entry_bytes:
            raise FormatError(src, f"JPEG entries of at most {max_entry_bytes} bytes",
                              f"{info.file_size} bytes in {info.filename!r}")
        light = (float(m.group(1)), float(m.group(2)) % 360.0)
        view = (float(m.group(3)), float(m.group(4)) % 360.0)
        d = per.setdefault(view, {})
        if light in d:
            raise FormatError(src, "one entry per (view, light)", f"a second entry {info.filename!r}")
        d[light] = info
    if not per:
        raise FormatError(src, "'tl### pl### tv### pv###.jpg' entries", f"none among {len(infos)} entries")
    views = sort_directions(per)
    lights = sort_directions({l for d in per.values() for l in d})
    li = {l: i for i, l in enumerate(lights)}
    entries = {}
    for vi, v in enumerate(views):
        missing = [l for l in lights if l not in per[v]]
        if missing:
            shown = ", ".join(f"tl{int(t):03d} pl{int(p):03d}" for t, p in missing[:5])
            raise FormatError(src, f"all {len(lights)} light directions for view tv{int(v[0]):03d} pv{int(v[1]):03d}",
                              f"{len(missing)} missing ({shown}{', ...' if len(missing) > 5 else ''})")
        for l, info in per[v].items():
            entries[(vi, li[l])] = info
    return {"views": views, "lights": lights, "entries": entries, "ignored": ignored}


def _read_entry(zf: zipfile.ZipFile, info: zipfile.ZipInfo, src, max_entry_bytes: int, encoding: str = "auto",
                with_info: bool = False):
    try:
        with zf.open(info) as fh:
            data = fh.read(max_entry_bytes + 1)
    except (zipfile.BadZipFile, zlib.error, OSError, RuntimeError, ValueError, EOFError) as exc:
        raise FormatError(src, f"a readable entry {info.filename!r}", f"{type(exc).__name__}: {exc}") from exc
    if len(data) > max_entry_bytes:
        raise FormatError(src, f"entries of at most {max_entry_bytes} bytes", f"more in {info.filename!r}")
    try:
        img, meta = decode_image(data, f"{src}:{info.filename}", encoding)
        return (img, meta) if with_info else img
    except InputError as exc:
        raise FormatError(f"{src}:{info.filename}", exc.expected, exc.found) from exc


def import_ubo2003(src, out, *, size=None, resize: str = "area", dtype: str = "float32", material: str | None = None,
                   encoding: str = "auto", overwrite: bool = False, max_entry_bytes: int = MAX_ENTRY_BYTES,
                   progress=None) -> dict:
    """Import a UBO2003 zip into a new dataset, decoding one JPEG at a time.

    Parameters are those of :func:`btfstudio.core.formats.utia.import_utia` (``encoding`` 'auto' takes
    the 8-bit JPEGs as sRGB), plus ``max_entry_bytes`` (largest accepted entry, a guard against zip bombs).
    """
    src = Path(src)
    idx = scan_ubo2003(src, max_entry_bytes=max_entry_bytes)
    target = parse_size(size)
    nv, nl = len(idx["views"]), len(idx["lights"])
    try:
        zf = zipfile.ZipFile(src)
    except (zipfile.BadZipFile, OSError) as exc:  # pragma: no cover - scanned just before
        raise FormatError(src, "a zip archive", str(exc)) from exc
    tally = EncodingTally(src, encoding)

    def read(info):
        return tally.decode(_read_entry, zf, info, src, max_entry_bytes, encoding, True)
    with zf:
        img0 = read(idx["entries"][(0, 0)])
        H0, W0 = check_image_shape(img0, None, src, idx["entries"][(0, 0)].filename)
        H, W = resize_image(np.zeros((H0, W0, 3), np.float32), target, resize).shape[:2] if target else (H0, W0)
        prov = provenance_step("import", {"format": "ubo2003", "size": list(target) if target else None,
                                          "resize": resize, "dtype": dtype, "encoding": encoding},
                               [str(src.resolve())])
        name = material or re.sub(r"\.zip$", "", src.name, flags=re.IGNORECASE)
        key = source_key(src, "ubo2003", {"size": target, "resize": resize, "dtype": dtype, "material": material,
                                          "encoding": encoding})
        with staged_dataset(out, overwrite=overwrite, resume_key=key) as stage:
            ds = stage.open(lambda p: create_dataset(
                p, make_sampling("ubo2003-views", idx["views"]), make_sampling("ubo2003-lights", idx["lights"]),
                H, W, dtype=dtype, material=name, provenance=prov,
                attrs={"source_format": "ubo2003", "source_encoding": tally.label(), "encoding": encoding,
                       "source_size": [H0, W0]}))
            with ds:
                done = 0
                written = ds.written
                for v in range(nv):
                    for l in range(nl):
                        done += 1
                        if written[v, l]:
                            continue
                        info = idx["entries"][(v, l)]
                        img = img0 if (v, l) == (0, 0) else read(info)
                        check_image_shape(img, (H0, W0), f"{src}:{info.filename}", "this view and light")
                        check_finite(img, src, info.filename)
                        ds.write_image(v, l, resize_image(img, target, resize))
                        report(progress, done, nv * nl, info.filename)
                enc = tally.finish()
                ds.attrs.update(source_encoding=enc["source_encoding"], source_encodings=enc["source_encodings"])
    return {"dataset": str(out), "format": "ubo2003", "views": nv, "lights": nl, "height": H, "width": W,
            "images": nv * nl, **enc, "source_size": [H0, W0], "ignored": len(idx["ignored"])}


def export_ubo2003(dataset, dst, *, quality: int = 95, views=None, lights=None, exposure: float = 1.0,
                   folder: str = "", progress=None) -> dict:
    """Export a dataset (or a subset) as a UBO2003 zip of sRGB JPEGs, written atomically.

    Parameters
    ----------
    quality : int
        JPEG quality 1..100 (higher: larger files, smaller error).
    folder : str
        Optional folder inside the archive for the entries (the Bonn zips use the material name).
    """
    if not 1 <= int(quality) <= 100:
        raise InputError("quality", "a JPEG quality in 1..100", str(quality))
    if folder:
        _check_entry_name("folder", folder)
    ds, own = (open_dataset(dataset), True) if not hasattr(dataset, "read_image") else (dataset, False)
    try:
        vs = select(views, ds.n_views, "views")
        ls = select(lights, ds.n_lights, "lights")
        names = {}
        for v in vs:
            tv, pv = ds.views.angles_deg[v]
            for l in ls:
                tl, pl = ds.lights.angles_deg[l]
                names[(v, l)] = (f"{folder.rstrip('/')}/" if folder else "") + entry_name(tl, pl, tv, pv)
        dst = Path(dst)
        with atomic.atomic_path(dst, durable=False) as tmp:
            with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_STORED) as zf:
                for done, ((v, l), name) in enumerate(names.items(), 1):
                    a = cv2.cvtColor(to_srgb8(ds.read_image(v, l), exposure), cv2.COLOR_RGB2BGR)
                    ok, buf = cv2.imencode(".jpg", a, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
                    if not ok:
                        raise FormatError(dst, "a JPEG encoding", f"OpenCV refused image {name!r}")
                    zi = zipfile.ZipInfo(name, date_time=(2003, 1, 1, 0, 0, 0))
                    zi.external_attr = 0o644 << 16
                    zf.writestr(zi, buf.tobytes())
                    report(progress, done, len(names), name)
            public_mode(tmp)
        return {"out": str(dst), "format": "ubo2003", "quality": int(quality), "views": len(vs),
                "lights": len(ls), "images": len(names)}
    finally:
        if own:
            ds.close()
