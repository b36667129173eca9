"""UBO2014 ``.btf`` files (Bonn BTF database): import by reconstructing the images; DFMF/BDI export.

The byte layout below was worked out from two public readers, Bonn's own MATLAB ``btflib``
(cgbonn/btflib: ``read_meta_data``, ``read_bidir_sampling``, ``read_common_header``,
``read_ubo_{dfmf,fmf,pvf,bdi}``, ``undecorrelate``, ``restore_dynamic_range``) and Z. Velinov's C++
``btf.hh`` (zeroeffects/btf); no code was copied. All numbers are little-endian.

Signature (ASCII, no terminator) and what it selects::

    !DFMF08FCR   decorrelated full-matrix factorisation, per channel   (rotations block: yes)
    !FMF12FCER   full-matrix factorisation with an extension header     (rotations: yes)
    !FMF06FCR    full-matrix factorisation                              (rotations: yes)
    !FMF06FC     full-matrix factorisation                              (rotations: no)
    !PVF06FCR    per-view factorisation (PCA per view)                  (rotations: yes)
    !PVF06FC     per-view factorisation                                 (rotations: no)
    !BDIF06R2!   bidirectional image file: raw half-float ABRDFs        (rotations: yes)

Common header (all but the legacy PVF)::

    meta block   u32 size (bytes of the whole block, itself included), u32 version,
                 char[80] measurement setup, char[80] image sensor, char[80] light source,
                 f32 pixels per mm, f32[3] RGB scale factor,
                 version>1: u32 cosine flag (cos θ_light multiplied into the data),
                 version>2: u32 n + char[n] measurement XML,
                 version>3: u32 channels, per channel u32 n + char[n] name;  else 3 channels "RGB"
    sampling     u32 n_views; per view: f32 θ_v, f32 φ_v (radians), u32 n_lights, n_lights × (f32 θ_l, f32 φ_l)
                 (every view repeats the light list; we require the same list for every view)
    size         u32 width, u32 height
    rotations    (signatures with R) u32 n + n × f32[3×3] local frames

Scalars of the factor matrices are described by a u8 size: 2 = IEEE half, 4 = float32, 8 = float64.
A matrix of ``rows × K`` is stored row-major. Direction index ``lv = light + n_lights · view``;
pixel index ``xy = x + width · y`` with row y = 0 the top of the image (as btflib shows it; btf.hh
flips rows for OpenGL).

``DFMF`` after the common header: u32 max components, i32 colour model, f32[3] colour mean,
f32[3×3] colour transform (row-major); then per channel c: u8 scalar size, u32 K, u32 rows, u32 cols,
K × S (singular values), rows × K U, cols × K S·Vᵀ. Usually rows = n_lights·n_views (U indexed by
lv) and cols = width·height (S·V indexed by xy); the transposed arrangement (rows = pixels) is also
read. Channel value = Σ_k U[lv, k] · SxV[xy, k].

``FMF`` after the common header: (``!FMF12FCER`` only) u8 header version; ≥1: u32 dynamic-range
reduction method; ≥2: u32 h, u32 w + h×w half-float height map; then u32 K, u8 scalar size, u32 K,
u32 rows, u32 cols, K × S, rows × K U, cols × K SxV with rows = channels·n_lights·n_views (index
c + C·lv) and cols = pixels, or rows = channels·pixels (index c + C·xy) and cols = n_lights·n_views.

``PVF`` after the signature: i32 magic; 301074 marks the legacy layout (u32 K, u32 width, u32 height,
u32 view slots, sampling; no meta block), otherwise the common header follows from the magic's
offset, then u32 K, u32 view slots. Per view slot: u8 scalar size, u32 K, u32 n_weights,
u32 dimension, K eigenvalues, dimension means M, dimension × K components C, n_weights × K weights W.
With dimension = C·n_lights: value(c, l, xy) = W[xy]·C[c + C·l] + M[c + C·l]; with dimension =
C·pixels and n_weights = n_lights: value = C[c + C·xy]·W[l] + M[c + C·xy].

``BDI`` after the common meta block and sampling: u32 width, u32 height, u32 scan lines per chunk,
u8 compression (0 full, 1 bzip2 chunks, 2 sparse), u8[width·height] mask of stored ABRDFs (index xy),
rotations, then chunks: u32 byte count + data. A chunk holds width·scan-lines stored ABRDFs (the last
may hold fewer) in xy order; an ABRDF is n_views·n_lights·channels half floats, channel fastest,
then light, then view. (btflib reads only compression 2; our bzip2 support of 1 follows the flag's
documented meaning and is untested against real files.)

Decoding, in btflib's order: reconstruct the channel values; undo the colour model (0 RGB, 1 YUV,
3 PCA: values·T + mean, 4 YCoCg, 9 log-Y YUV, 10 log-YUV, 11 log-Y with U/Y, V/Y, 12 log-RGB; ε = 1e-5;
2 Lab and the spectral models 5, 6 are refused); undo the dynamic-range reduction (FMF: exp(v) − ε);
divide by cos θ_light when the cosine flag is set (cos clipped at ``min_cos``).
"""
from __future__ import annotations

import bz2
import os
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import atomic
from ..errors import FormatError, InputError
from ..progress import report
from ..store import create_dataset, open_dataset, provenance_step
from ._common import MAX_SIDE, check_finite, make_sampling, parse_size, public_mode, resize_image, select, source_key, staged_dataset

SIGNATURES = {
    # signature: (layout, rotations block, extension flag)
    "!DFMF08FCR": ("DFMF", True, False),
    "!FMF12FCER": ("FMF", True, True),
    "!FMF06FCR": ("FMF", True, False),
    "!FMF06FC": ("FMF", False, False),
    "!PVF06FCR": ("PVF", True, False),
    "!PVF06FC": ("PVF", False, False),
    "!BDIF06R2!": ("BDI", True, True),
}
PVF_LEGACY_MAGIC = 301074
DRR_EPS = 1e-5
MAX_DIRECTIONS = 100_000
MAX_CHANNELS = 64
YUV2RGB = np.array([[1.0, 0.0, 1.13983], [1.0, -0.39465, -0.5806], [1.0, 2.03211, 0.0]])
YCOCG2RGB = np.array([[1.0, 1.0, -1.0], [1.0, 0.0, 1.0], [1.0, -1.0, -1.0]])
COLOUR_MODELS = {0: "RGB", 1: "YUV", 2: "Lab", 3: "PCA", 4: "YCoCg", 5: "spectral", 6: "spectral-linear",
                 9: "logY-UV", 10: "logY-logU-logV", 11: "logY-U/Y-V/Y", 12: "log-RGB"}
_SCALARS = {2: np.dtype("<f2"), 4: np.dtype("<f4"), 8: np.dtype("<f8")}

__all__ = ["UBO2014File", "read_header", "import_ubo2014", "export_ubo2014", "write_dfmf", "write_fmf",
           "write_pvf", "write_bdi", "SIGNATURES"]


# --------------------------------------------------------------------------- byte reader

class _Cursor:
    """Bounds-checked little-endian reads from a file; every shortfall is a FormatError."""

    def __init__(self, path: Path):
        self.path = path
        self.fh = open(path, "rb")
        self.size = os.fstat(self.fh.fileno()).st_size
        self.pos = 0

    def close(self):
        self.fh.close()

    def remaining(self) -> int:
        return self.size - self.pos

    def need(self, n: int, what: str) -> None:
        if n < 0 or n > self.remaining():
            raise FormatError(self.path, f"{n} bytes of {what} at offset {self.pos}",
                              f"only {self.remaining()} bytes left (truncated or corrupt file)")

    def read(self, n: int, what: str) -> bytes:
        self.need(n, what)
        self.fh.seek(self.pos)
        b = self.fh.read(n)
        if len(b) != n:  # pragma: no cover - file changed under us
            raise FormatError(self.path, f"{n} bytes of {what}", f"{len(b)}")
        self.pos += n
        return b

    def u8(self, what):
        return self.read(1, what)[0]

    def u32(self, what):
        return struct.unpack("<I", self.read(4, what))[0]

    def i32(self, what):
        return struct.unpack("<i", self.read(4, what))[0]

    def f32(self, n, what) -> np.ndarray:
        return np.frombuffer(self.read(4 * n, what), "<f4").astype(np.float64)

    def skip(self, n, what):
        self.need(n, what)
        self.pos += n

    def matrix(self, rows: int, cols: int, scalar: int, what: str) -> "_Block":
        """Reserve a rows × cols matrix of the given scalar size (read lazily through a memory map)."""
        if scalar not in _SCALARS:
            raise FormatError(self.path, f"a scalar size of 2, 4 or 8 bytes for {what}", str(scalar))
        n = rows * cols * scalar
        self.need(n, what)
        blk = _Block(self.pos, rows, cols, _SCALARS[scalar])
        self.pos += n
        return blk


@dataclass
class _Block:
    offset: int
    rows: int
    cols: int
    dtype: np.dtype

    def load(self, path, cols: int | None = None) -> np.ndarray:
        """The matrix (first ``cols`` columns) as float32."""
        if self.rows * self.cols == 0:
            return np.zeros((self.rows, cols or self.cols), np.float32)
        mm = np.memmap(path, dtype=self.dtype, mode="r", offset=self.offset, shape=(self.rows, self.cols))
        try:
            a = np.array(mm[:, :cols] if cols else mm, dtype=np.float32)
        finally:
            del mm
        return a


# --------------------------------------------------------------------------- header

@dataclass
class UBO2014File:
    """A parsed UBO2014 file: header fields and where its factors lie (nothing big is loaded)."""

    path: Path
    signature: str
    layout: str
    views_deg: np.ndarray
    lights_deg: np.ndarray
    width: int
    height: int
    channels: int = 3
    channel_names: list = field(default_factory=lambda: ["R", "G", "B"])
    meta_version: int = 0
    measurement_setup: str = ""
    image_sensor: str = ""
    light_source: str = ""
    ppmm: float = 0.0
    rgb_scale: tuple = (1.0, 1.0, 1.0)
    cosine_flag: bool = False
    xml: str = ""
    rotations: int = 0
    colour_model: int = 0
    colour_mean: np.ndarray = field(default_factory=lambda: np.zeros(3))
    colour_transform: np.ndarray = field(default_factory=lambda: np.eye(3))
    drr_method: int = 0
    scalar_size: int = 4
    components: list = field(default_factory=list)   # per channel (DFMF), per view slot (PVF) or [K]
    blocks: dict = field(default_factory=dict)
    bdi: dict = field(default_factory=dict)

    @property
    def n_views(self) -> int:
        return len(self.views_deg)

    @property
    def n_lights(self) -> int:
        return len(self.lights_deg)

    def summary(self) -> dict:
        return {"signature": self.signature, "layout": self.layout, "views": self.n_views, "lights": self.n_lights,
                "height": self.height, "width": self.width, "channels": self.channels,
                "colour_model": COLOUR_MODELS.get(self.colour_model, str(self.colour_model)),
                "scalar_bytes": self.scalar_size, "components": list(self.components),
                "cosine_flag": bool(self.cosine_flag), "dynamic_range_reduction": int(self.drr_method),
                "ppmm": float(self.ppmm), "rotations": int(self.rotations)}


def _cstr(b: bytes) -> str:
    return b.split(b"\x00", 1)[0].decode("latin-1")


def _read_meta(cur: _Cursor, f: UBO2014File) -> None:
    start = cur.pos
    size = cur.u32("meta block size")
    f.meta_version = cur.u32("meta block version")
    f.measurement_setup = _cstr(cur.read(80, "measurement setup"))
    f.image_sensor = _cstr(cur.read(80, "image sensor"))
    f.light_source = _cstr(cur.read(80, "light source"))
    f.ppmm = float(cur.f32(1, "pixels per mm")[0])
    f.rgb_scale = tuple(float(x) for x in cur.f32(3, "RGB scale factor"))
    if f.meta_version > 1:
        f.cosine_flag = bool(cur.u32("cosine flag"))
    if f.meta_version > 2:
        n = cur.u32("XML length")
        f.xml = cur.read(n, "measurement XML").decode("utf-8", "replace")
    if f.meta_version > 3:
        nc = cur.u32("channel count")
        if not 0 < nc <= MAX_CHANNELS:
            raise FormatError(cur.path, f"1..{MAX_CHANNELS} colour channels", str(nc))
        names = []
        for _ in range(nc):
            n = cur.u32("channel name length")
            names.append(cur.read(n, "channel name").decode("latin-1"))
        f.channels, f.channel_names = nc, names
    if cur.pos - start != size:
        raise FormatError(cur.path, f"a meta block of {size} bytes (its size field)",
                          f"{cur.pos - start} bytes for version {f.meta_version}")


def _read_sampling(cur: _Cursor, f: UBO2014File) -> None:
    nv = cur.u32("number of views")
    if not 0 < nv <= MAX_DIRECTIONS or nv * 12 > cur.remaining():
        raise FormatError(cur.path, f"1..{MAX_DIRECTIONS} view directions that fit in the file", str(nv))
    views = np.empty((nv, 2))
    lights = None
    for v in range(nv):
        views[v] = cur.f32(2, f"view {v} direction")
        nl = cur.u32(f"number of lights of view {v}")
        if not 0 < nl <= MAX_DIRECTIONS:
            raise FormatError(cur.path, f"1..{MAX_DIRECTIONS} light directions for view {v}", str(nl))
        ls = cur.f32(2 * nl, f"light directions of view {v}").reshape(nl, 2)
        if lights is None:
            lights = ls
        elif ls.shape != lights.shape or not np.allclose(ls, lights, atol=1e-5):
            raise FormatError(cur.path, "the same light directions for every view",
                              f"view {v} has {nl} lights" + ("" if nl != len(lights) else " at other angles"))
    for name, a in (("view", views), ("light", lights)):
        if not np.all(np.isfinite(a)) or np.any(a[:, 0] < -1e-4) or np.any(a[:, 0] > np.pi / 2 + 1e-4):
            raise FormatError(cur.path, f"{name} polar angles in [0, π/2] radians", "values outside (or NaN)")
    f.views_deg = _to_deg(views)
    f.lights_deg = _to_deg(lights)


def _to_deg(a: np.ndarray) -> np.ndarray:
    d = np.degrees(a)
    d[:, 0] = np.clip(d[:, 0], 0.0, 90.0)
    d[:, 1] = np.mod(d[:, 1], 360.0)
    d[:, 1][d[:, 0] < 1e-6] = 0.0
    d = np.where(np.abs(d - np.round(d)) < 1e-3, np.round(d), d)   # float32 radians → the integral degrees
    d[:, 1] = np.mod(d[:, 1], 360.0)
    return d


def _read_size_rotations(cur: _Cursor, f: UBO2014File, rotations: bool) -> None:
    f.width = cur.u32("width")
    f.height = cur.u32("height")
    if not (0 < f.width <= MAX_SIDE and 0 < f.height <= MAX_SIDE):
        raise FormatError(cur.path, f"an image size in 1..{MAX_SIDE}", f"{f.width}x{f.height}")
    if rotations:
        _read_rotations(cur, f)


def _read_rotations(cur, f):
    n = cur.u32("number of rotations")
    cur.skip(36 * n, f"{n} rotation matrices")
    f.rotations = n


def _signature(cur: _Cursor) -> str:
    head = cur.read(min(10, cur.remaining()), "signature")
    for sig in sorted(SIGNATURES, key=len, reverse=True):
        if head.startswith(sig.encode()):
            cur.pos = len(sig)
            return sig
    raise FormatError(cur.path, f"a UBO2014 signature ({', '.join(SIGNATURES)})", repr(head))


def read_header(path) -> UBO2014File:
    """Parse a UBO2014 file's header and locate its factors (validating every size against the file)."""
    path = Path(path)
    if not path.is_file():
        raise FormatError(path, "a UBO2014 .btf file", "no such file" if not path.exists() else "a folder")
    cur = _Cursor(path)
    try:
        sig = _signature(cur)
        layout, rot, ext = SIGNATURES[sig]
        f = UBO2014File(path, sig, layout, np.zeros((0, 2)), np.zeros((0, 2)), 0, 0)
        if layout == "PVF":
            magic = cur.i32("PVF magic number")
            if magic == PVF_LEGACY_MAGIC:
                _parse_pvf(cur, f, legacy=True)
            else:
                cur.pos -= 4
                _read_meta(cur, f)
                _read_sampling(cur, f)
                _read_size_rotations(cur, f, rot)
                _parse_pvf(cur, f, legacy=False)
        elif layout == "BDI":
            _read_meta(cur, f)
            _read_sampling(cur, f)
            _parse_bdi(cur, f, rot, ext)
        else:
            _read_meta(cur, f)
            _read_sampling(cur, f)
            _read_size_rotations(cur, f, rot)
            (_parse_dfmf if layout == "DFMF" else _parse_fmf)(cur, f, ext)
        if f.channels != 3:
            raise FormatError(path, "3 colour channels (RGB or a decorrelated RGB)", f"{f.channels} channels")
        if layout != "BDI" and cur.remaining():
            raise FormatError(path, f"the file to end after the {layout} factors at byte {cur.pos}",
                              f"{cur.remaining()} extra bytes")
        return f
    finally:
        cur.close()


def _check_colour_model(cur, f):
    if f.colour_model not in (0, 1, 3, 4, 9, 10, 11, 12):
        raise FormatError(cur.path, "a supported colour model (0 RGB, 1 YUV, 3 PCA, 4 YCoCg, 9-12 log variants)",
                          f"{f.colour_model} ({COLOUR_MODELS.get(f.colour_model, 'unknown')})")


def _parse_dfmf(cur: _Cursor, f: UBO2014File, ext) -> None:
    cur.u32("maximum number of components")
    f.colour_model = cur.i32("colour model")
    _check_colour_model(cur, f)
    f.colour_mean = cur.f32(3, "colour mean")
    f.colour_transform = cur.f32(9, "colour transform").reshape(3, 3)
    nlv, npx = f.n_lights * f.n_views, f.width * f.height
    f.blocks = {"U": [], "SxV": []}
    f.components = []
    for c in range(f.channels):
        scalar = cur.u8(f"scalar size of channel {c}")
        k = cur.u32(f"components of channel {c}")
        rows = cur.u32(f"U rows of channel {c}")
        cols = cur.u32(f"SxV rows of channel {c}")
        if (rows, cols) not in ((nlv, npx), (npx, nlv)):
            raise FormatError(cur.path, f"channel {c} factors of {nlv} directions × {npx} pixels (either order)",
                              f"{rows} × {cols}")
        if not 0 < k <= min(rows, cols):
            raise FormatError(cur.path, f"1..{min(rows, cols)} components in channel {c}", str(k))
        cur.matrix(1, k, scalar, f"singular values of channel {c}")
        f.blocks["U"].append(cur.matrix(rows, k, scalar, f"U of channel {c}"))
        f.blocks["SxV"].append(cur.matrix(cols, k, scalar, f"S·Vᵀ of channel {c}"))
        f.blocks.setdefault("transposed", rows == npx and nlv != npx)
        f.components.append(k)
        f.scalar_size = scalar


def _parse_fmf(cur: _Cursor, f: UBO2014File, ext) -> None:
    if ext:
        hv = cur.u8("FMF header version")
        if hv >= 1:
            f.drr_method = cur.u32("dynamic range reduction method")
        if hv >= 2:
            h = cur.u32("height map rows")
            w = cur.u32("height map columns")
            if h * w:
                cur.matrix(h, w, 2, "height map")
        if hv >= 3:
            raise FormatError(cur.path, "FMF header version ≤ 2", str(hv))
    cur.u32("number of components")
    scalar = cur.u8("scalar size")
    k = cur.u32("number of components")
    rows = cur.u32("U rows")
    cols = cur.u32("SxV rows")
    C, nlv, npx = f.channels, f.n_lights * f.n_views, f.width * f.height
    if (rows, cols) not in ((C * nlv, npx), (C * npx, nlv)):
        raise FormatError(cur.path, f"factors of {C}·{nlv} × {npx} or {C}·{npx} × {nlv}", f"{rows} × {cols}")
    if not 0 < k <= min(rows, cols):
        raise FormatError(cur.path, f"1..{min(rows, cols)} components", str(k))
    cur.matrix(1, k, scalar, "singular values")
    f.blocks = {"U": cur.matrix(rows, k, scalar, "U"), "SxV": cur.matrix(cols, k, scalar, "S·Vᵀ"),
                "transposed": rows == C * npx and nlv != npx}
    f.components = [k]
    f.scalar_size = scalar


def _parse_pvf(cur: _Cursor, f: UBO2014File, legacy: bool) -> None:
    if legacy:
        cur.u32("number of components")
        f.width = cur.u32("width")
        f.height = cur.u32("height")
        if not (0 < f.width <= MAX_SIDE and 0 < f.height <= MAX_SIDE):
            raise FormatError(cur.path, f"an image size in 1..{MAX_SIDE}", f"{f.width}x{f.height}")
        slots = cur.u32("view slots")
        _read_sampling(cur, f)
    else:
        cur.u32("number of components")
        slots = cur.u32("view slots")
    if slots != f.n_views:
        raise FormatError(cur.path, f"one factorisation per view ({f.n_views})", f"{slots} view slots")
    C, nl, npx = f.channels, f.n_lights, f.width * f.height
    f.blocks = {"slots": []}
    f.components = []
    for v in range(slots):
        scalar = cur.u8(f"scalar size of view slot {v}")
        k = cur.u32(f"components of view slot {v}")
        nw = cur.u32(f"weights of view slot {v}")
        dim = cur.u32(f"dimension of view slot {v}")
        if (dim, nw) not in ((C * nl, npx), (C * npx, nl)):
            raise FormatError(cur.path, f"view slot {v} of {C}·{nl} × {npx} or {C}·{npx} × {nl}", f"{dim} × {nw}")
        if not 0 < k <= max(dim, nw):
            raise FormatError(cur.path, f"a positive number of components in view slot {v}", str(k))
        cur.matrix(1, k, scalar, f"eigenvalues of view slot {v}")
        m = cur.matrix(1, dim, scalar, f"means of view slot {v}")
        cm = cur.matrix(dim, k, scalar, f"components of view slot {v}")
        w = cur.matrix(nw, k, scalar, f"weights of view slot {v}")
        f.blocks["slots"].append({"M": m, "C": cm, "W": w, "per_pixel": dim == C * npx and nl != npx})
        f.components.append(k)
        f.scalar_size = scalar


def _parse_bdi(cur: _Cursor, f: UBO2014File, rot: bool, ext: bool) -> None:
    f.width = cur.u32("width")
    f.height = cur.u32("height")
    if not (0 < f.width <= MAX_SIDE and 0 < f.height <= MAX_SIDE):
        raise FormatError(cur.path, f"an image size in 1..{MAX_SIDE}", f"{f.width}x{f.height}")
    lines = cur.u32("scan lines per chunk")
    if not 0 < lines <= f.height:
        raise FormatError(cur.path, f"1..{f.height} scan lines per chunk", str(lines))
    compression = cur.u8("compression") if ext else 1
    if compression not in (0, 1, 2):
        raise FormatError(cur.path, "BDI compression 0 (full), 1 (bzip2) or 2 (sparse)", str(compression))
    npx = f.width * f.height
    mask = np.frombuffer(cur.read(npx, "ABRDF mask"), np.uint8) != 0
    if rot:
        _read_rotations(cur, f)
    stored = int(mask.sum())
    per_chunk = f.width * lines
    n_chunks = -(-stored // per_chunk)
    abrdf = f.channels * f.n_lights * f.n_views
    chunks = []
    for c in range(n_chunks):
        nbytes = cur.u32(f"size of chunk {c}")
        n_abrdf = min(per_chunk, stored - c * per_chunk)
        if compression != 1 and nbytes != n_abrdf * abrdf * 2:
            raise FormatError(cur.path, f"{n_abrdf * abrdf * 2} bytes in chunk {c} ({n_abrdf} ABRDFs)", str(nbytes))
        chunks.append((cur.pos, nbytes, n_abrdf))
        cur.skip(nbytes, f"chunk {c}")
    f.scalar_size = 2
    f.bdi = {"mask": mask, "chunks": chunks, "compression": compression, "abrdf": abrdf}


# --------------------------------------------------------------------------- decoding

def _undo_colour(vals: np.ndarray, f: UBO2014File) -> np.ndarray:
    """(..., 3) decorrelated values to RGB (btflib's undecorrelate)."""
    m, eps = f.colour_model, DRR_EPS
    v = vals.astype(np.float64)
    if m == 0:
        out = v
    elif m == 1:
        out = v @ YUV2RGB.T
    elif m == 3:
        out = v @ f.colour_transform + f.colour_mean
    elif m == 4:
        out = v @ YCOCG2RGB.T
    elif m == 9:
        v[..., 0] = np.exp(v[..., 0]) - eps
        out = v @ YUV2RGB.T
    elif m == 10:
        v[..., 0] = np.exp(v[..., 0]) - eps
        v[..., 1:] = np.sign(v[..., 1:]) * np.exp(np.abs(v[..., 1:]) + np.log(eps))
        out = v @ YUV2RGB.T
    elif m == 11:
        v[..., 0] = np.exp(v[..., 0]) - eps
        v[..., 1:] *= (v[..., :1] + eps)
        out = v @ YUV2RGB.T
    elif m == 12:
        out = np.exp(v) - eps
    else:  # pragma: no cover - refused when parsing
        raise FormatError(f.path, "a supported colour model", str(m))
    if f.drr_method:
        out = np.exp(out) - eps
    return out


def _to_rgb(vals: np.ndarray, f: UBO2014File, lights: list, *, remove_cosine: bool, min_cos: float,
            apply_rgb_scale: bool) -> np.ndarray:
    """(n, H, W, 3) decoded channel values of lights ``lights`` to linear RGB float32."""
    out = _undo_colour(vals, f)
    if remove_cosine and f.cosine_flag:
        cos = np.maximum(np.cos(np.radians(f.lights_deg[lights, 0])), min_cos)
        out = out / cos[:, None, None, None]
    if apply_rgb_scale:
        out = out * np.asarray(f.rgb_scale)
    return out.astype(np.float32)


class _Decoder:
    """Reconstructs the images of one view (all or some lights) from the factors."""

    def __init__(self, f: UBO2014File, quality: float = 1.0):
        self.f = f
        self.q = float(quality)
        if not 0 < self.q <= 1:
            raise InputError("quality", "a fraction of the components in (0, 1]", str(quality))
        self.cache: dict = {}

    def _k(self, k):
        return max(1, int(round(self.q * k)))

    def _load(self, key, blk: _Block, k=None):
        if key not in self.cache:
            self.cache[key] = blk.load(self.f.path, k)
        return self.cache[key]

    def view(self, v: int, lights: list) -> np.ndarray:
        f = self.f
        H, W, C, nl = f.height, f.width, f.channels, f.n_lights
        lv = np.asarray(lights) + nl * v
        out = np.empty((len(lights), H * W, C), np.float32)
        if f.layout == "DFMF":
            for c in range(C):
                k = self._k(f.components[c])
                U = self._load(("U", c), f.blocks["U"][c], k)
                S = self._load(("S", c), f.blocks["SxV"][c], k)
                pix, dirs = (U, S) if f.blocks["transposed"] else (S, U)
                out[:, :, c] = (pix @ dirs[lv].T).T
        elif f.layout == "FMF":
            k = self._k(f.components[0])
            U = self._load("U", f.blocks["U"], k)
            S = self._load("S", f.blocks["SxV"], k)
            if f.blocks["transposed"]:   # U: rows c + C·xy, SxV: rows lv
                for c in range(C):
                    out[:, :, c] = (U[c::C] @ S[lv].T).T
            else:                        # U: rows c + C·lv, SxV: rows xy
                for c in range(C):
                    out[:, :, c] = (S @ U[c + C * lv].T).T
        elif f.layout == "PVF":
            slot = f.blocks["slots"][v]
            k = self._k(f.components[v])
            M = slot["M"].load(f.path)[0]
            Cm = slot["C"].load(f.path, k)
            Wt = slot["W"].load(f.path, k)
            li = np.asarray(lights)
            if slot["per_pixel"]:        # C: rows c + C·xy, W: rows l
                for c in range(C):
                    out[:, :, c] = (Cm[c::C] @ Wt[li].T).T + M[c::C][None, :]
            else:                        # C: rows c + C·l, W: rows xy
                for c in range(C):
                    rows = c + C * li
                    out[:, :, c] = (Wt @ Cm[rows].T).T + M[rows][:, None]
        else:
            raise FormatError(f.path, "a factorised layout", f.layout)  # pragma: no cover
        return out.reshape(len(lights), H, W, C)


def _bdi_to_cube(f: UBO2014File, cube_path: Path, progress=None) -> np.memmap:
    """Scatter a BDI's ABRDF chunks into a [view, light, H, W, C] float32 memory map (chunk by chunk)."""
    H, W, C, nl, nv = f.height, f.width, f.channels, f.n_lights, f.n_views
    cube = np.lib.format.open_memmap(cube_path, mode="w+", dtype=np.float32, shape=(nv, nl, H * W, C))
    xy = np.flatnonzero(f.bdi["mask"])
    done = 0
    with open(f.path, "rb") as fh:
        for ci, (off, nbytes, n_abrdf) in enumerate(f.bdi["chunks"]):
            fh.seek(off)
            raw = fh.read(nbytes)
            if f.bdi["compression"] == 1:
                try:
                    raw = bz2.decompress(raw)
                except (OSError, ValueError) as exc:
                    raise FormatError(f.path, f"a bzip2 stream in chunk {ci}", str(exc)) from exc
                if len(raw) != n_abrdf * f.bdi["abrdf"] * 2:
                    raise FormatError(f.path, f"{n_abrdf * f.bdi['abrdf'] * 2} bytes in chunk {ci} decompressed",
                                      str(len(raw)))
            a = np.frombuffer(raw, "<f2").astype(np.float32).reshape(n_abrdf, nv, nl, C)
            cube[:, :, xy[done:done + n_abrdf], :] = a.transpose(1, 2, 0, 3)
            done += n_abrdf
            report(progress, ci + 1, len(f.bdi["chunks"]), f"BDI chunk {ci + 1}/{len(f.bdi['chunks'])}")
    return cube


# --------------------------------------------------------------------------- import

def import_ubo2014(src, out, *, size=None, resize: str = "area", dtype: str = "float32", material: str | None = None,
                   quality: float = 1.0, remove_cosine: bool = True, min_cos: float = 1e-3,
                   apply_rgb_scale: bool = False, light_batch: int = 16, encoding: str = "auto",
                   overwrite: bool = False, progress=None) -> dict:
    """Import a UBO2014 ``.btf`` file into a new dataset by reconstructing every image.

    Parameters
    ----------
    src, out, size, resize, dtype, material, overwrite, progress
        As for :func:`btfstudio.core.formats.utia.import_utia`.
    quality : float
        Fraction of the stored components used (btflib's ``quality``; 1 = all, exact reconstruction).
    remove_cosine : bool
        Divide by cos θ_light when the file says it was multiplied in (btflib does).
    min_cos : float
        Lower clip of that cosine (grazing lights).
    apply_rgb_scale : bool
        Multiply by the header's RGB scale factor (btflib does not; recorded in attrs either way).
    light_batch : int
        Lights reconstructed together per matrix product (memory ≈ light_batch·H·W·12 bytes).
    encoding : {'auto', 'srgb', 'linear'}
        The stored values are floating point: 'auto' and 'linear' take them as linear radiance, 'srgb'
        decodes them with the sRGB transfer function (for files made from sRGB photographs).
    """
    from ..imageio import apply_encoding_float, check_encoding
    check_encoding(encoding)
    src = Path(src)
    f = read_header(src)
    target = parse_size(size)
    H0, W0 = f.height, f.width
    H, W = resize_image(np.zeros((H0, W0, 3), np.float32), target, resize).shape[:2] if target else (H0, W0)
    nv, nl = f.n_views, f.n_lights
    label = f"{f.layout.lower()}-{'srgb' if encoding == 'srgb' else 'linear'}-f{8 * f.scalar_size}"
    attrs = {"source_format": "ubo2014", "source_encoding": label, "encoding": encoding,
             "source_size": [H0, W0], "ubo2014": f.summary(), "measurement_setup": f.measurement_setup,
             "image_sensor": f.image_sensor, "light_source": f.light_source, "ppmm": f.ppmm,
             "rgb_scale_factor": list(f.rgb_scale),
             "measurement_xml": f.xml if len(f.xml) <= 65536 else f.xml[:65536] + "...[truncated]"}
    prov = provenance_step("import", {"format": "ubo2014", "size": list(target) if target else None,
                                      "resize": resize, "dtype": dtype, "quality": quality,
                                      "remove_cosine": remove_cosine, "min_cos": min_cos,
                                      "apply_rgb_scale": apply_rgb_scale, "encoding": encoding},
                           [str(src.resolve())])
    name = material or src.stem
    key = source_key(src, "ubo2014", {**prov["params"], "material": material, "light_batch": int(light_batch)})
    with staged_dataset(out, overwrite=overwrite, resume_key=key) as stage:
        ds = stage.open(lambda p: create_dataset(
            p, make_sampling("ubo2014-views", f.views_deg), make_sampling("ubo2014-lights", f.lights_deg), H, W,
            dtype=dtype, material=name, provenance=prov, attrs=attrs))
        with ds:
            written = ds.written
            if f.layout == "BDI":
                sub = progress.sub(0.0, 0.5) if progress is not None else None
                cube = _bdi_to_cube(f, stage.path.parent / "bdi-cube.npy", sub)
                get = lambda v, ls: np.asarray(cube[v, ls]).reshape(len(ls), H0, W0, f.channels)  # noqa: E731
                base = 0.5
            else:
                dec = _Decoder(f, quality)
                get = dec.view
                base = 0.0
            batch = max(1, int(light_batch))
            done = 0
            for v in range(nv):
                for l0 in range(0, nl, batch):
                    ls = list(range(l0, min(nl, l0 + batch)))
                    done += len(ls)
                    if written[v, ls].all():
                        continue
                    rgb = _to_rgb(get(v, ls), f, ls, remove_cosine=remove_cosine, min_cos=min_cos,
                                  apply_rgb_scale=apply_rgb_scale)
                    check_finite(rgb, src, f"the reconstructed images of view {v}")
                    rgb = apply_encoding_float(rgb, encoding)
                    for i, l in enumerate(ls):
                        ds.write_image(v, l, resize_image(rgb[i], target, resize))
                    if progress is not None:
                        progress.update(base + (1 - base) * done / (nv * nl), 1.0, f"view {v + 1}/{nv}")
            if f.layout == "BDI":
                del cube
                (stage.path.parent / "bdi-cube.npy").unlink(missing_ok=True)
    return {"dataset": str(out), "format": "ubo2014", "layout": f.layout, "signature": f.signature,
            "views": nv, "lights": nl, "height": H, "width": W, "images": nv * nl, "source_size": [H0, W0],
            "encoding": encoding, "source_encoding": label, "source_encodings": {label: nv * nl}, "warnings": [],
            "components": f.components if f.layout != "PVF" else [min(f.components), max(f.components)],
            "colour_model": COLOUR_MODELS.get(f.colour_model)}


# --------------------------------------------------------------------------- writers

def _meta_block(*, setup="BTF Studio", sensor="", light="", ppmm=0.0, rgb_scale=(1.0, 1.0, 1.0),
                cosine_flag=False, xml="", channel_names=("R", "G", "B"), version=4) -> bytes:
    body = b"".join(s.encode("latin-1")[:79].ljust(80, b"\x00") for s in (setup, sensor, light))
    body += struct.pack("<f3f", float(ppmm), *map(float, rgb_scale))
    if version > 1:
        body += struct.pack("<I", int(bool(cosine_flag)))
    if version > 2:
        x = xml.encode("utf-8")
        body += struct.pack("<I", len(x)) + x
    if version > 3:
        body += struct.pack("<I", len(channel_names))
        for n in channel_names:
            b = n.encode("latin-1")
            body += struct.pack("<I", len(b)) + b
    return struct.pack("<II", 8 + len(body), version) + body


def _sampling_block(views_deg, lights_deg) -> bytes:
    v = np.radians(np.asarray(views_deg, np.float64).reshape(-1, 2)).astype("<f4")
    l = np.radians(np.asarray(lights_deg, np.float64).reshape(-1, 2)).astype("<f4")
    lb = struct.pack("<I", len(l)) + l.tobytes()
    return struct.pack("<I", len(v)) + b"".join(row.tobytes() + lb for row in v)


def _common(views_deg, lights_deg, height, width, rotations: bool, meta: dict) -> bytes:
    b = _meta_block(**meta) + _sampling_block(views_deg, lights_deg) + struct.pack("<II", width, height)
    if rotations:
        b += struct.pack("<I", 0)
    return b


def _scalars(a, scalar_size: int) -> bytes:
    if scalar_size not in _SCALARS:
        raise InputError("scalar_size", "2 (half), 4 or 8 bytes", str(scalar_size))
    a = np.asarray(a, np.float64)
    if scalar_size == 2 and np.any(np.abs(a) > 65504):
        raise InputError("factors", "values within half-float range (|x| ≤ 65504)", f"max {np.abs(a).max():.4g}")
    return np.ascontiguousarray(a, dtype=_SCALARS[scalar_size]).tobytes()


def _write(path, chunks) -> Path:
    path = Path(path)
    with atomic.atomic_path(path, durable=False) as tmp:
        with open(tmp, "wb") as fh:
            for c in chunks:
                fh.write(c)
        public_mode(tmp)
    return path


def write_dfmf(path, views_deg, lights_deg, height: int, width: int, U, SxV, S=None, *, colour_model: int = 0,
               colour_mean=(0.0, 0.0, 0.0), colour_transform=None, scalar_size: int = 2, meta: dict | None = None) -> Path:
    """Write a ``!DFMF08FCR`` file from per-channel factors (lists of 3 arrays).

    ``U[c]`` is (n_lights·n_views, K_c) indexed by ``light + n_lights·view``; ``SxV[c]`` is
    (height·width, K_c) indexed by ``x + width·y``; ``S[c]`` the K_c singular values (stored, unused).
    """
    nlv = len(np.asarray(lights_deg).reshape(-1, 2)) * len(np.asarray(views_deg).reshape(-1, 2))
    parts = [b"!DFMF08FCR", _common(views_deg, lights_deg, height, width, True, meta or {})]
    K = max(np.asarray(u).shape[1] for u in U)
    T = np.eye(3) if colour_transform is None else np.asarray(colour_transform, np.float64)
    parts.append(struct.pack("<Ii", K, colour_model) + np.asarray(colour_mean, "<f4").tobytes()
                 + np.asarray(T, "<f4").tobytes())
    for c in range(3):
        u, sv = np.asarray(U[c]), np.asarray(SxV[c])
        k = u.shape[1]
        if u.shape != (nlv, k) or sv.shape != (height * width, k):
            raise InputError(f"channel {c} factors", f"U ({nlv}, K) and SxV ({height * width}, K)",
                             f"{u.shape} and {sv.shape}")
        s = np.ones(k) if S is None else np.asarray(S[c]).reshape(-1)[:k]
        parts += [struct.pack("<BIII", scalar_size, k, nlv, height * width), _scalars(s, scalar_size),
                  _scalars(u, scalar_size), _scalars(sv, scalar_size)]
    return _write(path, parts)


def write_fmf(path, views_deg, lights_deg, height: int, width: int, U, SxV, S=None, *, scalar_size: int = 2,
              extended: bool = True, drr_method: int = 0, meta: dict | None = None) -> Path:
    """Write an FMF file (``!FMF12FCER`` when ``extended``, else ``!FMF06FC``): ``U`` is (3·n_lights·n_views, K)
    indexed by ``c + 3·lv``, ``SxV`` is (height·width, K)."""
    u, sv = np.asarray(U), np.asarray(SxV)
    k = u.shape[1]
    parts = [b"!FMF12FCER" if extended else b"!FMF06FC",
             _common(views_deg, lights_deg, height, width, extended, meta or {})]
    if extended:
        parts.append(struct.pack("<BI", 1, drr_method))
    s = np.ones(k) if S is None else np.asarray(S).reshape(-1)[:k]
    parts += [struct.pack("<IBIII", k, scalar_size, k, u.shape[0], sv.shape[0]), _scalars(s, scalar_size),
              _scalars(u, scalar_size), _scalars(sv, scalar_size)]
    return _write(path, parts)


def write_pvf(path, views_deg, lights_deg, height: int, width: int, slots, *, scalar_size: int = 4,
              meta: dict | None = None) -> Path:
    """Write a ``!PVF06FC`` file; ``slots`` is one (M, C, W) per view with M (3·n_lights,), C (3·n_lights, K)
    indexed by ``c + 3·l`` and W (height·width, K)."""
    parts = [b"!PVF06FC", _common(views_deg, lights_deg, height, width, False, meta or {})]
    k_max = max(np.asarray(c).shape[1] for _, c, _ in slots)
    parts.append(struct.pack("<II", k_max, len(slots)))
    for m, c, w in slots:
        c, w, m = np.asarray(c), np.asarray(w), np.asarray(m).reshape(-1)
        k = c.shape[1]
        parts += [struct.pack("<BIII", scalar_size, k, w.shape[0], c.shape[0]), _scalars(np.ones(k), scalar_size),
                  _scalars(m, scalar_size), _scalars(c, scalar_size), _scalars(w, scalar_size)]
    return _write(path, parts)


def write_bdi(path, dataset, *, scan_lines: int = 4, compression: int = 2, views=None, lights=None,
              meta: dict | None = None, progress=None) -> Path:
    """Write a dataset as a ``!BDIF06R2!`` file (half-float ABRDFs in chunks of ``scan_lines`` rows).

    Reads ``scan_lines`` rows of every image at a time (memory ≈ V·L·scan_lines·W·12 bytes).
    ``compression`` 2 (sparse, all pixels stored) or 0 (full) or 1 (bzip2 chunks).
    """
    ds, own = (open_dataset(dataset), True) if not hasattr(dataset, "read_window") else (dataset, False)
    try:
        vs = select(views, ds.n_views, "views")
        ls = select(lights, ds.n_lights, "lights")
        H, W = ds.height, ds.width
        scan_lines = max(1, min(int(scan_lines), H))
        head = [b"!BDIF06R2!", _meta_block(**(meta or {})),
                _sampling_block(ds.views.angles_deg[vs], ds.lights.angles_deg[ls]),
                struct.pack("<IIIB", W, H, scan_lines, compression), np.ones(H * W, np.uint8).tobytes(),
                struct.pack("<I", 0)]

        def chunks():
            yield from head
            for y0 in range(0, H, scan_lines):
                y1 = min(H, y0 + scan_lines)
                win = ds.read_window(y0, y1, 0, W, views=vs, lights=ls)       # (V, L, h, W, 3)
                data = _scalars(win.transpose(2, 3, 0, 1, 4), 2)              # (h, W, V, L, 3): ABRDF-major
                if compression == 1:
                    data = bz2.compress(data)
                yield struct.pack("<I", len(data)) + data
                report(progress, y1, H, f"rows {y0}-{y1}")
        return _write(path, chunks())
    finally:
        if own:
            ds.close()


def _streamed_svd(ds, vs, ls, channel_fn, k: int, n_iter: int, seed: int, progress=None,
                  direct_bytes: int = 256 << 20):
    """Truncated SVD of the (|ls|·|vs|) × (H·W) matrix of one channel.

    A matrix of at most ``direct_bytes`` (float64) is decomposed exactly in memory; a larger one by a
    randomised SVD streamed one reflectance field at a time (memory ≈ (directions + pixels)·(k + 10)
    floats), exact when k ≥ rank."""
    nl, npx = len(ls), ds.height * ds.width
    nlv = nl * len(vs)
    k = min(k, nlv, npx)
    rng = np.random.default_rng(seed)
    p = min(k + 10, nlv, npx)

    def rows(v):
        rf = ds.read_reflectance_field(v)[ls]                 # (L, H, W, 3)
        return channel_fn(rf).reshape(nl, npx).astype(np.float64)

    if nlv * npx * 8 <= direct_bytes:                        # small enough: exact SVD of the whole matrix
        A = np.vstack([rows(v) for v in vs])
        Ua, s, Vt = np.linalg.svd(A, full_matrices=False)
        return Ua[:, :k], s[:k], (s[:k, None] * Vt[:k]).T
    omega = rng.standard_normal((npx, p))
    Y = np.vstack([rows(v) @ omega for v in vs])             # A Ω
    for _ in range(n_iter):
        Q, _ = np.linalg.qr(Y)
        Z = np.zeros((npx, Q.shape[1]))
        for i, v in enumerate(vs):
            Z += rows(v).T @ Q[i * nl:(i + 1) * nl]          # Aᵀ Q
        Z, _ = np.linalg.qr(Z)
        Y = np.vstack([rows(v) @ Z for v in vs])             # A Z
    Q, _ = np.linalg.qr(Y)
    B = np.zeros((Q.shape[1], npx))
    for i, v in enumerate(vs):
        B += Q[i * nl:(i + 1) * nl].T @ rows(v)              # Qᵀ A
    Ub, s, Vt = np.linalg.svd(B, full_matrices=False)
    U = Q @ Ub[:, :k]
    return U, s[:k], (s[:k, None] * Vt[:k]).T                 # U, S, S·Vᵀ (pixels × k)


def export_ubo2014(dataset, dst, *, layout: str = "dfmf", components: int | None = None, colour_model: int = 0,
                   scalar_size: int = 2, n_iter: int = 2, seed: int = 0, views=None, lights=None,
                   max_default_components: int = 128, progress=None) -> dict:
    """Export a dataset as a UBO2014 file.

    Parameters
    ----------
    layout : {'dfmf', 'bdi'}
        ``dfmf``: per-channel truncated SVD (``!DFMF08FCR``); ``bdi``: raw half-float ABRDFs.
    components : int, optional
        Components per channel (default: the full rank min(directions, pixels), exact up to the scalar
        precision, capped at ``max_default_components``). Memory ≈ (directions + pixels)·(K + 10)·8
        bytes per channel.
    colour_model : {0, 1}
        0 = RGB channels, 1 = YUV decorrelation (Bonn's choice: more components for Y).
    scalar_size : {2, 4}
        Half or single precision factors.
    n_iter, seed
        Power iterations and seed of the streamed randomised SVD.
    """
    ds, own = (open_dataset(dataset), True) if not hasattr(dataset, "read_image") else (dataset, False)
    try:
        vs = select(views, ds.n_views, "views")
        ls = select(lights, ds.n_lights, "lights")
        meta = {"setup": f"BTF Studio export of {ds.material or ds.path.name}"}
        if layout == "bdi":
            write_bdi(dst, ds, views=vs, lights=ls, meta=meta, progress=progress)
            return {"out": str(dst), "format": "ubo2014", "layout": "BDI", "views": len(vs), "lights": len(ls)}
        if layout != "dfmf":
            raise InputError("layout", "'dfmf' or 'bdi'", repr(layout))
        if colour_model not in (0, 1):
            raise InputError("colour_model", "0 (RGB) or 1 (YUV) for export", str(colour_model))
        fwd = np.eye(3) if colour_model == 0 else np.linalg.inv(YUV2RGB)
        k = components or min(len(vs) * len(ls), ds.height * ds.width, int(max_default_components))
        Us, Ss, SVs = [], [], []
        for c in range(3):
            fn = (lambda rf, c=c: rf @ fwd[c])
            sub = progress.sub(c / 3, (c + 1) / 3) if progress is not None else None
            report(sub, 0, 1, f"channel {c}: streamed SVD")
            U, S, SV = _streamed_svd(ds, vs, ls, fn, k, n_iter, seed + c, sub)
            Us.append(U)
            Ss.append(S)
            SVs.append(SV)
            report(sub, 1, 1, f"channel {c} done")
        write_dfmf(dst, ds.views.angles_deg[vs], ds.lights.angles_deg[ls], ds.height, ds.width, Us, SVs, Ss,
                   colour_model=colour_model, scalar_size=scalar_size, meta=meta)
        return {"out": str(dst), "format": "ubo2014", "layout": "DFMF", "views": len(vs), "lights": len(ls),
                "components": [u.shape[1] for u in Us], "scalar_bytes": scalar_size}
    finally:
        if own:
            ds.close()
