"""Image file helpers: PNG/EXR/TIFF reading and writing with BTF Studio's conventions.

Images in memory are float32 linear RGB (H, W, 3), row 0 at the top. How a file's code values become
linear radiance is explicit: :func:`decode_image` / :func:`read_image` take ``encoding`` 'auto' (8-bit
files sRGB, 16-bit and float files linear), 'srgb' or 'linear' and report what they applied
(:data:`ENCODING_DOC`). Headers are checked before decoding (:func:`sniff_header`), so a file declaring
an absurd size is refused with our error instead of reaching the decoder. All writes are atomic.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from . import atomic
from .colour import srgb8_to_linear, srgb_to_linear, to_srgb8
from .errors import InputError


def write_png_srgb(path, image, exposure: float = 1.0) -> Path:
    """Write linear float RGB (or gray) as 8-bit sRGB PNG."""
    a = to_srgb8(image, exposure)
    return write_png8(path, a)


def write_png8(path, array) -> Path:
    """Write uint8 RGB (H, W, 3) or gray (H, W) as PNG, atomically."""
    atomic.write_bytes(path, encode_png8(array, path), durable=False)
    return Path(path)


def encode_png8(array, name="<image>") -> bytes:
    """PNG bytes of uint8/uint16 RGB (H, W, 3) or gray (H, W) pixels."""
    a = np.asarray(array)
    if a.dtype != np.uint8 and a.dtype != np.uint16:
        raise InputError(name, "uint8 or uint16 pixels", str(a.dtype))
    if a.ndim == 3:
        a = cv2.cvtColor(np.ascontiguousarray(a[..., :3]), cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(".png", a)
    if not ok:
        raise InputError(name, "an image OpenCV can encode as PNG", f"shape {a.shape}")
    return buf.tobytes()


def encode_png_srgb(image, exposure: float = 1.0) -> bytes:
    a = to_srgb8(image, exposure)
    if a.ndim == 3:
        a = cv2.cvtColor(a, cv2.COLOR_RGB2BGR)
    return cv2.imencode(".png", a)[1].tobytes()


def read_image_linear(path) -> np.ndarray:
    """Read PNG/JPEG (sRGB, linearised), 16-bit PNG/TIFF (linear) or EXR (linear) to float32 RGB."""
    path = Path(path)
    if not path.exists():
        raise InputError(path, "an image file", "no such file")
    flags = cv2.IMREAD_UNCHANGED
    a = cv2.imread(str(path), flags)
    if a is None:
        raise InputError(path, "a readable PNG, JPEG, TIFF or EXR image", "undecodable content")
    return _to_linear_rgb(a, path)


def decode_image_linear(data: bytes, name: str = "<bytes>") -> np.ndarray:
    """Decode with ``encoding='auto'`` (see :func:`decode_image`); hostile headers raise FormatError."""
    return decode_image(data, name, "auto")[0]


def _to_linear_rgb(a, name) -> np.ndarray:
    if a.ndim == 2:
        a = np.repeat(a[..., None], 3, axis=2)
    elif a.shape[2] == 4:
        a = cv2.cvtColor(a, cv2.COLOR_BGRA2RGB)
    elif a.shape[2] == 3:
        a = cv2.cvtColor(a, cv2.COLOR_BGR2RGB)
    else:
        raise InputError(name, "1, 3 or 4 channels", f"{a.shape[2]}")
    if a.dtype == np.uint8:
        return srgb8_to_linear(a)
    if a.dtype == np.uint16:
        return (a.astype(np.float32) / 65535.0)
    return a.astype(np.float32)


# --------------------------------------------------------------------------- explicit encodings

#: how the code values of an image file are turned into linear radiance
ENCODINGS = ("auto", "srgb", "linear")

#: largest pixel count (width × height) a decoder is asked to allocate for one image; a header that
#: declares more (a "decompression bomb": a few hundred bytes declaring 60000 × 60000 pixels) is refused
MAX_PIXELS = 1 << 27

#: largest image side accepted (same bound as the format importers)
MAX_SIDE = 1 << 15

ENCODING_DOC = """\
How code values become linear radiance (``--encoding``):

* ``auto`` (default): decided per file from its bit depth. 8-bit integer files (PNG, JPEG, TGA,
  8-bit TIFF) are sRGB-encoded (IEC 61966-2-1) and linearised; 16-bit integer files (PNG, TIFF) are
  taken as linear (value / 65535), the convention of measurement sets such as DiLiGenT; floating-point
  files (EXR, float TIFF) and UBO2014 data are linear.
* ``srgb``: every file is sRGB-encoded, whatever its depth (16-bit and float values are decoded with
  the sRGB transfer function too).
* ``linear``: every file holds linear values (8-bit: value / 255). Declaring 8-bit data linear
  warns (:class:`~btfstudio.core.errors.ColourEncodingWarning`): 8 bits are too few for linear
  radiance, and such files are nearly always sRGB.

The encoding actually applied is reported per file as ``<format>-<srgb|linear><bits>``
(``png-srgb8``, ``png-linear16``, ``tga-srgb8``, ``exr-linear-half`` ...)."""


def check_encoding(encoding: str) -> str:
    if encoding not in ENCODINGS:
        raise InputError("--encoding", f"one of {ENCODINGS}", repr(encoding))
    return encoding


def _be16(b, i):
    return (b[i] << 8) | b[i + 1]


def sniff_header(data: bytes, name: str = "<bytes>") -> dict | None:
    """Format, declared size and bit depth of an image from its first bytes, without decoding it.

    Returns ``{"format", "width", "height", "bits"}`` (``bits`` None when the header does not say) for
    PNG, JPEG, TGA and TIFF, or None for other content. Raises :class:`FormatError` when a header
    is cut short or declares a size above :data:`MAX_SIDE` per side or :data:`MAX_PIXELS` in all, so
    a hostile header never reaches a decoder that would allocate the buffer it asks for.
    """
    from .errors import FormatError
    b = memoryview(data)
    info = None
    if bytes(b[:8]) == b"\x89PNG\r\n\x1a\n":
        if len(b) < 26 or bytes(b[12:16]) != b"IHDR":
            raise FormatError(name, "a PNG file with an IHDR chunk", f"{len(b)} bytes without a complete IHDR")
        w = int.from_bytes(b[16:20], "big")
        h = int.from_bytes(b[20:24], "big")
        bits = int(b[24])
        if bits not in (1, 2, 4, 8, 16):
            raise FormatError(name, "a PNG bit depth of 1, 2, 4, 8 or 16", f"bit depth {bits}")
        info = {"format": "png", "width": w, "height": h, "bits": bits}
    elif bytes(b[:3]) == b"\xff\xd8\xff":
        i = 2
        n = len(b)
        while i + 4 <= n:
            if b[i] != 0xFF:
                i += 1
                continue
            m = b[i + 1]
            if m in (0xD8, 0x01) or 0xD0 <= m <= 0xD7 or m == 0xFF:
                i += 1 if m == 0xFF else 2
                continue
            seg = _be16(b, i + 2)
            if 0xC0 <= m <= 0xCF and m not in (0xC4, 0xC8, 0xCC):
                if i + 9 > n:
                    break
                info = {"format": "jpeg", "bits": int(b[i + 4]), "height": _be16(b, i + 5), "width": _be16(b, i + 7)}
                break
            if m == 0xDA:            # start of scan before any frame header
                break
            i += 2 + seg
        if info is None:
            raise FormatError(name, "a JPEG file with a frame header (SOF)", f"{n} bytes without one")
        if info["bits"] not in (8, 12, 16):
            raise FormatError(name, "a JPEG sample precision of 8 (or 12, 16) bits", f"{info['bits']} bits")
    elif bytes(b[:4]) in (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+"):
        import io

        import tifffile
        try:
            with tifffile.TiffFile(io.BytesIO(bytes(data))) as tf:
                pg = tf.pages[0]
                shape = pg.shape
                bits = int(pg.bitspersample)
        except Exception as exc:           # tifffile raises many kinds on damaged files
            raise FormatError(name, "a readable TIFF header", f"{type(exc).__name__}: {exc}") from exc
        if len(shape) < 2:
            raise FormatError(name, "a 2-D TIFF image", f"shape {shape}")
        hh, ww = (shape[0], shape[1]) if len(shape) == 2 or shape[-1] <= 4 else (shape[-2], shape[-1])
        info = {"format": "tiff", "width": int(ww), "height": int(hh), "bits": bits}
    elif name.lower().endswith(".tga"):
        if len(b) < 18:
            raise FormatError(name, "a TGA file with an 18-byte header", f"{len(b)} bytes")
        kind = int(b[2])
        if kind not in (1, 2, 3, 9, 10, 11):
            raise FormatError(name, "a TGA image type 1, 2, 3, 9, 10 or 11 (colour-mapped, true-colour, grey)",
                              f"type {kind}")
        w = int.from_bytes(b[12:14], "little")
        h = int.from_bytes(b[14:16], "little")
        bits = int(b[16])
        if bits not in (8, 15, 16, 24, 32):
            raise FormatError(name, "a TGA pixel depth of 8, 15, 16, 24 or 32 bits", f"{bits} bits")
        info = {"format": "tga", "width": w, "height": h, "bits": 8}
    if info is not None:
        w, h = info["width"], info["height"]
        if not (0 < w <= MAX_SIDE and 0 < h <= MAX_SIDE) or w * h > MAX_PIXELS:
            raise FormatError(name, f"an image of at most {MAX_SIDE} pixels a side and {MAX_PIXELS} pixels in all",
                              f"a header declaring {w} x {h} pixels")
    return info


def encoding_label(fmt: str, bits: int | str, srgb: bool) -> str:
    """``png-srgb8``, ``png-linear16``, ``exr-linear-half`` ..."""
    return f"{fmt}-{'srgb' if srgb else 'linear'}{'-' if isinstance(bits, str) else ''}{bits}"


def decode_image(data: bytes, name: str = "<bytes>", encoding: str = "auto") -> tuple[np.ndarray, dict]:
    """Decode an image file's bytes to float32 linear RGB (H, W, 3) under an explicit ``encoding``.

    See :data:`ENCODING_DOC` for what ``auto``, ``srgb`` and ``linear`` mean. Returns the image and
    ``{"format", "bits", "srgb", "encoding"}`` where ``encoding`` is the label of what was applied.
    Hostile or damaged content raises :class:`~btfstudio.core.errors.FormatError` naming ``name``
    (never an OpenCV or Pillow traceback); 8-bit data declared linear warns
    (:class:`~btfstudio.core.errors.ColourEncodingWarning`).
    """
    import warnings

    from .errors import ColourEncodingWarning, FormatError
    check_encoding(encoding)
    head = sniff_header(data, name)
    fmt = head["format"] if head else None
    if fmt == "tga":
        a = _decode_tga(data, name)
    else:
        try:
            a = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
        except cv2.error as exc:
            raise FormatError(name, "a decodable PNG, JPEG, TIFF or TGA image",
                              f"OpenCV refused it ({str(exc).strip().splitlines()[-1][:160]})") from None
        if a is None:
            raise FormatError(name, "a decodable PNG, JPEG, TIFF or TGA image", f"{len(data)} undecodable bytes")
        if fmt is None:
            fmt = "image"
    if a.ndim not in (2, 3) or a.size == 0:
        raise FormatError(name, "a 2-D image", f"an array of shape {a.shape}")
    if not (0 < a.shape[0] <= MAX_SIDE and 0 < a.shape[1] <= MAX_SIDE):
        raise FormatError(name, f"an image side in [1, {MAX_SIDE}]", f"{a.shape[0]}x{a.shape[1]}")
    if a.dtype == np.uint8:
        bits, scale = 8, 255.0
    elif a.dtype == np.uint16:
        bits, scale = 16, 65535.0
    elif a.dtype in (np.float32, np.float64, np.float16):
        bits, scale = "float", None
    else:
        raise FormatError(name, "8-bit, 16-bit or floating-point pixels", f"pixels of type {a.dtype}")
    if a.ndim == 2:
        a = np.repeat(a[..., None], 3, axis=2)
    elif a.shape[2] == 4:
        a = cv2.cvtColor(a, cv2.COLOR_BGRA2RGB) if fmt != "tga" else a[..., :3]
    elif a.shape[2] == 3:
        a = cv2.cvtColor(a, cv2.COLOR_BGR2RGB) if fmt != "tga" else a
    elif a.shape[2] == 1:
        a = np.repeat(a, 3, axis=2)
    else:
        raise FormatError(name, "1, 3 or 4 channels", f"{a.shape[2]}")
    srgb = (bits == 8) if encoding == "auto" else (encoding == "srgb")
    if bits == 8 and not srgb:
        warnings.warn(f"{name}: 8-bit data declared linear; 8 bits are too few for linear radiance and such files "
                      f"are nearly always sRGB (use --encoding auto or srgb unless you know otherwise)",
                      ColourEncodingWarning, stacklevel=2)
    if scale is None:
        img = np.asarray(a, np.float32)
        if srgb:
            img = srgb_to_linear(np.clip(img, 0.0, None))
    elif bits == 8 and srgb:
        img = srgb8_to_linear(a)
    else:
        img = a.astype(np.float32) / np.float32(scale)
        if srgb:
            img = srgb_to_linear(img)
    return np.ascontiguousarray(img, np.float32), {"format": fmt, "bits": bits, "srgb": bool(srgb),
                                                   "encoding": encoding_label(fmt, bits, srgb)}


def read_image(path, encoding: str = "auto") -> tuple[np.ndarray, dict]:
    """:func:`decode_image` of a file (PNG, JPEG, TIFF, TGA; EXR through the formats' EXR reader)."""
    from .errors import FormatError
    path = Path(path)
    if path.suffix.lower() == ".exr":
        from .formats.exr import read_exr
        img = read_exr(path)
        srgb = encoding == "srgb"
        if srgb:
            img = srgb_to_linear(np.clip(img, 0.0, None))
        return img, {"format": "exr", "bits": "float", "srgb": srgb, "encoding": encoding_label("exr", "float", srgb)}
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise FormatError(path, "a readable image file", f"{type(exc).__name__}: {exc.strerror or exc}") from None
    return decode_image(data, str(path), encoding)


def apply_encoding_float(img: np.ndarray, encoding: str) -> np.ndarray:
    """Floating-point data (UBO2014, EXR) under ``--encoding``: ``auto``/``linear`` as is, ``srgb`` decoded."""
    check_encoding(encoding)
    if encoding == "srgb":
        return srgb_to_linear(np.clip(np.asarray(img, np.float32), 0.0, None))
    return img


def _decode_tga(data: bytes, name: str) -> np.ndarray:
    """A TGA file (Pillow) as uint8 (H, W, 3) RGB or (H, W) grey; the header was checked by sniff_header."""
    import io

    from PIL import Image, UnidentifiedImageError

    from .errors import FormatError
    try:
        with Image.open(io.BytesIO(data), formats=["TGA"]) as im:
            im.load()
            im = im.convert("L") if im.mode in ("L", "LA", "1") else im.convert("RGB")
            a = np.asarray(im)
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError, EOFError, IndexError, struct_error,
            Image.DecompressionBombError) as exc:
        raise FormatError(name, "a decodable TGA image", f"{type(exc).__name__}: {exc}") from None
    return a


from struct import error as struct_error  # noqa: E402  (Pillow's TGA reader raises it on short files)
