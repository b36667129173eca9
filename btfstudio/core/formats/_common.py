"""Shared machinery of the format readers and writers.

* :func:`staged_dataset`: every import writes into a hidden temporary folder beside the target and
  renames it onto the target only when the whole import succeeded; on any error the temporary folder
  is deleted, so a failed import writes nothing and never damages an existing dataset.
* :func:`make_sampling`: a direction list as a :class:`~btfstudio.core.geometry.Sampling`, named after a
  built-in sampling (``bonn81`` ...) when it is exactly that set.
* :func:`resize_image`: the ``size`` knob of every importer (area resampling or centre crop).
"""
from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np

from ..errors import Cancelled, DatasetError, FormatError, InputError
from ..geometry import SAMPLINGS, Sampling

#: largest image side an importer accepts (guards against hostile headers asking for huge buffers)
MAX_SIDE = 1 << 15


def parse_size(size) -> tuple[int, int] | None:
    """``None``, ``N``, ``(H, W)`` or the string ``'N'`` / ``'HxW'`` to (H, W)."""
    if size is None:
        return None
    if isinstance(size, str):
        m = re.fullmatch(r"\s*(\d+)\s*(?:[xX]\s*(\d+))?\s*", size)
        if not m:
            raise InputError("--size", "N or HxW (pixels)", repr(size))
        h = int(m.group(1))
        w = int(m.group(2) or m.group(1))
    elif np.isscalar(size):
        h = w = int(size)
    else:
        h, w = (int(s) for s in size)
    if not (0 < h <= MAX_SIDE and 0 < w <= MAX_SIDE):
        raise InputError("size", f"a positive image size up to {MAX_SIDE}", f"{h}x{w}")
    return h, w


def resize_image(img: np.ndarray, size: tuple[int, int] | None, mode: str = "area") -> np.ndarray:
    """Bring an (H, W, 3) image to ``size`` = (H', W').

    ``mode='area'`` resamples the whole image (cv2.INTER_AREA when shrinking, bilinear when growing);
    ``mode='crop'`` keeps the texel resolution and cuts the centre H'×W' window (which must fit).
    """
    if size is None or tuple(img.shape[:2]) == tuple(size):
        return img
    h, w = size
    if mode == "crop":
        H, W = img.shape[:2]
        if h > H or w > W:
            raise InputError("size", f"a crop no larger than the {H}x{W} source images", f"{h}x{w}")
        y0, x0 = (H - h) // 2, (W - w) // 2
        return np.ascontiguousarray(img[y0:y0 + h, x0:x0 + w])
    if mode != "area":
        raise InputError("resize mode", "'area' or 'crop'", repr(mode))
    interp = cv2.INTER_AREA if (h <= img.shape[0] and w <= img.shape[1]) else cv2.INTER_LINEAR
    return cv2.resize(np.ascontiguousarray(img, dtype=np.float32), (w, h), interpolation=interp)


def make_sampling(name: str, angles_deg) -> Sampling:
    """A Sampling of (θ, φ) degree pairs; named after a built-in sampling when it is exactly that one
    (same directions in the same order)."""
    a = np.asarray(angles_deg, dtype=np.float64).reshape(-1, 2)
    for key, fn in SAMPLINGS.items():
        s = fn()
        if len(s) == len(a) and np.allclose(s.angles_deg, a, atol=1e-6):
            return s
    return Sampling.from_angles(name, a)


def sort_directions(angles) -> list[tuple[float, float]]:
    """Directions (θ, φ) in degrees sorted by ring then azimuth (the bonn81 order)."""
    return sorted({(float(t), float(p) % 360.0) for t, p in angles})


class Stage:
    """Where an import builds its dataset: ``path`` (the dataset folder to create or reopen) and
    ``resumed`` (True when an interrupted import of the same source and parameters is continued)."""

    def __init__(self, path: Path, resumed: bool):
        self.path = path
        self.resumed = resumed

    def open(self, create):
        """Reopen the partial dataset when resuming (checking it is the one ``create`` would make),
        else call ``create(path)``; returns the dataset open for writing."""
        from ..store import open_dataset
        if self.resumed:
            return open_dataset(self.path, "a")
        return create(self.path)


def source_key(src, fmt: str, params: dict) -> dict:
    """What identifies an import for resuming: format, resolved source, its size and mtime, parameters."""
    src = Path(src)
    st = src.stat()
    n = sum(1 for _ in src.rglob("*")) if src.is_dir() else st.st_size
    return {"format": fmt, "src": str(src.resolve()), "size_or_entries": n, "mtime_ns": st.st_mtime_ns,
            "params": {k: (list(v) if isinstance(v, tuple) else v) for k, v in params.items()}}


@contextlib.contextmanager
def staged_dataset(out, *, overwrite: bool = False, resume_key: dict | None = None) -> Iterator[Stage]:
    """Build a dataset in the hidden folder ``.{out}.importing`` beside ``out``; rename it to ``out`` on success.

    * On a :class:`FormatError` (or any other error) the stage is deleted: a failed import writes nothing,
      and ``out`` is untouched.
    * On cancellation (:class:`~btfstudio.core.errors.Cancelled`, Ctrl-C) the stage is kept, and the next
      import of the same source with the same parameters (``resume_key``) resumes it, skipping the images
      already written (the dataset's write mask). A stage with another key is discarded.
    * With ``overwrite`` an existing dataset at ``out`` is replaced only after the new one is complete.
    """
    out = Path(out)
    if out.exists() and not overwrite and (not out.is_dir() or any(out.iterdir())):
        raise DatasetError(out, "a new dataset path (or overwrite=True)", "an existing file or non-empty folder")
    out.parent.mkdir(parents=True, exist_ok=True)
    stage = out.parent / f".{out.name}.importing"
    key_file = stage / "resume.json"
    resumed = False
    if stage.exists():
        try:
            same = resume_key is not None and json.loads(key_file.read_text()) == json.loads(json.dumps(resume_key))
        except (OSError, ValueError):
            same = False
        if same and (stage / "dataset" / "btf.json").exists():
            resumed = True
        else:
            shutil.rmtree(stage, ignore_errors=True)
    if not resumed:
        stage.mkdir()
        if resume_key is not None:
            key_file.write_text(json.dumps(resume_key))
    ds_dir = stage / "dataset"
    try:
        yield Stage(ds_dir, resumed)
    except (Cancelled, KeyboardInterrupt):
        raise                                   # keep the stage: the same command resumes it
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    try:
        if out.exists():
            if out.is_dir() and not any(out.iterdir()):
                out.rmdir()
            else:
                os.rename(out, stage / "previous")
        os.rename(ds_dir, out)
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def check_image_shape(img: np.ndarray, expected: tuple[int, int] | None, source, what: str) -> tuple[int, int]:
    """Raise FormatError unless ``img`` is (H, W, 3) with the size of the first image."""
    if img.ndim != 3 or img.shape[2] != 3:
        raise FormatError(source, f"an RGB image for {what}", f"shape {img.shape}")
    if not (0 < img.shape[0] <= MAX_SIDE and 0 < img.shape[1] <= MAX_SIDE):
        raise FormatError(source, f"an image side in [1, {MAX_SIDE}]", f"{img.shape[0]}x{img.shape[1]}")
    if expected is not None and tuple(img.shape[:2]) != tuple(expected):
        raise FormatError(source, f"an image of {expected[0]}x{expected[1]} pixels like the first one",
                          f"{img.shape[0]}x{img.shape[1]} for {what}")
    return int(img.shape[0]), int(img.shape[1])


def check_finite(img: np.ndarray, source, what: str) -> None:
    if not np.all(np.isfinite(img)):
        raise FormatError(source, f"finite pixel values in {what}", "NaN or infinity")


def angle_tag(value: float, source="direction") -> int:
    """An angle in degrees as the integer of a UTIA/UBO2003 file name (must be integral within 1e-6°)."""
    r = int(round(float(value)))
    if abs(r - float(value)) > 1e-6 or not 0 <= r <= 999:
        raise InputError(source, "integral angles in [0, 999]° (the file names hold 3 digits)", f"{value}°")
    return r % 360 if r >= 360 else r


def select(indices, n: int, what: str):
    """Validate an optional index list (None = all)."""
    if indices is None:
        return list(range(n))
    idx = [int(i) for i in np.atleast_1d(indices)]
    for i in idx:
        if not 0 <= i < n:
            raise InputError(what, f"indices in [0, {n})", str(i))
    return idx


def public_mode(path) -> None:
    """mkstemp/mkdtemp make 0600/0700 entries; give an exported file or folder the umask-derived mode."""
    mask = os.umask(0)
    os.umask(mask)
    os.chmod(path, (0o777 if Path(path).is_dir() else 0o666) & ~mask)


class EncodingTally:
    """What encoding each imported file was decoded with, and the warnings that raised (once per import).

    ``decode(fn, *args)`` calls a decoder returning ``(image, info)`` (:func:`btfstudio.core.imageio.decode_image`),
    counts ``info['encoding']`` and swallows the per-file :class:`ColourEncodingWarning`; :meth:`finish`
    re-issues one warning for the whole import and gives the summary keys ``source_encoding`` (the single
    label, or 'mixed'), ``source_encodings`` ({label: files}) and ``warnings``.
    """

    def __init__(self, source, encoding: str):
        from ..imageio import check_encoding
        self.source = str(source)
        self.encoding = check_encoding(encoding)
        self.counts: dict[str, int] = {}
        self.linear8 = 0

    def decode(self, fn, *args, **kw):
        import warnings

        from ..errors import ColourEncodingWarning
        with warnings.catch_warnings(record=True) as rec:
            warnings.simplefilter("always", ColourEncodingWarning)
            img, info = fn(*args, **kw)
        for w in rec:
            if issubclass(w.category, ColourEncodingWarning):
                self.linear8 += 1
            else:
                warnings.warn(w.message, w.category, stacklevel=2)
        self.add(info["encoding"])
        return img

    def add(self, label: str, n: int = 1) -> None:
        self.counts[label] = self.counts.get(label, 0) + int(n)

    def label(self) -> str:
        return next(iter(self.counts)) if len(self.counts) == 1 else ("mixed" if self.counts else "none")

    def finish(self) -> dict:
        import warnings

        from ..errors import ColourEncodingWarning
        msgs = []
        if self.linear8:
            msgs.append(f"{self.source}: {self.linear8} 8-bit file(s) declared linear (--encoding linear); 8 bits "
                        f"are too few for linear radiance and such files are nearly always sRGB")
            warnings.warn(msgs[-1], ColourEncodingWarning, stacklevel=3)
        return {"encoding": self.encoding, "source_encoding": self.label(), "source_encodings": dict(self.counts),
                "warnings": msgs}
