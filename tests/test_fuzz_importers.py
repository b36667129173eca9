"""Hostile input, fuzzed: every importer, fed mutated headers, truncated files, huge declared sizes and
wrong bit depths, ends either in a complete import or in our error naming the file, and writes nothing
on error. Bounded examples (CI stays fast); the seeds of the valid sources are fixed."""
import shutil
import struct
import tempfile
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from _psfixtures import scene, write_csv, write_diligent, write_seitz
from btfstudio.core import formats
from btfstudio.core.errors import BTFStudioError
from btfstudio.core.store import create_dataset

SETTINGS = settings(max_examples=10, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
_BUILT: dict = {}


def _tiny_dataset(path: Path):
    rng = np.random.default_rng(0)
    views = [(0.0, 0.0), (30.0, 0.0)]
    lights = [(0.0, 0.0), (30.0, 90.0), (45.0, 180.0)]
    with create_dataset(path, views, lights, 8, 8) as ds:
        for v in range(2):
            for l in range(3):
                ds.write_image(v, l, rng.uniform(0.05, 0.9, (8, 8, 3)).astype(np.float32))
    return path


def _source(kind: str) -> Path:
    """A valid source of each kind, built once per session in a temporary folder."""
    if kind in _BUILT:
        return _BUILT[kind]
    root = Path(tempfile.mkdtemp(prefix=f"fuzz-{kind}-"))
    sc = scene(16, 18, n=6, seed=1)
    if kind == "diligent":
        src = write_diligent(root / "d", sc)
    elif kind == "seitz":
        src = write_seitz(root / "psm", sc)
    elif kind == "csv":
        src = write_csv(root / "c", sc)
    else:
        ds = _tiny_dataset(root / "tiny.btfd")
        src = {"utia": root / "u", "ubo2003": root / "u.zip", "ubo2014": root / "u.btf"}[kind]
        formats.export_dataset(ds, kind, src)
    _BUILT[kind] = src
    return src


def _files(src: Path) -> list[Path]:
    return sorted(p for p in (src.rglob("*") if src.is_dir() else [src]) if p.is_file())


def _fix_png_crc(b: bytearray) -> None:
    if b[:8] == b"\x89PNG\r\n\x1a\n" and len(b) >= 33:
        b[29:33] = struct.pack(">I", zlib.crc32(bytes(b[12:29])) & 0xFFFFFFFF)


MUTATIONS = {    # one strategy per kind of damage, so that every kind is tried on every importer
    "bytes": st.tuples(st.just("bytes"), st.integers(0, 200), st.binary(min_size=1, max_size=8)),
    "truncate": st.tuples(st.just("truncate"), st.floats(0.0, 0.99), st.just(b"")),
    "huge": st.tuples(st.just("huge"), st.sampled_from([(60000, 60000), (40000, 1), (1, 2 ** 31 - 1), (0, 5),
                                                        (20000, 20000)]), st.just(b"")),
    "bitdepth": st.tuples(st.just("bitdepth"), st.sampled_from([0, 3, 5, 7, 9, 12, 15, 32, 255]), st.just(b"")),
    "text": st.tuples(st.just("text"), st.integers(0, 5), st.text(min_size=0, max_size=40)),
}


def _mutate(f: Path, mut) -> None:
    kind, a, b = mut
    data = bytearray(f.read_bytes())
    if kind == "bytes":
        i = min(a, max(len(data) - 1, 0))
        data[i:i + len(b)] = b
        _fix_png_crc(data) if a >= 29 else None
    elif kind == "truncate":
        data = data[: int(len(data) * a)]
    elif kind == "huge":
        w, h = a
        if data[:8] == b"\x89PNG\r\n\x1a\n":
            data[16:24] = struct.pack(">II", w, h)
            _fix_png_crc(data)
        elif f.suffix.lower() == ".tga" and len(data) >= 18:
            data[12:16] = struct.pack("<HH", min(w, 65535), min(h, 65535))
        elif len(data) >= 16:          # JPEG/zip/btf/text: overwrite a size-like field near the start
            data[8:16] = struct.pack("<II", w & 0xFFFFFFFF, h & 0xFFFFFFFF)
    elif kind == "bitdepth":
        if data[:8] == b"\x89PNG\r\n\x1a\n":
            data[24] = a
            _fix_png_crc(data)
        elif f.suffix.lower() == ".tga" and len(data) >= 18:
            data[16] = a
        elif len(data) > 20:
            data[20] = a
    elif kind == "text":
        lines = data.decode("latin-1").splitlines(keepends=True)
        if lines:
            lines[a % len(lines)] = b + "\n"
        data = bytearray("".join(lines).encode("utf-8", "replace"))
    f.write_bytes(bytes(data))


def _run(kind: str, which: int, mut):
    src0 = _source(kind)
    work = Path(tempfile.mkdtemp(prefix="fuzzrun-"))
    try:
        src = work / src0.name
        if src0.is_dir():
            shutil.copytree(src0, src)
            if kind == "seitz":              # lights.txt sits beside the object folder
                shutil.copy(src0.parent / "lights.txt", work / "lights.txt")
        else:
            shutil.copy(src0, src)
        files = _files(src) + ([work / "lights.txt"] if kind == "seitz" else [])
        target = files[which % len(files)]
        _mutate(target, mut)
        out = work / "out.btfd"
        fmt = "photometric" if kind in ("diligent", "seitz", "csv") else kind
        try:
            formats.import_dataset(fmt, src, out)
        except BTFStudioError as exc:
            msg = str(exc)
            assert str(work) in msg or target.name in msg, f"error does not name the file: {msg}"
            leftovers = [p.name for p in work.iterdir() if p.name not in (src.name, "lights.txt")]
            assert not leftovers, f"an import that failed left {leftovers}"
        else:
            assert (out / "btf.json").exists()
        # describing the source (btfstudio info) never ends in a traceback either
        try:
            formats.describe(src)
        except BTFStudioError:
            pass
    finally:
        shutil.rmtree(work, ignore_errors=True)


@pytest.mark.parametrize("damage", sorted(MUTATIONS))
@pytest.mark.parametrize("kind", ["utia", "ubo2003", "ubo2014", "diligent", "seitz", "csv"])
def test_importers_fuzzed(kind, damage):
    @SETTINGS
    @given(which=st.integers(0, 1000), mut=MUTATIONS[damage])
    def check(which, mut):
        _run(kind, which, mut)
    check()


def test_bomb_png_in_a_utia_folder(tmp_path):
    src = _source("utia")
    work = tmp_path / "u"
    shutil.copytree(src, work)
    f = _files(work)[0]
    b = bytearray(f.read_bytes())
    b[16:24] = struct.pack(">II", 60000, 60000)
    _fix_png_crc(b)
    f.write_bytes(bytes(b))
    with pytest.raises(BTFStudioError, match=f"{f.name}.*60000 x 60000"):
        formats.import_dataset("utia", work, tmp_path / "o.btfd")
    assert not (tmp_path / "o.btfd").exists()
