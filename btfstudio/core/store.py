"""The BTF dataset on disk.

Layout of a dataset folder (``*.btfd`` by convention)::

    btf.json          metadata: format version, size, dtype, colour space, units, material,
                      view and light directions (degrees), attributes, provenance (a list of steps)
    images.raw        the rectified images, little-endian float32 (or float16), preallocated (sparse) at
                      creation, tiled: [view, tile_row, tile_col, light, T, T, 3] with T = 16 by default
                      (images are padded to a multiple of T; the padding is never returned)
    written.npy       bool [view, light]: which images hold data (rewritten atomically)
    derived/NAME/NNN/ derived products (range maps, segmentations, models, ground truth): one folder
                      per version holding meta.json (attributes, provenance) and one .npy per array;
                      versions are never changed, and an array a new version repeats byte for byte
                      (64 KiB or more) is a hard link to the previous version's file, not a copy

Chunking, and why not Zarr
--------------------------
The three reads that matter are one image, one reflectance field (all lights of a view) and one
ABRDF (all images at one pixel). Within a view the file holds T×T tiles, and for each tile all lights
side by side. So

* a reflectance field is **one contiguous read** of the view's block (then a transpose in memory);
* an ABRDF is **one contiguous read per view** (the tile holding the pixel, all lights: L·T²·12 bytes);
* an image is one read per tile ((H/T)·(W/T) reads of T²·12 bytes);
* writing an image is one ``pwrite`` per tile, so datasets are written by streaming with constant memory;
  writing a whole view (:meth:`BTFDataset.write_reflectance_field`) is one ``pwrite`` of its block.

There is no decompression and no memory map, so resident memory does not grow with the dataset.
A Zarr array needs one chunk shape for all three reads: whole-image chunks make an ABRDF read decode
the whole dataset, and view × tile chunks make every streamed image write read-modify-write a chunk
shared by all lights. ``btfstudio bench store`` measures both Zarr chunkings against this layout, and
Zarr v3 with a sharding codec laid out like it (a shard per view, inner chunks of one tile × all
lights): at 128² bonn81 that reads an image 1.8x, an ABRDF 3.0x and writes a view 1.7x slower than
this file (a reflectance field 0.8x), and cannot take images one at a time (each rewrites its shard),
so this file stays (the rule: keep the store within 1.5x of the better on every access pattern;
``docs/batch.md``).

Batch tasks (``btfstudio.batch``) fill one dataset from many processes at once with mode ``'p'``:
each writes only its own images' bytes (disjoint ranges of the preallocated file) and never the write
mask or ``btf.json``; the stage's last task marks them (:meth:`BTFDataset.mark_written`).
Compression is left to the models, which is where BTF Studio compresses; float16 storage halves the
size when wanted.

Crash safety
------------
An image is marked as written only after its bytes are flushed (``fdatasync``) and the mask is
replaced atomically; a crash loses at most the images written since the last flush, never marks
garbage as valid, and never touches other images. ``btf.json`` and derived products are written to
temporary names and renamed.
"""
from __future__ import annotations

import datetime as _dt
import json
import os
import re
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

import numpy as np

from . import atomic
from .errors import DatasetError
from .geometry import HemisphereTriangulation, Sampling

FORMAT = "btfstudio-dataset"
FORMAT_VERSION = 1
_DTYPES = {"float32": np.dtype("<f4"), "float16": np.dtype("<f2")}
_NAME_RE = re.compile(r"^[A-Za-z0-9_.-]+$")


def software_version() -> str:
    from .. import __version__
    return __version__


def now_iso() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def provenance_step(step: str, params: dict | None = None, inputs: Iterable[str] = (), **extra) -> dict:
    """A provenance record: what ran, when, with which parameters, on what."""
    rec = {"step": step, "time": now_iso(), "software": f"btfstudio {software_version()}",
           "params": params or {}, "inputs": list(inputs)}
    rec.update(extra)
    return rec


def _share_if_identical(new: Path, old: Path, min_bytes: int = 1 << 16) -> bool:
    """Make ``new`` a hard link to ``old`` when both hold the same bytes (and at least ``min_bytes``).

    Versions of a derived product are never changed once written, so an array that a new version
    repeats unchanged (the features of a reviewed segmentation, the lobes a model keeps) can share the
    earlier version's file: no second copy on disk, and removing either folder keeps the other whole.
    Where hard links are not available the copy stays. Returns whether the file is now shared.
    """
    import filecmp
    try:
        if old.is_symlink() or not old.is_file():
            return False
        size = new.stat().st_size
        if size < min_bytes or old.stat().st_size != size or not filecmp.cmp(new, old, shallow=False):
            return False
        link = new.with_name(new.name + ".link")
        os.link(old, link)
        os.replace(link, new)
        return True
    except OSError:
        return False


def _file_size(f) -> str:
    try:
        return f"{Path(f).stat().st_size} bytes on disk"
    except OSError as exc:
        return f"unreadable: {exc.strerror}"


@dataclass
class Derived:
    """One version of a derived product."""

    name: str
    version: int
    path: Path
    meta: dict

    @property
    def attrs(self) -> dict:
        return self.meta.get("attrs", {})

    @property
    def provenance(self) -> list:
        return self.meta.get("provenance", [])

    @property
    def ground_truth(self) -> bool:
        return bool(self.meta.get("ground_truth", False))

    @property
    def array_names(self) -> list[str]:
        return list(self.meta.get("arrays", []))

    def __getitem__(self, key: str) -> np.ndarray:
        return self.array(key)

    def array(self, key: str, mmap: bool = False) -> np.ndarray:
        f = self.path / f"{key}.npy"
        if not f.exists():
            raise DatasetError(f, f"array {key!r} of derived product {self.name} v{self.version}",
                               f"only {self.array_names}")
        try:
            return np.load(f, mmap_mode="r" if mmap else None, allow_pickle=False)
        except (ValueError, EOFError, OSError) as exc:   # truncated or damaged: name the file
            raise DatasetError(f, f"a complete .npy array ({self.name} v{self.version})",
                               f"{type(exc).__name__}: {exc} ({_file_size(f)})") from exc

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: self.array(k) for k in self.array_names}


class BTFDataset:
    """A BTF dataset folder, opened lazily. Use :func:`create_dataset` or :func:`open_dataset`."""

    def __init__(self, path, meta: dict, mode: str):
        self.path = Path(path)
        self.meta = meta
        self.mode = mode
        self._dtype = _DTYPES[meta["dtype"]]
        self.views = Sampling.from_angles(meta.get("view_sampling", "views"), meta["views"])
        self.lights = Sampling.from_angles(meta.get("light_sampling", "lights"), meta["lights"])
        self._mask = np.load(self.path / "written.npy") if (self.path / "written.npy").exists() \
            else np.zeros((len(self.views), len(self.lights)), bool)
        self._fd = None
        self._dirty = False
        self._last_flush = time.monotonic()
        self._lock = threading.Lock()
        self.flush_interval = 2.0

    # ----------------------------------------------------------------- properties
    @property
    def shape(self) -> tuple[int, int, int, int, int]:
        return (len(self.views), len(self.lights), self.height, self.width, 3)

    @property
    def height(self) -> int:
        return int(self.meta["height"])

    @property
    def width(self) -> int:
        return int(self.meta["width"])

    @property
    def n_views(self) -> int:
        return len(self.views)

    @property
    def n_lights(self) -> int:
        return len(self.lights)

    @property
    def dtype(self) -> np.dtype:
        return self._dtype

    @property
    def material(self) -> str:
        return self.meta.get("material", "")

    @property
    def colour_space(self) -> str:
        return self.meta.get("colour_space", "linear-rgb")

    @property
    def attrs(self) -> dict:
        return self.meta.setdefault("attrs", {})

    @property
    def provenance(self) -> list:
        return self.meta.setdefault("provenance", [])

    @property
    def written(self) -> np.ndarray:
        """Copy of the bool [view, light] mask of images that hold data."""
        return self._mask.copy()

    @property
    def complete(self) -> bool:
        return bool(self._mask.all())

    @property
    def image_bytes(self) -> int:
        """Bytes of one image as returned (unpadded)."""
        return self.height * self.width * 3 * self._dtype.itemsize

    @property
    def tile(self) -> int:
        return int(self.meta.get("tile", 16))

    @property
    def _tiles(self) -> tuple[int, int]:
        t = self.tile
        return (-(-self.height // t), -(-self.width // t))

    @property
    def _tile_bytes(self) -> int:
        return self.tile * self.tile * 3 * self._dtype.itemsize

    @property
    def _view_bytes(self) -> int:
        ty, tx = self._tiles
        return ty * tx * self.n_lights * self._tile_bytes

    @property
    def nbytes(self) -> int:
        """Bytes of all images as returned (unpadded)."""
        return int(np.prod(self.shape)) * self._dtype.itemsize

    @property
    def file_bytes(self) -> int:
        """Size of the (padded, tiled) image file."""
        return self.n_views * self._view_bytes

    def disk_bytes(self) -> int:
        """Bytes actually allocated on disk (the image file is sparse until written)."""
        total = 0
        for f in self.path.rglob("*"):
            if f.is_file():
                st = f.stat()
                total += getattr(st, "st_blocks", 0) * 512 or st.st_size
        return total

    def view_triangulation(self) -> HemisphereTriangulation:
        return HemisphereTriangulation(self.views.vectors)

    def light_triangulation(self) -> HemisphereTriangulation:
        return HemisphereTriangulation(self.lights.vectors)

    def __repr__(self):
        return (f"BTFDataset({str(self.path)!r}, views={self.n_views}, lights={self.n_lights}, "
                f"size={self.height}x{self.width}, dtype={self.meta['dtype']}, "
                f"written={int(self._mask.sum())}/{self._mask.size})")

    # ----------------------------------------------------------------- low level
    def _image_file(self) -> Path:
        return self.path / "images.raw"

    def _tile_offset(self, v: int, ty: int, tx: int, l: int) -> int:
        ntx = self._tiles[1]
        return v * self._view_bytes + ((ty * ntx + tx) * self.n_lights + l) * self._tile_bytes

    def _to_tiles(self, img: np.ndarray) -> np.ndarray:
        """(H, W, 3) -> (nty, ntx, T, T, 3), zero padded."""
        t = self.tile
        nty, ntx = self._tiles
        pad = np.zeros((nty * t, ntx * t, 3), self._dtype)
        pad[: self.height, : self.width] = img
        return pad.reshape(nty, t, ntx, t, 3).transpose(0, 2, 1, 3, 4)

    def _from_tiles(self, tiles: np.ndarray) -> np.ndarray:
        """(nty, ntx, T, T, 3) -> (H, W, 3)."""
        nty, ntx, t = tiles.shape[0], tiles.shape[1], tiles.shape[2]
        return tiles.transpose(0, 2, 1, 3, 4).reshape(nty * t, ntx * t, 3)[: self.height, : self.width]

    def _check_index(self, v, l=None):
        if not 0 <= v < self.n_views:
            raise DatasetError(self.path, f"a view index in [0, {self.n_views})", f"{v}")
        if l is not None and not 0 <= l < self.n_lights:
            raise DatasetError(self.path, f"a light index in [0, {self.n_lights})", f"{l}")

    # ----------------------------------------------------------------- writing
    def _check_writable(self):
        if self.mode == "r":
            raise DatasetError(self.path, "a dataset opened for writing", "read-only mode")

    def write_image(self, view: int, light: int, image) -> None:
        """Write one image (H, W, 3) into its slot; streaming, constant memory.

        In mode ``'p'`` (parts) the bytes are written but the image is not marked: see :meth:`mark_written`.
        """
        self._check_writable()
        self._check_index(view, light)
        img = np.asarray(image)
        if img.shape != (self.height, self.width, 3):
            raise DatasetError(self.path, f"an image of shape {(self.height, self.width, 3)}",
                               f"shape {img.shape}")
        if not np.all(np.isfinite(img)):
            raise DatasetError(self.path, "finite radiance values", "NaN or inf in the image")
        tiles = np.ascontiguousarray(self._to_tiles(img.astype(self._dtype)))
        nty, ntx = self._tiles
        with self._lock:
            if self._fd is None:
                self._fd = os.open(self._image_file(), os.O_RDWR)
            for ty in range(nty):
                for tx in range(ntx):
                    data = tiles[ty, tx].tobytes()
                    n = os.pwrite(self._fd, data, self._tile_offset(view, ty, tx, light))
                    if n != len(data):
                        raise DatasetError(self._image_file(), f"{len(data)} bytes written",
                                           f"{n} (disk full?)")
            self._mark_locked(view, light)

    def write_reflectance_field(self, view: int, field) -> None:
        """Write all lights of one view (L, H, W, 3): one contiguous ``pwrite`` of the view's block.

        Memory: the field plus one tiled copy of it. In mode ``'p'`` the images are not marked.
        """
        self._check_writable()
        self._check_index(view)
        f = np.asarray(field)
        L, H, W = self.n_lights, self.height, self.width
        if f.shape != (L, H, W, 3):
            raise DatasetError(self.path, f"a reflectance field of shape {(L, H, W, 3)}", f"shape {f.shape}")
        if not np.all(np.isfinite(f)):
            raise DatasetError(self.path, "finite radiance values", f"NaN or inf in the field of view {view}")
        t = self.tile
        nty, ntx = self._tiles
        pad = np.zeros((L, nty * t, ntx * t, 3), self._dtype)
        pad[:, :H, :W] = f
        blk = np.ascontiguousarray(pad.reshape(L, nty, t, ntx, t, 3).transpose(1, 3, 0, 2, 4, 5))
        data = blk.tobytes()
        with self._lock:
            if self._fd is None:
                self._fd = os.open(self._image_file(), os.O_RDWR)
            n = os.pwrite(self._fd, data, view * self._view_bytes)
            if n != len(data):
                raise DatasetError(self._image_file(), f"{len(data)} bytes written", f"{n} (disk full?)")
            self._mark_locked(view, slice(None))

    def _mark_locked(self, view, light):
        if self.mode == "p":
            return
        self._mask[view, light] = True
        self._dirty = True
        if time.monotonic() - self._last_flush > self.flush_interval:
            self._flush_locked()

    def mark_written(self, mask) -> None:
        """Mark the images of the bool [view, light] ``mask`` as written (after their bytes were written
        in mode ``'p'``, by batch tasks) and replace the mask file atomically."""
        if self.mode not in ("a", "w"):
            raise DatasetError(self.path, "a dataset opened with mode 'a' to mark images", f"mode {self.mode!r}")
        m = np.asarray(mask, bool)
        if m.shape != self._mask.shape:
            raise DatasetError(self.path, f"a mask of shape {self._mask.shape}", f"shape {m.shape}")
        with self._lock:
            self._mask |= m
            self._dirty = True
            self._flush_locked()

    def _flush_locked(self):
        if self._fd is not None:
            os.fdatasync(self._fd)
        if self._dirty and self.mode != "p":
            atomic.write_npy(self.path / "written.npy", self._mask, durable=False)
            self._dirty = False
        self._last_flush = time.monotonic()

    def flush(self) -> None:
        with self._lock:
            self._flush_locked()

    def save_meta(self) -> None:
        if self.mode == "p":
            raise DatasetError(self.path, "a dataset opened with mode 'a' to change btf.json", "mode 'p'")
        atomic.write_json(self.path / "btf.json", self.meta)

    def add_provenance(self, record: dict) -> None:
        self.provenance.append(record)
        self.save_meta()

    def close(self) -> None:
        if self.mode == "p":
            self.flush()
        elif self.mode != "r":
            self.flush()
            self.save_meta()
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # ----------------------------------------------------------------- reading
    def _require(self, mask_sel, what, allow_missing):
        if not allow_missing and not np.all(mask_sel):
            raise DatasetError(self.path, f"{what} to be written", f"{int(np.size(mask_sel) - np.sum(mask_sel))} "
                               f"image(s) missing")

    def read_image(self, view: int, light: int, *, allow_missing: bool = False) -> np.ndarray:
        """One image, float32 (H, W, 3). Missing images raise, or are NaN with ``allow_missing``."""
        self._check_index(view, light)
        if not self._mask[view, light]:
            self._require(False, f"image [view {view}, light {light}]", allow_missing)
            return np.full((self.height, self.width, 3), np.nan, np.float32)
        nty, ntx = self._tiles
        tb = self._tile_bytes
        buf = bytearray(nty * ntx * tb)
        with open(self._image_file(), "rb") as fh:
            fd = fh.fileno()
            k = 0
            for ty in range(nty):
                for tx in range(ntx):
                    buf[k:k + tb] = os.pread(fd, tb, self._tile_offset(view, ty, tx, light))
                    k += tb
        t = self.tile
        tiles = np.frombuffer(buf, self._dtype).reshape(nty, ntx, t, t, 3)
        return self._from_tiles(tiles).astype(np.float32)

    def read_reflectance_field(self, view: int, *, allow_missing: bool = False) -> np.ndarray:
        """All lights of one view, float32 (L, H, W, 3): one contiguous read."""
        self._check_index(view)
        self._require(self._mask[view], f"all lights of view {view}", allow_missing)
        with open(self._image_file(), "rb") as fh:
            buf = os.pread(fh.fileno(), self._view_bytes, view * self._view_bytes)
        nty, ntx = self._tiles
        t = self.tile
        blk = np.frombuffer(buf, self._dtype).reshape(nty, ntx, self.n_lights, t, t, 3)
        rf = blk.transpose(2, 0, 3, 1, 4, 5).reshape(self.n_lights, nty * t, ntx * t, 3)
        rf = rf[:, : self.height, : self.width].astype(np.float32)
        if not self._mask[view].all():
            rf[~self._mask[view]] = np.nan
        return rf

    def read_abrdf(self, y: int, x: int, *, allow_missing: bool = False) -> np.ndarray:
        """All images at one pixel, float32 (V, L, 3), through a memory map (one page per image)."""
        if not (0 <= y < self.height and 0 <= x < self.width):
            raise DatasetError(self.path, f"a pixel inside {self.height}x{self.width}", f"({y}, {x})")
        self._require(self._mask, "every image", allow_missing)
        t = self.tile
        ty, tx = divmod(y, t)[0], divmod(x, t)[0]
        iy, ix = y - ty * t, x - tx * t
        L = self.n_lights
        a = np.empty((self.n_views, L, 3), np.float32)
        with open(self._image_file(), "rb") as fh:
            fd = fh.fileno()
            for v in range(self.n_views):  # one contiguous read per view: this tile, all lights
                buf = os.pread(fd, L * self._tile_bytes, self._tile_offset(v, ty, tx, 0))
                a[v] = np.frombuffer(buf, self._dtype).reshape(L, t, t, 3)[:, iy, ix, :]
        if not self._mask.all():
            a[~self._mask] = np.nan
        return a

    def read_window(self, y0: int, y1: int, x0: int, x1: int, views=None, lights=None,
                    *, allow_missing: bool = False) -> np.ndarray:
        """A spatial window of many images, float32 (V', L', y1-y0, x1-x0, 3)."""
        views = np.arange(self.n_views) if views is None else np.atleast_1d(views)
        lights = np.arange(self.n_lights) if lights is None else np.atleast_1d(lights)
        self._require(self._mask[np.ix_(views, lights)], "the images of the window", allow_missing)
        if not (0 <= y0 < y1 <= self.height and 0 <= x0 < x1 <= self.width):
            raise DatasetError(self.path, f"a window inside {self.height}x{self.width}", f"[{y0}:{y1}, {x0}:{x1}]")
        t = self.tile
        ntx = self._tiles[1]
        ty0, ty1 = y0 // t, -(-y1 // t)
        band = ntx * self.n_lights * self._tile_bytes      # one tile row of a view: contiguous on disk
        out = np.empty((len(views), len(lights), y1 - y0, x1 - x0, 3), np.float32)
        with open(self._image_file(), "rb") as fh:
            for a, v in enumerate(views):  # one contiguous read per view: only the tile rows of the window
                buf = os.pread(fh.fileno(), (ty1 - ty0) * band, int(v) * self._view_bytes + ty0 * band)
                blk = np.frombuffer(buf, self._dtype).reshape(ty1 - ty0, ntx, self.n_lights, t, t, 3)
                rows = blk.transpose(2, 0, 3, 1, 4, 5).reshape(self.n_lights, (ty1 - ty0) * t, ntx * t, 3)
                out[a] = rows[lights, y0 - ty0 * t:y1 - ty0 * t, x0:x1]
                missing = ~self._mask[int(v), lights]
                if missing.any():
                    out[a][missing] = np.nan
        return out

    def iter_images(self):
        """Yield (view, light, image) for every written image, in storage order."""
        for v in range(self.n_views):
            for l in range(self.n_lights):
                if self._mask[v, l]:
                    yield v, l, self.read_image(v, l)

    # ----------------------------------------------------------------- derived products
    def _derived_root(self) -> Path:
        return self.path / "derived"

    def derived_names(self) -> list[str]:
        root = self._derived_root()
        if not root.exists():
            return []
        return sorted(p.name for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")
                      and self.derived_versions(p.name))

    def derived_versions(self, name: str) -> list[int]:
        d = self._derived_root() / name
        if not d.exists():
            return []
        return sorted(int(p.name) for p in d.iterdir() if p.is_dir() and p.name.isdigit()
                      and (p / "meta.json").exists())

    def save_derived(self, name: str, arrays: dict, attrs: dict | None = None,
                     provenance: list | dict | None = None, *, ground_truth: bool = False) -> Derived:
        """Store a new version of a derived product, atomically; returns it."""
        if not _NAME_RE.match(name):
            raise DatasetError(self.path, "a derived product name of letters, digits, '_', '-', '.'", repr(name))
        if self.mode in ("r", "p"):
            raise DatasetError(self.path, "a dataset opened with mode 'a' to store a derived product",
                               f"mode {self.mode!r}")
        if isinstance(provenance, dict):
            provenance = [provenance]
        base = self._derived_root() / name
        base.mkdir(parents=True, exist_ok=True)
        versions = self.derived_versions(name)
        version = (versions[-1] + 1) if versions else 1
        meta = {"name": name, "version": version, "created": now_iso(), "ground_truth": bool(ground_truth),
                "dataset": {"path": str(self.path.resolve()), "material": self.material,
                            "id": self.meta.get("id")},
                "attrs": attrs or {}, "provenance": provenance or [], "arrays": sorted(arrays)}
        target = base / f"{version:03d}"
        prev = base / f"{versions[-1]:03d}" if versions else None
        with atomic.atomic_dir(target) as tmp:
            for k, a in arrays.items():
                if not _NAME_RE.match(k):
                    raise DatasetError(self.path, "array names of letters, digits, '_', '-', '.'", repr(k))
                with open(tmp / f"{k}.npy", "wb") as fh:
                    np.save(fh, np.asarray(a), allow_pickle=False)
                if prev is not None:
                    _share_if_identical(tmp / f"{k}.npy", prev / f"{k}.npy")
            atomic.write_json(tmp / "meta.json", meta)
        return Derived(name, version, target, meta)

    def load_derived(self, name: str, version: int | None = None) -> Derived:
        versions = self.derived_versions(name)
        if not versions:
            raise DatasetError(self.path, f"a derived product {name!r}", f"only {self.derived_names()}")
        if version is None:
            version = versions[-1]
        if version not in versions:
            raise DatasetError(self.path, f"version {version} of {name!r}", f"versions {versions}")
        p = self._derived_root() / name / f"{version:03d}"
        try:
            meta = json.loads((p / "meta.json").read_text())
        except (OSError, ValueError) as exc:
            raise DatasetError(p / "meta.json", f"the metadata of {name} v{version} (JSON)",
                               f"{type(exc).__name__}: {exc}") from exc
        return Derived(name, version, p, meta)

    def has_derived(self, name: str) -> bool:
        return bool(self.derived_versions(name))

    # ----------------------------------------------------------------- summary
    def info(self) -> dict:
        return {"path": str(self.path), "views": self.n_views, "lights": self.n_lights,
                "height": self.height, "width": self.width, "dtype": self.meta["dtype"],
                "colour_space": self.colour_space, "units": self.meta.get("units"),
                "material": self.material, "bytes": self.nbytes,
                "written": int(self._mask.sum()), "derived": self.derived_names()}


def create_dataset(path, views, lights, height: int, width: int, *, dtype: str = "float32",
                   material: str = "", colour_space: str = "linear-rgb",
                   units: str = "relative radiance", attrs: dict | None = None,
                   provenance: list | dict | None = None, overwrite: bool = False,
                   tile: int = 16) -> BTFDataset:
    """Create an empty dataset folder and open it for writing.

    ``views`` and ``lights`` are :class:`Sampling` objects or (N, 2) arrays of (θ, φ) in degrees.
    """
    path = Path(path)
    if dtype not in _DTYPES:
        raise DatasetError(path, f"dtype in {sorted(_DTYPES)}", repr(dtype))
    if height <= 0 or width <= 0:
        raise DatasetError(path, "a positive image size", f"{height}x{width}")
    if path.exists():
        if not overwrite and any(path.iterdir()):
            raise DatasetError(path, "a new or empty folder for the dataset", "an existing non-empty folder")
        if overwrite and (path / "btf.json").exists():
            import shutil
            shutil.rmtree(path)
    path.mkdir(parents=True, exist_ok=True)
    vs = views if isinstance(views, Sampling) else Sampling.from_angles("views", views)
    ls = lights if isinstance(lights, Sampling) else Sampling.from_angles("lights", lights)
    if isinstance(provenance, dict):
        provenance = [provenance]
    meta = {"format": FORMAT, "format_version": FORMAT_VERSION, "id": os.urandom(8).hex(),
            "created": now_iso(), "material": material, "height": int(height), "width": int(width),
            "channels": 3, "dtype": dtype, "byte_order": "little",
            "layout": "view,tile_row,tile_col,light,y,x,c", "tile": int(tile),
            "colour_space": colour_space, "units": units,
            "view_sampling": vs.name, "light_sampling": ls.name,
            "views": vs.angles_deg.tolist(), "lights": ls.angles_deg.tolist(),
            "attrs": attrs or {}, "provenance": provenance or []}
    if tile < 1:
        raise DatasetError(path, "a tile size ≥ 1", str(tile))
    ds = BTFDataset(path, meta, "w")
    with open(path / "images.raw", "wb") as fh:
        fh.truncate(ds.file_bytes)
    atomic.write_npy(path / "written.npy", np.zeros((len(vs), len(ls)), bool))
    atomic.write_json(path / "btf.json", meta)
    return ds


def open_dataset(path, mode: str = "r") -> BTFDataset:
    """Open a dataset folder lazily.

    ``mode`` is 'r' (read), 'a' (append: images, derived products, metadata) or 'p' (parts: write image
    bytes only, never the write mask nor ``btf.json``, so that several batch tasks, on one machine or
    many, can fill disjoint images of one dataset at once; one 'a' opener marks them afterwards with
    :meth:`BTFDataset.mark_written`).
    """
    path = Path(path)
    if mode not in ("r", "a", "p"):
        raise DatasetError(path, "an open mode 'r', 'a' or 'p'", repr(mode))
    f = path / "btf.json"
    if not f.exists():
        raise DatasetError(path, "a BTF Studio dataset folder with btf.json", "no btf.json" if path.exists()
                           else "no such folder")
    try:
        meta = json.loads(f.read_text())
    except (OSError, ValueError) as exc:
        raise DatasetError(f, "a JSON metadata file", f"unreadable content ({exc})") from exc
    if meta.get("format") != FORMAT:
        raise DatasetError(f, f"format {FORMAT!r}", repr(meta.get("format")))
    if int(meta.get("format_version", 0)) > FORMAT_VERSION:
        raise DatasetError(f, f"format version ≤ {FORMAT_VERSION}", str(meta.get("format_version")))
    for key in ("height", "width", "dtype", "views", "lights"):
        if key not in meta:
            raise DatasetError(f, f"metadata key {key!r}", "it missing")
    ds = BTFDataset(path, meta, mode)
    raw = path / "images.raw"
    if not raw.exists() or raw.stat().st_size != ds.file_bytes:
        raise DatasetError(raw, f"an image file of {ds.file_bytes} bytes",
                           f"{raw.stat().st_size} bytes" if raw.exists() else "no file")
    if ds._mask.shape != (ds.n_views, ds.n_lights):
        raise DatasetError(path / "written.npy", f"a mask of shape {(ds.n_views, ds.n_lights)}",
                           f"shape {ds._mask.shape}")
    return ds


def is_dataset(path) -> bool:
    return (Path(path) / "btf.json").exists()
