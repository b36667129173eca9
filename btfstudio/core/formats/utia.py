"""UTIA BTF folders: import into a dataset and export from one.

Layout
------
One sub-folder per view, one image file per (view, light)::

    SRC/tv{θv:03}_pv{φv:03}/tl{θl:03}_pl{φl:03}_tv{θv:03}_pv{φv:03}.png    8-bit sRGB (PNG)
    SRC/tv{θv:03}_pv{φv:03}/tl{θl:03}_pl{φl:03}_tv{θv:03}_pv{φv:03}.exr    linear RGB, half float (EXR)

Angles are integral degrees (θ polar from the normal, φ azimuth), as in the UTIA database. Every view
must hold the same set of lights and every image the same size. Files whose names do not follow the
pattern are ignored (and counted); symbolic links, a folder/file view mismatch, duplicate directions,
mixed PNG and EXR, missing directions or inconsistent sizes are :class:`FormatError`. PNG pixels are
linearised on import (IEC 61966-2-1) and re-encoded on export; 8-bit values survive the round trip
exactly, so a UTIA export of an imported UTIA folder is pixel-identical, and byte-identical when the
source PNGs were written by this module (same encoder, same settings). EXR half floats are stored as
float32 and written back as the same half floats.
"""
from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np

from .. import atomic
from ..colour import to_srgb8
from ..errors import FormatError, InputError
from ..imageio import ENCODING_DOC, decode_image
from ..progress import report
from ..store import create_dataset, open_dataset, provenance_step
from ._common import EncodingTally, angle_tag, check_finite, check_image_shape, make_sampling, parse_size, resize_image, public_mode as _public_mode, select, sort_directions, source_key, staged_dataset
from .exr import read_exr, write_exr

VIEW_RE = re.compile(r"^tv(\d{3})_pv(\d{3})$")
FILE_RE = re.compile(r"^tl(\d{3})_pl(\d{3})_tv(\d{3})_pv(\d{3})\.(png|exr)$", re.IGNORECASE)

__all__ = ["scan_utia", "import_utia", "export_utia", "view_folder_name", "image_file_name"]


def view_folder_name(theta_v: float, phi_v: float) -> str:
    return f"tv{angle_tag(theta_v, 'view θ'):03d}_pv{angle_tag(phi_v, 'view φ'):03d}"


def image_file_name(theta_l, phi_l, theta_v, phi_v, ext: str = "png") -> str:
    return (f"tl{angle_tag(theta_l, 'light θ'):03d}_pl{angle_tag(phi_l, 'light φ'):03d}_"
            f"tv{angle_tag(theta_v, 'view θ'):03d}_pv{angle_tag(phi_v, 'view φ'):03d}.{ext}")


def scan_utia(src) -> dict:
    """Index a UTIA folder without reading pixels.

    Returns
    -------
    dict
        ``views`` and ``lights`` (sorted lists of (θ, φ) degrees), ``files`` {(view, light): Path},
        ``ext`` ('png' or 'exr') and ``ignored`` (names that do not follow the pattern).
    """
    src = Path(src)
    if not src.is_dir():
        raise FormatError(src, "a UTIA BTF folder of tv###_pv### sub-folders", "no such folder" if not src.exists()
                          else "a file")
    files: dict = {}
    exts = set()
    ignored = []
    per_view: dict = {}
    for vdir in sorted(src.iterdir()):
        m = VIEW_RE.match(vdir.name)
        if not m:
            ignored.append(vdir.name)
            continue
        if vdir.is_symlink() or not vdir.is_dir():
            raise FormatError(vdir, "a real view folder", "a symbolic link" if vdir.is_symlink() else "a file")
        view = (float(m.group(1)), float(m.group(2)) % 360.0)
        if view in per_view:
            raise FormatError(vdir, "one folder per view direction", f"a second folder for view {view}")
        lights = {}
        for f in sorted(vdir.iterdir()):
            fm = FILE_RE.match(f.name)
            if not fm:
                ignored.append(f"{vdir.name}/{f.name}")
                continue
            if f.is_symlink() or not f.is_file():
                raise FormatError(f, "a regular image file", "a symbolic link" if f.is_symlink() else "a folder")
            if (int(fm.group(3)), int(fm.group(4))) != (int(m.group(1)), int(m.group(2))):
                raise FormatError(f, f"an image of view tv{m.group(1)}_pv{m.group(2)} in its folder",
                                  f"view tv{fm.group(3)}_pv{fm.group(4)} in the file name")
            light = (float(fm.group(1)), float(fm.group(2)) % 360.0)
            if light in lights:
                raise FormatError(f, "one image per (view, light)", f"a second image for light {light}")
            lights[light] = f
            exts.add(fm.group(5).lower())
        per_view[view] = lights
    if not per_view:
        raise FormatError(src, "at least one tv###_pv### view folder", "none")
    if len(exts) > 1:
        raise FormatError(src, "images of one kind (all .png or all .exr)", f"both {sorted(exts)}")
    if not exts:
        raise FormatError(src, "tl###_pl###_tv###_pv###.png/.exr images in the view folders", "no images")
    views = sort_directions(per_view)
    all_lights = sort_directions({l for d in per_view.values() for l in d})
    li = {l: i for i, l in enumerate(all_lights)}
    for vi, v in enumerate(views):
        missing = [l for l in all_lights if l not in per_view[v]]
        if missing:
            shown = ", ".join(f"tl{int(t):03d}_pl{int(p):03d}" for t, p in missing[:5])
            raise FormatError(src / view_folder_name(*v), f"all {len(all_lights)} light directions of the other views",
                              f"{len(missing)} missing ({shown}{', ...' if len(missing) > 5 else ''})")
        for l, f in per_view[v].items():
            files[(vi, li[l])] = f
    return {"views": views, "lights": all_lights, "files": files, "ext": exts.pop(), "ignored": ignored}


def _read(path: Path, ext: str, encoding: str = "auto"):
    """(image, info) of one UTIA image file under ``encoding`` (see :func:`btfstudio.core.imageio.decode_image`)."""
    if ext == "exr":
        from ..imageio import apply_encoding_float, encoding_label
        return apply_encoding_float(read_exr(path), encoding), {
            "encoding": "exr-half" if encoding != "srgb" else encoding_label("exr", "half", True)}
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise FormatError(path, "a readable image file", str(exc)) from exc
    try:
        return decode_image(data, str(path), encoding)
    except InputError as exc:
        raise FormatError(path, exc.expected, exc.found) from exc


def import_utia(src, out, *, size=None, resize: str = "area", dtype: str = "float32", material: str | None = None,
                encoding: str = "auto", overwrite: bool = False, progress=None) -> dict:
    """Import a UTIA folder into a new dataset, one image at a time.

    Parameters
    ----------
    src : path
        The UTIA folder.
    out : path
        The dataset folder to create (built in ``.OUT.importing`` beside it and renamed at the end;
        nothing is left behind on error; a cancelled import is resumed by the same call).
    size : int, (H, W), 'N' or 'HxW', optional
        Bring every image to this size (default: keep the source size).
    resize : {'area', 'crop'}
        How ``size`` is reached: area resampling of the whole image, or the centre window.
    dtype : {'float32', 'float16'}
        Storage precision of the dataset.
    material : str, optional
        Material name (default: the folder name).
    encoding : {'auto', 'srgb', 'linear'}
        How code values become linear radiance, decided per file with 'auto' (8-bit sRGB, 16-bit and
        EXR linear); see :data:`btfstudio.core.imageio.ENCODING_DOC`. What was applied is reported per
        file (``source_encodings``).
    overwrite : bool
        Replace an existing dataset at ``out`` (only once the new one is complete).
    progress : Progress, optional
        Progress sink (cancellable).

    Returns
    -------
    dict
        Summary: dataset path, views, lights, height, width, images, source encoding, ignored names.
    """
    src = Path(src)
    idx = scan_utia(src)
    target = parse_size(size)
    nv, nl = len(idx["views"]), len(idx["lights"])
    first = idx["files"][(0, 0)]
    tally = EncodingTally(src, encoding)
    img0 = tally.decode(_read, first, idx["ext"], encoding)
    H0, W0 = check_image_shape(img0, None, first, "the first image")
    H, W = resize_image(np.zeros((H0, W0, 3), np.float32), target, resize).shape[:2] if target else (H0, W0)
    first_label = tally.label()
    prov = provenance_step("import", {"format": "utia", "size": list(target) if target else None, "resize": resize,
                                      "dtype": dtype, "encoding": encoding}, [str(src.resolve())])
    key = source_key(src, "utia", {"size": target, "resize": resize, "dtype": dtype, "material": material,
                                   "encoding": encoding})
    with staged_dataset(out, overwrite=overwrite, resume_key=key) as stage:
        ds = stage.open(lambda p: create_dataset(
            p, make_sampling("utia-views", idx["views"]), make_sampling("utia-lights", idx["lights"]), H, W,
            dtype=dtype, material=material or src.name, provenance=prov,
            attrs={"source_format": "utia", "source_encoding": first_label, "encoding": encoding,
                   "source_size": [H0, W0]}))
        with ds:
            total = nv * nl
            done = 0
            written = ds.written
            for v in range(nv):
                for l in range(nl):
                    done += 1
                    if written[v, l]:
                        continue
                    f = idx["files"][(v, l)]
                    img = img0 if (v, l) == (0, 0) else tally.decode(_read, f, idx["ext"], encoding)
                    check_image_shape(img, (H0, W0), f, "this view and light")
                    check_finite(img, f, "the image")
                    ds.write_image(v, l, resize_image(img, target, resize))
                    report(progress, done, total, f"{f.parent.name}/{f.name}")
            enc = tally.finish()
            ds.attrs.update(source_encoding=enc["source_encoding"], source_encodings=enc["source_encodings"])
    return {"dataset": str(out), "format": "utia", "views": nv, "lights": nl, "height": H,
            "width": W, "images": nv * nl, **enc, "source_size": [H0, W0], "ignored": len(idx["ignored"])}


def export_utia(dataset, dst, *, encoding: str | None = None, views=None, lights=None, exposure: float = 1.0,
                overwrite: bool = False, progress=None) -> dict:
    """Export a dataset (or a subset of its views and lights) as a UTIA folder.

    Parameters
    ----------
    dataset : path or BTFDataset
    dst : path
        The folder to create (built in a temporary folder beside it, renamed at the end).
    encoding : {'png', 'exr'}, optional
        8-bit sRGB PNG or half-float linear EXR; default: the encoding the dataset was imported from
        (``attrs['source_encoding']``), else PNG.
    views, lights : index lists, optional
        Subsets to export (default: all).
    exposure : float
        Scale applied before PNG encoding (ignored for EXR).
    """
    ds, own = (open_dataset(dataset), True) if not hasattr(dataset, "read_image") else (dataset, False)
    try:
        if encoding is None:
            encoding = "exr" if str(ds.attrs.get("source_encoding", "")).startswith("exr") else "png"
        if encoding not in ("png", "exr"):
            raise InputError("encoding", "'png' or 'exr'", repr(encoding))
        vs = select(views, ds.n_views, "views")
        ls = select(lights, ds.n_lights, "lights")
        # validate every name first: nothing is written for a dataset with non-integral angles
        names = {}
        for v in vs:
            tv, pv = ds.views.angles_deg[v]
            for l in ls:
                tl, pl = ds.lights.angles_deg[l]
                names[(v, l)] = (view_folder_name(tv, pv), image_file_name(tl, pl, tv, pv, encoding))
        dst = Path(dst)
        with atomic.atomic_dir(dst) if not (overwrite and dst.exists()) else _replace_dir(dst) as tmp:
            _public_mode(tmp)
            total, done = len(names), 0
            for (v, l), (folder, fname) in names.items():
                img = ds.read_image(v, l)
                (tmp / folder).mkdir(exist_ok=True)
                if encoding == "png":
                    a = cv2.cvtColor(to_srgb8(img, exposure), cv2.COLOR_RGB2BGR)
                    ok, buf = cv2.imencode(".png", a)
                    if not ok:
                        raise FormatError(tmp / folder / fname, "a PNG encoding", "OpenCV refused the image")
                    (tmp / folder / fname).write_bytes(buf.tobytes())
                else:
                    write_exr(tmp / folder / fname, img, half=True)
                done += 1
                report(progress, done, total, f"{folder}/{fname}")
        return {"out": str(dst), "format": "utia", "encoding": encoding, "views": len(vs), "lights": len(ls),
                "images": len(names)}
    finally:
        if own:
            ds.close()


class _replace_dir:
    """Build into a temporary folder, then swap it for an existing ``target`` folder."""

    def __init__(self, target: Path):
        self.target = target

    def __enter__(self) -> Path:
        import tempfile
        self.tmp = Path(tempfile.mkdtemp(prefix=f".{self.target.name}.", suffix=".tmp", dir=self.target.parent))
        _public_mode(self.tmp)
        return self.tmp

    def __exit__(self, et, ev, tb):
        import os
        import shutil
        if et is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
            return False
        old = self.tmp.with_name(self.tmp.name + ".old")
        os.rename(self.target, old)
        os.rename(self.tmp, self.target)
        shutil.rmtree(old, ignore_errors=True)
        return False

