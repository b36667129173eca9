"""Photometric-stereo sets: one view of an object under many known lights, with a mask and ground truth.

Three layouts are read (``btfstudio import photometric SRC --out DS``, ``btfstudio info SRC``):

``diligent`` (the DiLiGenT benchmark, Shi et al. 2016)::

    SRC/filenames.txt            one image file name per line (001.png ... 096.png)
    SRC/light_directions.txt     one light vector "x y z" per line, in the order of filenames.txt
    SRC/light_intensities.txt    one RGB intensity "r g b" per line (optional)
    SRC/mask.png                 object mask (non-zero inside; optional)
    SRC/Normal_gt.mat            ground-truth normals, variable ``Normal_gt`` (H, W, 3) (optional;
                                 else ``normal.txt``, H·W rows "x y z" in row-major order)

  The images are 16-bit linear PNGs (``--encoding auto`` takes them as linear).

``seitz`` (the psmImages sets of Seitz's photometric-stereo course project)::

    SRC/NAME.0.tga ... NAME.K.tga   the images (.png also accepted)
    SRC/NAME.mask.tga               object mask (optional)
    SRC/lights.txt                  (or ../lights.txt) an optional first line with the count, then one
                                    light vector "x y z" per image, in the order of the image numbers

  A light vector that is not of unit length is taken as direction times intensity (the usual
  photometric-stereo convention); its length is recorded and divided out like DiLiGenT's intensities.

``csv`` (generic): a folder of images and one CSV file (``lights.csv``, else the folder's only
``.csv``) with a header row naming the columns ``file`` (or ``image``/``filename``), the light
``x, y, z`` (or ``lx, ly, lz``; or ``theta, phi`` in degrees), and optionally ``r, g, b`` or
``intensity``. An optional ``mask.*`` image and ``normals.npy`` sit beside it.

Conventions
-----------
Light vectors point from the object towards the light in the camera frame **x right, y up, z towards
the viewer**, which is BTF Studio's sample frame (DiLiGenT's convention). ``y_axis='down'`` reads
vectors written with y pointing down the image instead. The exact vectors are kept: the dataset's
light directions are their (θ, φ) in floating point (never rounded to a grid), and the vectors
themselves are recorded in ``attrs['light_vectors']``. Each image is divided by its light's intensity
(per channel), recorded in ``attrs['light_intensities']``, so stored images are radiance per unit
light. The mask is stored as the derived product ``mask`` (array ``mask``, bool (H, W)) and the
ground-truth normals as ``ground_truth`` (array ``normals``), which ``btfstudio rangemap`` uses.

Hostile or damaged input raises :class:`~btfstudio.core.errors.FormatError` naming the file (never a
traceback), and nothing is written: the dataset is built in a hidden folder renamed at the end.
"""
from __future__ import annotations

import csv
import io
import re
from pathlib import Path

import numpy as np

from ..errors import FormatError, InputError
from ..progress import report
from ..store import create_dataset, open_dataset, provenance_step
from ._common import (EncodingTally, check_finite, check_image_shape, make_sampling, parse_size, resize_image,
                      source_key, staged_dataset)

__all__ = ["LAYOUTS", "detect_photometric", "scan_photometric", "import_photometric", "describe_photometric",
           "export_diligent", "read_mask", "read_normals", "read_depth", "vectors_to_angles"]

LAYOUTS = ("diligent", "seitz", "csv")
IMAGE_EXTS = (".png", ".tga", ".tif", ".tiff", ".jpg", ".jpeg", ".exr", ".bmp")
MAX_TEXT_BYTES = 16 << 20          # light files larger than this are refused (a hostile size)
MAX_LIGHTS = 100_000
SEITZ_RE = re.compile(r"^(?P<name>.+)\.(?P<k>\d+)\.(?P<ext>tga|png)$", re.IGNORECASE)


# --------------------------------------------------------------------------- small readers

def _read_text(path: Path) -> str:
    try:
        st = path.stat()
        if st.st_size > MAX_TEXT_BYTES:
            raise FormatError(path, f"a text file of at most {MAX_TEXT_BYTES} bytes", f"{st.st_size} bytes")
        data = path.read_bytes()
    except OSError as exc:
        raise FormatError(path, "a readable text file", f"{type(exc).__name__}: {exc.strerror or exc}") from None
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise FormatError(path, "UTF-8 (or ASCII) text", "undecodable bytes") from None


def _read_rows(path: Path, ncols: int, *, skip_count: bool = False) -> np.ndarray:
    """Rows of ``ncols`` numbers (whitespace or comma separated); ``skip_count``: an optional first
    line holding only the number of rows."""
    rows = []
    lines = [ln.strip() for ln in _read_text(path).splitlines()]
    lines = [ln for ln in lines if ln and not ln.startswith("#")]
    declared = None
    if skip_count and lines and re.fullmatch(r"\d+", lines[0]):
        declared = int(lines[0])
        lines = lines[1:]
    if len(lines) > MAX_LIGHTS:
        raise FormatError(path, f"at most {MAX_LIGHTS} rows", f"{len(lines)}")
    for k, ln in enumerate(lines, 1):
        parts = [p for p in re.split(r"[\s,;]+", ln) if p]
        try:
            vals = [float(p) for p in parts]
        except ValueError:
            raise FormatError(path, f"{ncols} numbers per line", f"line {k}: {ln[:60]!r}") from None
        if len(vals) != ncols:
            raise FormatError(path, f"{ncols} numbers per line", f"{len(vals)} on line {k}")
        rows.append(vals)
    if declared is not None and declared != len(rows):
        raise FormatError(path, f"{declared} rows as its first line says", f"{len(rows)}")
    a = np.asarray(rows, np.float64).reshape(-1, ncols)
    if not np.all(np.isfinite(a)):
        raise FormatError(path, "finite numbers", "NaN or infinity")
    return a


def vectors_to_angles(L) -> np.ndarray:
    """(θ, φ) in degrees of unit light vectors (N, 3) in the sample frame (θ from +z, φ CCW from +x)."""
    L = np.asarray(L, np.float64)
    theta = np.degrees(np.arccos(np.clip(L[:, 2], -1.0, 1.0)))
    phi = np.degrees(np.arctan2(L[:, 1], L[:, 0])) % 360.0
    phi = np.where(theta < 1e-12, 0.0, phi)
    return np.stack([theta, phi], axis=1)


def _normalise_lights(L: np.ndarray, source) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors and lengths of light vectors; zero vectors or lights below the horizon raise."""
    n = np.linalg.norm(L, axis=1)
    if L.shape[0] < 1:
        raise FormatError(source, "at least one light vector", "none")
    if np.any(n < 1e-9):
        raise FormatError(source, "non-zero light vectors", f"a zero vector on row {int(np.argmin(n)) + 1}")
    U = L / n[:, None]
    below = U[:, 2] < -1e-9
    if below.any():
        raise FormatError(source, "light vectors towards the viewer's hemisphere (z ≥ 0, z towards the viewer)",
                          f"{int(below.sum())} with z < 0 (first on row {int(np.argmax(below)) + 1})")
    U[:, 2] = np.maximum(U[:, 2], 0.0)
    return U / np.linalg.norm(U, axis=1, keepdims=True), n


def _image_file(folder: Path, name: str, source) -> Path:
    name = name.strip()
    p = Path(name)
    if not name or p.is_absolute() or ".." in p.parts or "\x00" in name:
        raise FormatError(source, "image file names relative to the folder", f"{name!r}")
    f = folder / p
    if f.is_symlink() or not f.is_file():
        raise FormatError(f, "an image file listed by " + Path(str(source)).name,
                          "a symbolic link" if f.is_symlink() else "no such file")
    return f


def read_mask(path, shape=None) -> np.ndarray:
    """A mask file as bool (H, W): an image (non-zero in any channel = inside) or a ``.npy`` array."""
    path = Path(path)
    if path.suffix.lower() == ".npy":
        a = _load_npy(path)
        if a.ndim == 3:
            a = np.any(a != 0, axis=2)
        if a.ndim != 2:
            raise FormatError(path, "a 2-D mask array", f"shape {a.shape}")
        m = np.asarray(a != 0) if a.dtype != bool else a
    else:
        img, _ = _read_raw_levels(path)
        m = np.any(img > 0, axis=2)
    if shape is not None and tuple(m.shape) != tuple(shape):
        raise FormatError(path, f"a mask of {shape[0]}x{shape[1]} pixels like the images", f"{m.shape[0]}x{m.shape[1]}")
    if not m.any():
        raise FormatError(path, "a mask with at least one pixel inside", "an empty mask")
    return np.ascontiguousarray(m, bool)


def _read_raw_levels(path: Path):
    """Code values of an image file scaled to [0, 1] without any transfer function (masks, normal maps)."""
    import warnings

    from ..errors import ColourEncodingWarning
    from ..imageio import read_image
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ColourEncodingWarning)
        return read_image(path, "linear")


def _load_npy(path: Path) -> np.ndarray:
    try:
        a = np.load(path, allow_pickle=False, mmap_mode="r")
    except (OSError, ValueError, EOFError) as exc:
        raise FormatError(path, "a NumPy .npy array", f"{type(exc).__name__}: {exc}") from None
    if a.dtype.kind not in "biuf":
        raise FormatError(path, "a numeric array", f"dtype {a.dtype}")
    if a.size > (1 << 28):
        raise FormatError(path, "an array of at most 2^28 values", f"shape {a.shape}")
    return np.asarray(a)


def _load_mat(path: Path, names, ndim: int) -> np.ndarray:
    """The first variable of ``names`` (else the only array of ``ndim`` dimensions) of a MATLAB file."""
    try:
        import scipy.io as sio
        d = sio.loadmat(str(path))
    except NotImplementedError:
        try:
            import h5py  # MATLAB v7.3 files are HDF5
        except ImportError:
            raise FormatError(path, "a MATLAB v5 .mat file (v7.3 needs h5py)", "a v7.3 (HDF5) file") from None
        try:
            with h5py.File(path, "r") as f:
                d = {k: np.asarray(f[k]).T for k in f.keys() if hasattr(f[k], "shape")}
        except (OSError, ValueError) as exc:
            raise FormatError(path, "a readable MATLAB file", f"{type(exc).__name__}: {exc}") from None
    except Exception as exc:       # scipy raises ValueError, TypeError, struct errors ... on damaged files
        raise FormatError(path, "a readable MATLAB .mat file", f"{type(exc).__name__}: {exc}") from None
    for n in names:
        if n in d and isinstance(d[n], np.ndarray) and d[n].ndim == ndim:
            return np.asarray(d[n], np.float64)
    cands = [k for k, v in d.items() if not k.startswith("__") and isinstance(v, np.ndarray) and v.ndim == ndim
             and v.dtype.kind in "biuf"]
    if len(cands) == 1:
        return np.asarray(d[cands[0]], np.float64)
    raise FormatError(path, f"a variable {' or '.join(names)} ({ndim}-D)",
                      f"variables {sorted(k for k in d if not k.startswith('__'))}")


def read_normals(path, shape=None) -> np.ndarray:
    """Ground-truth normals (H, W, 3) float32 in the sample frame (x right, y up, z towards the viewer).

    Accepts ``.npy`` (H, W, 3), ``.mat`` (variable ``Normal_gt``, ``normals``, ``N`` or the only 3-D
    array), DiLiGenT's ``normal.txt`` (H·W rows "x y z", row-major; needs ``shape``), an image
    (``.png``/``.tif``/``.exr``: 8/16-bit code values c map to n = 2c - 1, float images are the vectors)
    Zero vectors (the background) stay zero; the others are normalised.
    """
    path = Path(path)
    suf = path.suffix.lower()
    if suf == ".npy":
        n = _load_npy(path).astype(np.float64)
    elif suf == ".mat":
        n = _load_mat(path, ("Normal_gt", "normals", "normal", "N"), 3)
    elif suf == ".txt":
        rows = _read_rows(path, 3)
        if shape is None:
            raise InputError(path, "the image size to reshape normal.txt", "none given")
        if rows.shape[0] != shape[0] * shape[1]:
            raise FormatError(path, f"{shape[0] * shape[1]} rows (one per pixel of {shape[0]}x{shape[1]})",
                              f"{rows.shape[0]}")
        n = rows.reshape(shape[0], shape[1], 3)
    elif suf in IMAGE_EXTS:
        img, info = _read_raw_levels(path)
        n = img.astype(np.float64) if info["bits"] == "float" else img.astype(np.float64) * 2.0 - 1.0
        if info["bits"] != "float":
            # a code value of 0 in all channels is the background of a normal picture
            n[np.all(img <= 0, axis=2)] = 0.0
    else:
        raise FormatError(path, "normals as .npy, .mat, .txt (DiLiGenT normal.txt) or an image", f"suffix {suf!r}")
    if n.ndim != 3 or n.shape[2] != 3:
        raise FormatError(path, "a normal map of shape (H, W, 3)", f"shape {n.shape}")
    if shape is not None and tuple(n.shape[:2]) != tuple(shape):
        raise FormatError(path, f"normals of {shape[0]}x{shape[1]} pixels like the images", f"{n.shape[0]}x{n.shape[1]}")
    if not np.all(np.isfinite(n)):
        n = np.where(np.isfinite(n), n, 0.0)
    r = np.linalg.norm(n, axis=2, keepdims=True)
    out = np.where(r > 1e-6, n / np.maximum(r, 1e-12), 0.0)
    if not (r > 1e-6).any():
        raise FormatError(path, "at least one non-zero normal", "only zero vectors")
    return out.astype(np.float32)


def read_depth(path, shape=None, scale: float = 1.0) -> np.ndarray:
    """A height/depth map (H, W) float32 from ``.npy``, ``.mat`` (the only 2-D array, or ``Z``/``depth``/
    ``height``), ``.txt`` (H rows of W numbers) or a 16-bit/float image; multiplied by ``scale``
    (a negative scale turns a camera-distance depth into a height)."""
    path = Path(path)
    suf = path.suffix.lower()
    if suf == ".npy":
        z = _load_npy(path).astype(np.float64)
    elif suf == ".mat":
        z = _load_mat(path, ("Z", "depth", "height", "Depth_gt", "depth_gt"), 2)
    elif suf == ".txt":
        lines = [ln for ln in _read_text(path).splitlines() if ln.strip()]
        w = len(lines[0].split()) if lines else 0
        z = _read_rows(path, w) if w else np.zeros((0, 0))
    elif suf in IMAGE_EXTS:
        img, _ = _read_raw_levels(path)
        z = img[..., 0].astype(np.float64)
    else:
        raise FormatError(path, "a depth map as .npy, .mat, .txt or an image", f"suffix {suf!r}")
    if z.ndim == 3 and z.shape[2] == 1:
        z = z[..., 0]
    if z.ndim != 2:
        raise FormatError(path, "a 2-D depth map", f"shape {z.shape}")
    if shape is not None and tuple(z.shape) != tuple(shape):
        raise FormatError(path, f"a depth map of {shape[0]}x{shape[1]} pixels like the images", f"{z.shape[0]}x{z.shape[1]}")
    return (z * float(scale)).astype(np.float32)


# --------------------------------------------------------------------------- layouts

def detect_photometric(src) -> str | None:
    """'diligent', 'seitz' or 'csv' for a folder in one of the layouts, else None."""
    p = Path(src)
    if not p.is_dir():
        return None
    if (p / "light_directions.txt").is_file():
        return "diligent"
    if ((p / "lights.txt").is_file() or (p.parent / "lights.txt").is_file()) and \
            any(SEITZ_RE.match(c.name) for c in p.iterdir()):
        return "seitz"
    if (p / "lights.csv").is_file() or len([c for c in p.glob("*.csv") if c.is_file()]) == 1:
        return "csv"
    return None


def _find_optional(folder: Path, names) -> Path | None:
    for n in names:
        f = folder / n
        if f.is_file() and not f.is_symlink():
            return f
    return None


def _scan_diligent(src: Path) -> dict:
    lf = src / "light_directions.txt"
    ff = src / "filenames.txt"
    L = _read_rows(lf, 3)
    if ff.is_file():
        names = [ln.strip() for ln in _read_text(ff).splitlines() if ln.strip()]
        src_names = ff
    else:   # DiLiGenT always has filenames.txt; without it, the images in name order
        names = sorted(c.name for c in src.iterdir() if c.suffix.lower() in IMAGE_EXTS
                       and not c.name.lower().startswith(("mask", "normal")))
        src_names = src
    if len(names) != len(L):
        raise FormatError(lf, f"one light direction per image ({len(names)} in {src_names.name})", f"{len(L)}")
    files = [_image_file(src, n, ff) for n in names]
    inten = None
    fi = src / "light_intensities.txt"
    if fi.is_file():
        inten = _read_rows(fi, 3)
        if len(inten) != len(L):
            raise FormatError(fi, f"one RGB intensity per light ({len(L)})", f"{len(inten)}")
    normals = _find_optional(src, ("Normal_gt.mat", "normal.txt", "Normal_gt.npy"))
    return {"files": files, "vectors": L, "intensities": inten, "mask": _find_optional(src, ("mask.png", "mask.tga",
            "mask.tif", "mask.bmp")), "normals": normals, "light_file": lf,
            "intensity_file": fi if inten is not None else None}


def _scan_seitz(src: Path) -> dict:
    lf = src / "lights.txt" if (src / "lights.txt").is_file() else src.parent / "lights.txt"
    imgs: dict[int, Path] = {}
    names = set()
    for c in sorted(src.iterdir()):
        m = SEITZ_RE.match(c.name)
        if m and c.is_file():
            k = int(m.group("k"))
            if k in imgs:
                raise FormatError(c, "one image per light number", f"a second image for number {k}")
            imgs[k] = c
            names.add(m.group("name"))
    if not imgs:
        raise FormatError(src, "images named NAME.0.tga, NAME.1.tga, ...", "none")
    if len(names) > 1:
        raise FormatError(src, "the images of one object (one NAME)", f"names {sorted(names)}")
    ks = sorted(imgs)
    if ks != list(range(len(ks))):
        raise FormatError(src, f"images numbered 0..{len(ks) - 1} without gaps", f"numbers {ks[:12]}")
    raw = _read_rows(lf, 3, skip_count=True)
    if len(raw) < len(ks):
        raise FormatError(lf, f"a light vector for each of the {len(ks)} images", f"{len(raw)}")
    raw = raw[:len(ks)]
    name = names.pop()
    mask = None
    for ext in ("tga", "png"):
        f = src / f"{name}.mask.{ext}"
        if f.is_file():
            mask = f
            break
    norms = np.linalg.norm(raw, axis=1)
    inten = None
    if not np.allclose(norms, 1.0, atol=1e-3):
        inten = np.repeat(norms[:, None], 3, axis=1)
    return {"files": [imgs[k] for k in ks], "vectors": raw, "intensities": inten, "mask": mask,
            "normals": _find_optional(src, (f"{name}.normals.npy", "normals.npy")), "light_file": lf,
            "intensity_file": lf if inten is not None else None, "name": name}


_CSV_FILE = ("file", "image", "filename", "name")
_CSV_XYZ = (("x", "y", "z"), ("lx", "ly", "lz"), ("light_x", "light_y", "light_z"))


def _scan_csv(src: Path) -> dict:
    cf = src / "lights.csv"
    if not cf.is_file():
        cands = [c for c in src.glob("*.csv") if c.is_file()]
        if len(cands) != 1:
            raise FormatError(src, "one CSV file of light vectors (lights.csv)", f"{len(cands)} .csv files")
        cf = cands[0]
    text = _read_text(cf)
    try:
        rows = list(csv.reader(io.StringIO(text)))
    except csv.Error as exc:
        raise FormatError(cf, "a CSV file", str(exc)) from None
    rows = [r for r in rows if any(x.strip() for x in r)]
    if len(rows) < 2:
        raise FormatError(cf, "a header row and one row per image", f"{len(rows)} row(s)")
    if len(rows) > MAX_LIGHTS + 1:
        raise FormatError(cf, f"at most {MAX_LIGHTS} images", f"{len(rows) - 1}")
    head = [h.strip().lower() for h in rows[0]]
    col = {h: i for i, h in enumerate(head)}
    fcol = next((col[c] for c in _CSV_FILE if c in col), None)
    if fcol is None:
        raise FormatError(cf, f"a header with a file column ({'/'.join(_CSV_FILE)})", f"columns {head}")
    xyz = next(([col[c] for c in t] for t in _CSV_XYZ if all(c in col for c in t)), None)
    angles = [col[c] for c in ("theta", "phi")] if all(c in col for c in ("theta", "phi")) else None
    if xyz is None and angles is None:
        raise FormatError(cf, "light columns x, y, z (or theta, phi in degrees)", f"columns {head}")
    icol = [col[c] for c in ("r", "g", "b")] if all(c in col for c in ("r", "g", "b")) else \
        ([col["intensity"]] * 3 if "intensity" in col else None)
    files, L, inten = [], [], []
    for k, r in enumerate(rows[1:], 2):
        def num(i, what):
            try:
                return float(r[i])
            except (IndexError, ValueError):
                raise FormatError(cf, f"a number for {what}", f"{r[i] if i < len(r) else 'nothing'!r} on row {k}") \
                    from None
        if fcol >= len(r):
            raise FormatError(cf, "a file name on every row", f"row {k} too short")
        files.append(_image_file(src, r[fcol], cf))
        if xyz is not None:
            L.append([num(i, "x, y, z") for i in xyz])
        else:
            t, p = num(angles[0], "theta"), num(angles[1], "phi")
            if not 0.0 <= t <= 90.0:
                raise FormatError(cf, "theta in [0, 90] degrees", f"{t} on row {k}")
            tr, pr = np.radians(t), np.radians(p)
            L.append([np.sin(tr) * np.cos(pr), np.sin(tr) * np.sin(pr), np.cos(tr)])
        if icol is not None:
            inten.append([num(i, "the intensity") for i in icol])
    L = np.asarray(L, np.float64)
    if not np.all(np.isfinite(L)):
        raise FormatError(cf, "finite light vectors", "NaN or infinity")
    mask = next((c for c in sorted(src.iterdir()) if c.stem.lower() == "mask" and c.suffix.lower() in IMAGE_EXTS + (".npy",)
                 and c.is_file()), None)
    return {"files": files, "vectors": L, "intensities": np.asarray(inten, np.float64) if icol is not None else None,
            "mask": mask, "normals": _find_optional(src, ("normals.npy", "normals.mat", "Normal_gt.mat")),
            "light_file": cf, "intensity_file": cf if icol is not None else None}


def scan_photometric(src, layout: str | None = None, *, y_axis: str = "up") -> dict:
    """Index a photometric-stereo folder without decoding images.

    Returns ``layout``, ``files`` (one per light), ``vectors`` (N, 3) unit light vectors in the sample
    frame, ``raw_vectors`` (as written), ``intensities`` (N, 3) or None, ``mask`` / ``normals`` (paths
    or None), ``light_file``, ``ignored``.
    """
    src = Path(src)
    if not src.is_dir():
        raise FormatError(src, "a photometric-stereo folder (DiLiGenT, Seitz or CSV layout)",
                          "no such folder" if not src.exists() else "a file")
    if y_axis not in ("up", "down"):
        raise InputError("--light-y", "'up' or 'down'", repr(y_axis))
    layout = layout or detect_photometric(src)
    if layout is None:
        raise FormatError(src, "light_directions.txt (DiLiGenT), lights.txt with NAME.K.tga images (Seitz) or "
                          "a lights.csv (generic)", "none of these")
    if layout not in LAYOUTS:
        raise InputError("photometric layout", f"one of {LAYOUTS}", repr(layout))
    sc = {"diligent": _scan_diligent, "seitz": _scan_seitz, "csv": _scan_csv}[layout](src)
    raw = np.asarray(sc["vectors"], np.float64).reshape(-1, 3)
    if y_axis == "down":
        raw = raw * np.array([1.0, -1.0, 1.0])
    U, lengths = _normalise_lights(raw, sc["light_file"])
    inten = sc["intensities"]
    if inten is not None:
        inten = np.asarray(inten, np.float64).reshape(-1, 3)
        if not np.all(np.isfinite(inten)) or np.any(inten <= 0):
            raise FormatError(sc["intensity_file"], "positive light intensities",
                              f"{int(np.sum(~(inten > 0)))} zero, negative or non-finite")
    if len(set(map(str, sc["files"]))) != len(sc["files"]):
        raise FormatError(sc["light_file"], "each image listed once", "a repeated file name")
    listed = {f.name for f in sc["files"]} | {Path(str(sc[k])).name for k in ("light_file", "intensity_file", "mask",
                                                                           "normals") if sc.get(k) is not None}
    listed |= {"filenames.txt", "light_intensities.txt", "normal.txt", "Normal_gt.png", "Normal_gt.mat"}
    ignored = [c.name for c in sorted(src.iterdir()) if c.is_file() and c.name not in listed]
    sc.update(layout=layout, vectors=U, raw_vectors=raw, intensities=inten, vector_lengths=lengths, ignored=ignored)
    return sc


def describe_photometric(src, layout: str | None = None) -> dict:
    """What ``btfstudio info`` says of a photometric-stereo folder (only the first image is decoded)."""
    from ..imageio import read_image
    sc = scan_photometric(src, layout)
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        first, info = read_image(sc["files"][0])
    h, w = first.shape[:2]
    ang = vectors_to_angles(sc["vectors"])
    return {"format": "photometric", "layout": sc["layout"], "path": str(Path(src)), "views": 1,
            "lights": len(sc["files"]), "height": int(h), "width": int(w), "images": len(sc["files"]),
            "raw_bytes": int(len(sc["files"]) * h * w * 3), "theta_v_deg": [0.0, 0.0],
            "theta_l_deg": [float(ang[:, 0].min()), float(ang[:, 0].max())],
            "ignored": len(sc["ignored"]), "image_format": info["format"], "source_encoding": info["encoding"],
            "light_file": sc["light_file"].name, "intensities": sc["intensities"] is not None,
            "mask": sc["mask"].name if sc["mask"] else None, "ground_truth": sc["normals"].name if sc["normals"] else None}


# --------------------------------------------------------------------------- import

def _resize_mask(m, target, resize):
    if target is None:
        return m
    r = resize_image(np.repeat(m[..., None].astype(np.float32), 3, axis=2), target, resize)[..., 0]
    return r >= 0.5


def _resize_normals(n, target, resize):
    if target is None:
        return n
    r = resize_image(n.astype(np.float32), target, resize)
    ln = np.linalg.norm(r, axis=2, keepdims=True)
    return np.where(ln > 1e-6, r / np.maximum(ln, 1e-12), 0.0).astype(np.float32)


def import_photometric(src, out, *, layout: str | None = None, encoding: str = "auto", y_axis: str = "up",
                       size=None, resize: str = "area", dtype: str = "float32", material: str | None = None,
                       divide_intensities: bool = True, overwrite: bool = False, progress=None) -> dict:
    """Import a photometric-stereo folder (one view, N lights) into a new dataset.

    Parameters
    ----------
    src, out
        The folder and the dataset to create (built beside it and renamed at the end; nothing is left
        on error; a cancelled import resumes).
    layout : {'diligent', 'seitz', 'csv'}, optional
        Default: detected (see the module docstring).
    encoding : {'auto', 'srgb', 'linear'}
        See :data:`btfstudio.core.imageio.ENCODING_DOC` (DiLiGenT's 16-bit PNGs are linear under 'auto';
        Seitz's 8-bit TGAs sRGB).
    y_axis : {'up', 'down'}
        Direction of the light vectors' y axis in the image.
    size, resize, dtype, material, overwrite, progress
        As for :func:`btfstudio.core.formats.utia.import_utia`; the mask and normals are resized too.
    divide_intensities : bool
        Divide each image by its light's intensity (default); the intensities are recorded either way.

    Returns
    -------
    dict
        The summary (``dataset``, ``layout``, ``lights``, size, encodings, ``intensities_divided``,
        ``mask_pixels``, ``ground_truth`` and the folders of the stored ``mask`` and ``ground_truth``).
    """
    src = Path(src)
    sc = scan_photometric(src, layout, y_axis=y_axis)
    target = parse_size(size)
    n = len(sc["files"])
    tally = EncodingTally(src, encoding)
    from ..imageio import read_image
    img0 = tally.decode(read_image, sc["files"][0], encoding)
    H0, W0 = check_image_shape(img0, None, sc["files"][0], "the first image")
    H, W = resize_image(np.zeros((H0, W0, 3), np.float32), target, resize).shape[:2] if target else (H0, W0)
    # everything but the pixels is read and checked before anything is written
    mask = read_mask(sc["mask"], (H0, W0)) if sc["mask"] is not None else None
    normals = read_normals(sc["normals"], (H0, W0)) if sc["normals"] is not None else None
    inten = sc["intensities"]
    divisor = inten if (inten is not None and divide_intensities) else np.ones((n, 3))
    angles = vectors_to_angles(sc["vectors"])
    params = {"format": "photometric", "layout": sc["layout"], "encoding": encoding, "y_axis": y_axis,
              "size": list(target) if target else None, "resize": resize, "dtype": dtype,
              "divide_intensities": bool(divide_intensities)}
    prov = provenance_step("import", params, [str(src.resolve())])
    name = material or (sc.get("name") or src.name)
    key = source_key(src, "photometric", {**params, "material": material})
    attrs = {"source_format": "photometric", "layout": sc["layout"], "source_encoding": tally.label(),
             "encoding": encoding, "source_size": [H0, W0],
             "light_vectors": sc["vectors"].tolist(), "light_vectors_as_written": sc["raw_vectors"].tolist(),
             "light_intensities": None if inten is None else inten.tolist(),
             "intensities_divided": bool(inten is not None and divide_intensities),
             "light_files": [str(f.relative_to(src)) if f.is_relative_to(src) else f.name for f in sc["files"]],
             "light_frame": "x right, y up, z towards the viewer (y_axis=%s in the source)" % y_axis}
    with staged_dataset(out, overwrite=overwrite, resume_key=key) as stage:
        ds = stage.open(lambda p: create_dataset(
            p, make_sampling("view", [(0.0, 0.0)]), make_sampling("photometric-lights", angles), H, W,
            dtype=dtype, material=name, provenance=prov, attrs=attrs))
        with ds:
            written = ds.written
            for l, f in enumerate(sc["files"]):
                if written[0, l]:
                    continue
                img = img0 if l == 0 else tally.decode(read_image, f, encoding)
                check_image_shape(img, (H0, W0), f, f"light {l}")
                check_finite(img, f, "the image")
                img = img / divisor[l].astype(np.float32)
                ds.write_image(0, l, resize_image(img, target, resize))
                report(progress, l + 1, n, f.name)
            enc = tally.finish()
            ds.attrs.update(source_encoding=enc["source_encoding"], source_encodings=enc["source_encodings"])
    saved = {}
    with open_dataset(out, "a") as ds:
        if mask is not None:
            m = _resize_mask(mask, target, resize)
            d = ds.save_derived("mask", {"mask": m}, {"source": str(sc["mask"]), "pixels": int(m.sum())},
                                [provenance_step("import.mask", {}, [str(sc["mask"])])])
            saved["mask"] = str(d.path)
        if normals is not None:
            nn = _resize_normals(normals, target, resize)
            d = ds.save_derived("ground_truth", {"normals": nn},
                                {"source": str(sc["normals"]), "frame": "x right, y up, z towards the viewer"},
                                [provenance_step("import.ground_truth", {}, [str(sc["normals"])])],
                                ground_truth=True)
            saved["ground_truth"] = str(d.path)
    return {"dataset": str(out), "format": "photometric", "layout": sc["layout"], "views": 1, "lights": n,
            "height": H, "width": W, "images": n, **enc, "source_size": [H0, W0],
            "intensities": inten is not None, "intensities_divided": bool(inten is not None and divide_intensities),
            "mask_pixels": None if mask is None else int(_resize_mask(mask, target, resize).sum()),
            "ground_truth": normals is not None, "saved_paths": saved, "ignored": len(sc["ignored"])}


# --------------------------------------------------------------------------- export (DiLiGenT layout)

def export_diligent(dataset, dst, *, view: int = 0, intensities=None, seed: int | None = None,
                    overwrite: bool = False, progress=None) -> dict:
    """Write one view of a dataset as a DiLiGenT folder (16-bit linear PNGs, light files, mask, normals).

    Parameters
    ----------
    dataset : path or BTFDataset
    dst : path
        The folder to create (built under a temporary name, renamed at the end).
    view : int
        The view exported.
    intensities : (N, 3) array, 'random' or None
        Light intensities multiplied into the images (and written to ``light_intensities.txt``);
        'random' draws them in [0.5, 1.5] per light and channel with ``seed`` (a test of the importer's
        division); None = all ones. A common scale keeps the brightest value within 16 bits; it is folded
        into the written intensities, so importing divides it out exactly.
    """
    import cv2
    import scipy.io as sio

    from .. import atomic
    from ._common import public_mode
    from .utia import _replace_dir
    ds, own = (open_dataset(dataset), True) if not hasattr(dataset, "read_image") else (dataset, False)
    try:
        ds._check_index(view)
        N = ds.n_lights
        if isinstance(intensities, str):
            if intensities != "random":
                raise InputError("intensities", "an (N, 3) array, 'random' or None", repr(intensities))
            I = np.random.default_rng(seed).uniform(0.5, 1.5, (N, 3))
        elif intensities is None:
            I = np.ones((N, 3))
        else:
            I = np.asarray(intensities, np.float64).reshape(N, 3)
        rf = ds.read_reflectance_field(view)
        peak = float(np.max(rf * I[:, None, None, :].astype(np.float32)))
        s = 1.0 / peak if peak > 0 else 1.0
        I = I * s
        L = ds.lights.vectors
        dst = Path(dst)
        ctx = atomic.atomic_dir(dst) if not (overwrite and dst.exists()) else _replace_dir(dst)
        with ctx as tmp:
            public_mode(tmp)
            names = [f"{k + 1:03d}.png" for k in range(N)]
            for k in range(N):
                q = np.round(np.clip(rf[k] * I[k].astype(np.float32), 0, 1) * 65535).astype(np.uint16)
                ok, buf = cv2.imencode(".png", cv2.cvtColor(q, cv2.COLOR_RGB2BGR))
                if not ok:
                    raise FormatError(tmp / names[k], "a PNG encoding", "OpenCV refused the image")
                (tmp / names[k]).write_bytes(buf.tobytes())
                report(progress, k + 1, N, names[k])
            (tmp / "filenames.txt").write_text("\n".join(names) + "\n")
            (tmp / "light_directions.txt").write_text("".join(f"{x!r} {y!r} {z!r}\n" for x, y, z in L.tolist()))
            (tmp / "light_intensities.txt").write_text("".join(f"{r!r} {g!r} {b!r}\n" for r, g, b in I.tolist()))
            wrote = ["images", "filenames.txt", "light_directions.txt", "light_intensities.txt"]
            if ds.has_derived("mask"):
                m = ds.load_derived("mask").array("mask")
                ok, buf = cv2.imencode(".png", (m.astype(np.uint8) * 255))
                (tmp / "mask.png").write_bytes(buf.tobytes())
                wrote.append("mask.png")
            if ds.has_derived("ground_truth") and "normals" in ds.load_derived("ground_truth").array_names:
                nrm = ds.load_derived("ground_truth").array("normals").astype(np.float64)
                sio.savemat(str(tmp / "Normal_gt.mat"), {"Normal_gt": nrm})
                wrote.append("Normal_gt.mat")
        return {"out": str(dst), "format": "diligent", "view": int(view), "views": 1, "lights": N, "images": N,
                "files": wrote, "intensity_scale": s}
    finally:
        if own:
            ds.close()
