"""Formats: UTIA folders, UBO2003 zips, UBO2014 .btf files - round trips and hostile input.

Every test makes its own tiny files. Source files are written with tools independent of our writers
where that is possible (cv2 for PNG/JPEG, the zipfile module, hand-packed bytes for a DFMF file).
"""
from __future__ import annotations

import json
import struct
import zipfile
from pathlib import Path

import cv2
import numpy as np
import pytest

from btfstudio.core.colour import srgb8_to_linear, to_srgb8
from btfstudio.core.errors import DatasetError, FormatError, InputError
from btfstudio.core.formats import detect, export_dataset, import_dataset
from btfstudio.core.formats import ubo2014 as u14
from btfstudio.core.formats.exr import read_exr, write_exr
from btfstudio.core.geometry import Sampling
from btfstudio.core.store import create_dataset, open_dataset

RINGS = ((0, 1), (45, 4))            # 5 directions: 25 images per dataset
H, W = 6, 8


def _dirs():
    return Sampling.from_rings("tiny", RINGS)


def _smooth_u8(v, l, h=H, w=W):
    yy, xx = np.mgrid[0:h, 0:w]
    base = np.stack([40 + 10 * xx + 3 * v, 60 + 12 * yy + 5 * l, 90 + 4 * (xx + yy) + v + l], -1)
    return np.clip(base, 0, 255).astype(np.uint8)


def _nothing_left(parent: Path, name: str):
    assert not (parent / name).exists()
    leftovers = [p.name for p in parent.iterdir() if p.name.startswith(f".{name}.")]
    assert leftovers == []


# --------------------------------------------------------------------------- UTIA

def _write_utia_png(root: Path, rng, h=H, w=W):
    s = _dirs()
    src = {}
    for tv, pv in s.angles_deg:
        d = root / f"tv{int(tv):03d}_pv{int(pv):03d}"
        d.mkdir(parents=True, exist_ok=True)
        for tl, pl in s.angles_deg:
            img = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
            name = f"tl{int(tl):03d}_pl{int(pl):03d}_tv{int(tv):03d}_pv{int(pv):03d}.png"
            assert cv2.imwrite(str(d / name), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
            src[(tv, pv, tl, pl)] = img
    return src


def test_utia_png_import_exact_and_export_identical(tmp_path, rng):
    src = _write_utia_png(tmp_path / "utia", rng)
    (tmp_path / "utia" / "README.txt").write_text("ignored")
    res = import_dataset("utia", tmp_path / "utia", tmp_path / "a.btfd")
    assert (res["views"], res["lights"], res["height"], res["width"]) == (5, 5, H, W)
    assert res["ignored"] == 1
    with open_dataset(tmp_path / "a.btfd") as ds:
        assert ds.complete
        for v, (tv, pv) in enumerate(ds.views.angles_deg):
            for l, (tl, pl) in enumerate(ds.lights.angles_deg):
                img = ds.read_image(v, l)
                s = src[(tv, pv, tl, pl)]
                np.testing.assert_array_equal(img, srgb8_to_linear(s))      # linearised exactly
                np.testing.assert_array_equal(to_srgb8(img), s)              # and 8-bit exact back
    export_dataset(tmp_path / "a.btfd", "utia", tmp_path / "back")
    n = 0
    for f in (tmp_path / "utia").rglob("*.png"):
        g = tmp_path / "back" / f.relative_to(tmp_path / "utia")
        # pixel-identical always; byte-identical here because the source used OpenCV's default PNG settings
        np.testing.assert_array_equal(cv2.imread(str(f)), cv2.imread(str(g)))
        assert f.read_bytes() == g.read_bytes()
        n += 1
    assert n == 25 and len(list((tmp_path / "back").rglob("*"))) == 25 + 5


def test_utia_exr_half_roundtrip_identical(tmp_path, rng):
    s = _dirs()
    src = {}
    for tv, pv in s.angles_deg:
        for tl, pl in s.angles_deg:
            img = (rng.random((H, W, 3)) * 4).astype(np.float16)
            p = tmp_path / "e" / f"tv{int(tv):03d}_pv{int(pv):03d}" / \
                f"tl{int(tl):03d}_pl{int(pl):03d}_tv{int(tv):03d}_pv{int(pv):03d}.exr"
            write_exr(p, img)
            src[(tv, pv, tl, pl)] = img.astype(np.float32)
    import_dataset("utia", tmp_path / "e", tmp_path / "e.btfd")
    with open_dataset(tmp_path / "e.btfd") as ds:
        assert ds.attrs["source_encoding"] == "exr-half"
        for v, (tv, pv) in enumerate(ds.views.angles_deg):
            for l, (tl, pl) in enumerate(ds.lights.angles_deg):
                np.testing.assert_array_equal(ds.read_image(v, l), src[(tv, pv, tl, pl)])
    export_dataset(tmp_path / "e.btfd", "utia", tmp_path / "e2")       # encoding follows the source: exr
    for f in (tmp_path / "e").rglob("*.exr"):
        g = tmp_path / "e2" / f.relative_to(tmp_path / "e")
        np.testing.assert_array_equal(read_exr(f), read_exr(g))
        assert f.read_bytes() == g.read_bytes()


def test_utia_size_crop_and_area(tmp_path, rng):
    src = _write_utia_png(tmp_path / "u", rng)
    import_dataset("utia", tmp_path / "u", tmp_path / "c.btfd", size="4x6", resize="crop")
    import_dataset("utia", tmp_path / "u", tmp_path / "r.btfd", size=3, resize="area")
    with open_dataset(tmp_path / "c.btfd") as c, open_dataset(tmp_path / "r.btfd") as r:
        assert (c.height, c.width, r.height, r.width) == (4, 6, 3, 3)
        tv, pv = c.views.angles_deg[2]
        tl, pl = c.lights.angles_deg[3]
        full = srgb8_to_linear(src[(tv, pv, tl, pl)])
        np.testing.assert_array_equal(c.read_image(2, 3), full[1:5, 1:7])
        assert abs(float(r.read_image(2, 3).mean()) - float(full.mean())) < 0.05


@pytest.mark.parametrize("damage", ["missing", "size", "wrong_view", "corrupt", "symlink", "mixed", "empty"])
def test_utia_hostile(tmp_path, rng, damage):
    root = tmp_path / "u"
    _write_utia_png(root, rng)
    victim = sorted((root / "tv045_pv090").glob("*.png"))[2]
    if damage == "missing":
        victim.unlink()
    elif damage == "size":
        cv2.imwrite(str(victim), np.zeros((H + 1, W, 3), np.uint8))
    elif damage == "wrong_view":
        victim.rename(root / "tv045_pv180" / victim.name)
    elif damage == "corrupt":
        victim.write_bytes(victim.read_bytes()[:40])
    elif damage == "symlink":
        outside = tmp_path / "outside.png"
        victim.rename(outside)
        victim.symlink_to(outside)
    elif damage == "mixed":
        write_exr(victim.with_suffix(".exr"), np.zeros((H, W, 3)))
        victim.unlink()
    elif damage == "empty":
        for f in root.rglob("*.png"):
            f.unlink()
    with pytest.raises(FormatError) as ei:
        import_dataset("utia", root, tmp_path / "out.btfd")
    assert str(root) in str(ei.value) or str(tmp_path) in str(ei.value)
    assert "expected" in str(ei.value) and "found" in str(ei.value)
    _nothing_left(tmp_path, "out.btfd")


def test_import_never_damages_existing_dataset(tmp_path, rng):
    _write_utia_png(tmp_path / "u", rng)
    import_dataset("utia", tmp_path / "u", tmp_path / "a.btfd")
    before = (tmp_path / "a.btfd" / "btf.json").read_bytes()
    with pytest.raises(DatasetError):
        import_dataset("utia", tmp_path / "u", tmp_path / "a.btfd")
    sorted((tmp_path / "u" / "tv000_pv000").glob("*.png"))[0].unlink()
    with pytest.raises(FormatError):
        import_dataset("utia", tmp_path / "u", tmp_path / "a.btfd", overwrite=True)
    assert (tmp_path / "a.btfd" / "btf.json").read_bytes() == before
    with open_dataset(tmp_path / "a.btfd") as ds:
        assert ds.complete


# --------------------------------------------------------------------------- UBO2003

def _write_ubo2003(path: Path, *, quality=95, extra=(), skip=None, size_of=None, folder="MAT/"):
    s = _dirs()
    decoded = {}
    with zipfile.ZipFile(path, "w") as zf:
        for v, (tv, pv) in enumerate(s.angles_deg):
            for l, (tl, pl) in enumerate(s.angles_deg):
                if skip == (v, l):
                    continue
                img = _smooth_u8(v, l) if size_of != (v, l) else _smooth_u8(v, l, H, W + 2)
                ok, buf = cv2.imencode(".jpg", cv2.cvtColor(img, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality])
                name = f"{folder}tl{int(tl):03d} pl{int(pl):03d} tv{int(tv):03d} pv{int(pv):03d}.jpg"
                zf.writestr(name, buf.tobytes())
                decoded[(tv, pv, tl, pl)] = cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
        for name, data in extra:
            zf.writestr(name, data)
    return decoded


def test_ubo2003_import_matches_source_and_roundtrip_within_jpeg_tolerance(tmp_path):
    dec = _write_ubo2003(tmp_path / "m.zip", extra=[("MAT/info.txt", b"x")])
    assert detect(tmp_path / "m.zip") == "ubo2003"
    import_dataset("ubo2003", tmp_path / "m.zip", tmp_path / "m.btfd")
    with open_dataset(tmp_path / "m.btfd") as ds:
        assert ds.material == "m"
        for v, (tv, pv) in enumerate(ds.views.angles_deg):
            for l, (tl, pl) in enumerate(ds.lights.angles_deg):
                # the source pixels are the decoded JPEG: matched exactly
                np.testing.assert_array_equal(to_srgb8(ds.read_image(v, l)), dec[(tv, pv, tl, pl)])
    export_dataset(tmp_path / "m.btfd", "ubo2003", tmp_path / "m2.zip", quality=95)
    import_dataset("ubo2003", tmp_path / "m2.zip", tmp_path / "m2.btfd")
    with open_dataset(tmp_path / "m.btfd") as a, open_dataset(tmp_path / "m2.btfd") as b:
        err = [np.abs(to_srgb8(a.read_image(v, l)).astype(int) - to_srgb8(b.read_image(v, l)).astype(int))
               for v in range(5) for l in range(5)]
    assert max(e.max() for e in err) <= 6            # JPEG q95 re-encoding of smooth images, 8-bit units
    assert np.mean([e.mean() for e in err]) <= 1.5
    with zipfile.ZipFile(tmp_path / "m2.zip") as zf:
        assert "tl045 pl090 tv000 pv000.jpg" in zf.namelist()


@pytest.mark.parametrize("damage", ["dotdot", "absolute", "backslash", "size", "missing", "not_zip", "truncated",
                                    "corrupt_jpeg", "bad_name", "duplicate", "corrupt_deflate"])
def test_ubo2003_hostile(tmp_path, damage):
    z = tmp_path / "h.zip"
    if damage == "dotdot":
        _write_ubo2003(z, extra=[("../evil.jpg", b"x")])
    elif damage == "absolute":
        _write_ubo2003(z, extra=[("/etc/evil.jpg", b"x")])
    elif damage == "backslash":
        _write_ubo2003(z, extra=[("..\\evil.jpg", b"x")])
    elif damage == "size":
        _write_ubo2003(z, size_of=(3, 2))
    elif damage == "missing":
        _write_ubo2003(z, skip=(4, 1))
    elif damage == "not_zip":
        z.write_bytes(b"GIF89a not a zip at all" * 10)
    elif damage == "truncated":
        _write_ubo2003(z)
        z.write_bytes(z.read_bytes()[: z.stat().st_size // 2])
    elif damage == "corrupt_jpeg":
        _write_ubo2003(z, folder="", extra=[])
        data = {}
        with zipfile.ZipFile(z) as zf:
            for n in zf.namelist():
                data[n] = zf.read(n)
        first = sorted(data)[7]
        data[first] = b"\xff\xd8garbage"
        with zipfile.ZipFile(z, "w") as zf:
            for n, d in data.items():
                zf.writestr(n, d)
    elif damage == "bad_name":
        _write_ubo2003(z, extra=[("MAT/tl0 pl0.jpg", b"x")])
    elif damage == "duplicate":
        _write_ubo2003(z, extra=[("OTHER/tl000 pl000 tv000 pv000.jpg", b"x")])
    elif damage == "corrupt_deflate":                     # intact directory, damaged compressed data
        _write_ubo2003(z)
        with zipfile.ZipFile(z) as zf:
            data = {n: zf.read(n) for n in zf.namelist()}
        with zipfile.ZipFile(z, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            for n, d in data.items():
                zf.writestr(n, d)
        b = bytearray(z.read_bytes())
        i = b.index(b".jpg") + 4
        for k in range(i + 5, i + 60):
            b[k] ^= 0x5A
        z.write_bytes(bytes(b))
    with pytest.raises(FormatError) as ei:
        import_dataset("ubo2003", z, tmp_path / "out.btfd")
    assert str(z) in str(ei.value)
    _nothing_left(tmp_path, "out.btfd")


# --------------------------------------------------------------------------- UBO2014

def _hand_packed_dfmf(U, SxV, views_rad, lights_rad, h, w, colour_model=0) -> bytes:
    """A DFMF file packed byte by byte from the documented layout (meta block version 1), independent
    of our writer."""
    meta = struct.pack("<II", 8 + 240 + 16, 1) + b"Hand".ljust(80, b"\0") + b"Sensor".ljust(80, b"\0") \
        + b"LED".ljust(80, b"\0") + struct.pack("<ffff", 10.0, 1.0, 1.0, 1.0)
    samp = struct.pack("<I", len(views_rad))
    for tv, pv in views_rad:
        samp += struct.pack("<ffI", tv, pv, len(lights_rad)) + b"".join(struct.pack("<ff", *l) for l in lights_rad)
    b = b"!DFMF08FCR" + meta + samp + struct.pack("<III", w, h, 0)
    k = U[0].shape[1]
    b += struct.pack("<Ii", k, colour_model) + struct.pack("<3f", 0, 0, 0) + struct.pack("<9f", *np.eye(3).ravel())
    for c in range(3):
        b += struct.pack("<BIII", 2, k, U[c].shape[0], SxV[c].shape[0])
        b += np.ones(k, "<f2").tobytes() + U[c].astype("<f2").tobytes() + SxV[c].astype("<f2").tobytes()
    return b


def _factors(rng, nlv, npx, k=3):
    # small multiples of 1/8: exact in half precision, products exact in float32
    U = [rng.integers(0, 9, (nlv, k)) / 8.0 for _ in range(3)]
    S = [rng.integers(0, 9, (npx, k)) / 8.0 for _ in range(3)]
    return U, S


def test_ubo2014_dfmf_hand_packed_file_reconstructs_exactly(tmp_path, rng):
    s = _dirs()
    views = np.radians(s.angles_deg)
    nv = nl = len(s)
    U, S = _factors(rng, nl * nv, H * W)
    p = tmp_path / "hand.btf"
    p.write_bytes(_hand_packed_dfmf(U, S, views, views, H, W))
    assert detect(p) == "ubo2014"
    res = import_dataset("ubo2014", p, tmp_path / "h.btfd")
    assert res["layout"] == "DFMF" and res["components"] == [3, 3, 3]
    with open_dataset(tmp_path / "h.btfd") as ds:
        np.testing.assert_allclose(ds.views.angles_deg, s.angles_deg, atol=1e-9)   # radians → integral degrees
        assert ds.attrs["ppmm"] == 10.0 and ds.attrs["measurement_setup"] == "Hand"
        for v in range(nv):
            for l in range(nl):
                expect = np.stack([(S[c] @ U[c][l + nl * v]).reshape(H, W) for c in range(3)], -1)
                np.testing.assert_array_equal(ds.read_image(v, l), expect.astype(np.float32))


def _dataset(tmp_path, rng, name="src.btfd"):
    s = _dirs()
    ds = create_dataset(tmp_path / name, s, s, H, W, material="m")
    for v in range(len(s)):
        for l in range(len(s)):
            ds.write_image(v, l, srgb8_to_linear(_smooth_u8(v, l)) * (0.5 + rng.random()))
    ds.close()
    return tmp_path / name


@pytest.mark.parametrize("kw,tol", [({"scalar_size": 4}, 2e-5), ({"scalar_size": 4, "colour_model": 1}, 2e-5),
                                    ({"scalar_size": 2}, 4e-3), ({"layout": "bdi"}, 1e-3)])
def test_ubo2014_export_import_roundtrip(tmp_path, rng, kw, tol):
    src = _dataset(tmp_path, rng)
    export_dataset(src, "ubo2014", tmp_path / "x.btf", **kw)
    import_dataset("ubo2014", tmp_path / "x.btf", tmp_path / "x.btfd")
    with open_dataset(src) as a, open_dataset(tmp_path / "x.btfd") as b:
        np.testing.assert_allclose(b.views.angles_deg, a.views.angles_deg, atol=1e-9)
        for v in range(a.n_views):
            np.testing.assert_allclose(b.read_reflectance_field(v), a.read_reflectance_field(v), atol=tol, rtol=0)


def test_ubo2014_fmf_pvf_and_cosine(tmp_path, rng):
    s = _dirs()
    nv = nl = len(s)
    k = 2
    Uf = rng.integers(0, 9, (3 * nl * nv, k)) / 8.0
    Sf = rng.integers(0, 9, (H * W, k)) / 8.0
    u14.write_fmf(tmp_path / "f.btf", s.angles_deg, s.angles_deg, H, W, Uf, Sf, scalar_size=2,
                  meta={"cosine_flag": True})
    slots = [(rng.integers(0, 9, 3 * nl) / 8.0, rng.integers(0, 9, (3 * nl, k)) / 8.0,
              rng.integers(0, 9, (H * W, k)) / 8.0) for _ in range(nv)]
    u14.write_pvf(tmp_path / "p.btf", s.angles_deg, s.angles_deg, H, W, slots)
    import_dataset("ubo2014", tmp_path / "f.btf", tmp_path / "f.btfd")
    import_dataset("ubo2014", tmp_path / "p.btf", tmp_path / "p.btfd")
    cosl = np.maximum(np.cos(np.radians(s.theta_deg)), 1e-3)
    with open_dataset(tmp_path / "f.btfd") as f, open_dataset(tmp_path / "p.btfd") as p:
        for v in range(nv):
            for l in range(nl):
                lv = l + nl * v
                ef = np.stack([(Sf @ Uf[c + 3 * lv]).reshape(H, W) for c in range(3)], -1) / cosl[l]
                np.testing.assert_allclose(f.read_image(v, l), ef, rtol=1e-6, atol=1e-7)
                M, C, Wt = slots[v]
                ep = np.stack([(Wt @ C[c + 3 * l] + M[c + 3 * l]).reshape(H, W) for c in range(3)], -1)
                np.testing.assert_allclose(p.read_image(v, l), ep, rtol=1e-6, atol=1e-7)


def _valid_dfmf(tmp_path, rng) -> bytes:
    s = _dirs()
    U, S = _factors(rng, len(s) ** 2, H * W, 2)
    return _hand_packed_dfmf(U, S, np.radians(s.angles_deg), np.radians(s.angles_deg), H, W)


def _corrupt(data: bytes, damage: str) -> bytes:
    meta_end = 10 + 264
    if damage == "signature":
        return b"!XYZF08FCR" + data[10:]
    if damage == "empty":
        return b""
    if damage.startswith("cut"):
        return data[: int(len(data) * float(damage[3:]))]
    if damage == "meta_size":
        return data[:10] + struct.pack("<I", 999) + data[14:]
    if damage == "huge_views":
        return data[:meta_end] + struct.pack("<I", 0xFFFFFFFF) + data[meta_end + 4:]
    if damage == "trailing":
        return data + b"\0" * 7
    if damage == "colour_model":
        i = data.index(struct.pack("<Ii", 2, 0))
        return data[:i] + struct.pack("<Ii", 2, 2) + data[i + 8:]
    if damage == "scalar":
        i = data.index(struct.pack("<BIII", 2, 2, 25, H * W))
        return data[:i] + bytes([3]) + data[i + 1:]
    if damage == "rows":
        i = data.index(struct.pack("<BIII", 2, 2, 25, H * W))
        return data[:i] + struct.pack("<BIII", 2, 2, 24, H * W) + data[i + 13:]
    if damage == "nan":
        return data[:-2] + np.array([np.nan], "<f2").tobytes()
    if damage == "lights_differ":
        view1_lights = meta_end + 4 + (12 + 5 * 8) + 12        # u32 n_views, view 0 block, view 1 header
        return data[:view1_lights] + struct.pack("<ff", 0.3, 0.1) + data[view1_lights + 8:]
    raise AssertionError(damage)


@pytest.mark.parametrize("damage", ["signature", "empty", "cut0.02", "cut0.3", "cut0.5", "cut0.99", "meta_size",
                                    "huge_views", "trailing", "colour_model", "scalar", "rows", "nan",
                                    "lights_differ"])
def test_ubo2014_hostile(tmp_path, rng, damage):
    p = tmp_path / "bad.btf"
    p.write_bytes(_corrupt(_valid_dfmf(tmp_path, rng), damage))
    with pytest.raises(FormatError) as ei:
        import_dataset("ubo2014", p, tmp_path / "out.btfd")
    assert str(p) in str(ei.value) and "expected" in str(ei.value)
    _nothing_left(tmp_path, "out.btfd")


def test_ubo2014_hostile_bdi_and_pvf(tmp_path, rng):
    src = _dataset(tmp_path, rng)
    export_dataset(src, "ubo2014", tmp_path / "b.btf", layout="bdi")
    data = (tmp_path / "b.btf").read_bytes()
    for bad in (data[:-10], data[:-10] + b"\0" * 4, data.replace(b"!BDIF06R2!", b"!BDIF06R2?", 1)):
        (tmp_path / "bb.btf").write_bytes(bad)
        with pytest.raises(FormatError):
            import_dataset("ubo2014", tmp_path / "bb.btf", tmp_path / "out.btfd")
        _nothing_left(tmp_path, "out.btfd")
    s = _dirs()
    slots = [(np.zeros(15), np.zeros((15, 1)), np.zeros((H * W, 1)))] * 4        # one view slot short
    u14.write_pvf(tmp_path / "p.btf", s.angles_deg, s.angles_deg, H, W, slots)
    with pytest.raises(FormatError, match="view slots"):
        import_dataset("ubo2014", tmp_path / "p.btf", tmp_path / "out.btfd")


# --------------------------------------------------------------------------- CLI

def test_cli_import_export_info(tmp_path, rng, capsys):
    from btfstudio.cli import main
    src = _dataset(tmp_path, rng)
    assert main(["export", str(src), "--format", "utia", "--out", str(tmp_path / "u"), "--views", "0-2",
                 "--json", "--quiet"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["images"] == 15
    assert main(["import", "utia", str(tmp_path / "u"), "--out", str(tmp_path / "u.btfd"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert (out["views"], out["lights"]) == (3, 5)
    assert main(["info", str(tmp_path / "u.btfd"), "--json"]) == 0
    info = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    for key in ("views", "lights", "height", "width", "dtype", "colour_space", "bytes", "derived"):
        assert key in info
    (tmp_path / "junk.btf").write_bytes(b"!nope")
    assert main(["import", "ubo2014", str(tmp_path / "junk.btf"), "--out", str(tmp_path / "j.btfd"), "--json"]) == 2
    err = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert err["type"] == "FormatError"
    _nothing_left(tmp_path, "j.btfd")


@pytest.mark.parametrize("kind,dst", [("utia", "u"), ("ubo2003", "z.zip"), ("ubo2014", "b.btf")])
def test_info_describes_a_source_before_import(tmp_path, rng, capsys, kind, dst):
    from btfstudio.cli import main
    src = _dataset(tmp_path, rng)
    export_dataset(src, kind, tmp_path / dst)
    assert main(["info", str(tmp_path / dst), "--json"]) == 0
    info = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    n = len(_dirs())
    assert info["format"] == kind and (info["views"], info["lights"], info["height"], info["width"]) == (n, n, H, W)
    assert info["images"] == n * n and info["raw_bytes"] == n * n * H * W * 3
    assert info["theta_v_deg"] == [0.0, 45.0] and info["theta_l_deg"] == [0.0, 45.0]
    assert not (tmp_path / (Path(dst).stem + ".btfd")).exists()       # nothing was imported


def test_info_on_a_damaged_source_names_the_problem(tmp_path, rng, capsys):
    from btfstudio.cli import main
    src = _dataset(tmp_path, rng)
    export_dataset(src, "utia", tmp_path / "u")
    next((tmp_path / "u" / "tv045_pv090").iterdir()).unlink()
    assert main(["info", str(tmp_path / "u"), "--json"]) == 2
    err = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert err["type"] == "FormatError" and "missing" in err["error"] and "tv045_pv090" in err["error"]
    (tmp_path / "plain.txt").write_text("hello")
    assert main(["info", str(tmp_path / "plain.txt"), "--json"]) == 2
    err = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert "UBO2003" in err["error"] and "none of these" in err["error"]


def test_export_refuses_non_integral_angles(tmp_path):
    s = Sampling.from_angles("odd", [[0, 0], [33.3, 10]])
    ds = create_dataset(tmp_path / "o.btfd", s, s, 2, 2)
    for v in range(2):
        for l in range(2):
            ds.write_image(v, l, np.zeros((2, 2, 3)))
    ds.close()
    with pytest.raises(InputError):
        export_dataset(tmp_path / "o.btfd", "utia", tmp_path / "o")
    assert not (tmp_path / "o").exists()


def test_demo_stage_formats(tmp_path):
    from btfstudio.demo import run_demo
    res = run_demo(tmp_path / "demo", quick=True, only=["formats"])
    assert res["failed"] == []
    fig = res["summary"]["sections"][0]["figures"]
    assert fig["utia_png_max_err_8bit"] == 0 and fig["utia_reexport_byte_identical"] is True
    assert all(v for k, v in fig.items() if k.endswith("_directions_match"))
    assert all(v for k, v in fig.items() if k.endswith("_described_before_import"))
    assert sum(k.endswith("_described_before_import") for k in fig) == 5
    assert fig["ubo2014_bdi_max_abs_err"] < 2e-3 and fig["ubo2014_dfmf_max_abs_err"] < 5e-3
    assert fig["abrdf_shape"][0] > 0


@pytest.mark.parametrize("kind", ["utia", "ubo2014"])
def test_cancelled_import_resumes(tmp_path, rng, kind):
    from btfstudio.core.errors import Cancelled
    from btfstudio.core.progress import Progress
    if kind == "utia":
        _write_utia_png(tmp_path / "src", rng)
        src = tmp_path / "src"
    else:
        export_dataset(_dataset(tmp_path, rng), "ubo2014", tmp_path / "s.btf", scalar_size=4)
        src = tmp_path / "s.btf"
    calls = []

    def stop_after_some(frac, msg, eta):
        calls.append(frac)
        if len(calls) == 3:
            prog.cancel.cancel()

    prog = Progress(stop_after_some)
    kw = {"light_batch": 2} if kind == "ubo2014" else {}
    with pytest.raises(Cancelled):
        import_dataset(kind, src, tmp_path / "r.btfd", progress=prog, **kw)
    assert not (tmp_path / "r.btfd").exists()
    stage = tmp_path / ".r.btfd.importing"
    with open_dataset(stage / "dataset") as part:
        n_done = int(part.written.sum())
    assert 0 < n_done < 25
    seen = []
    import_dataset(kind, src, tmp_path / "r.btfd", progress=Progress(lambda f, m, e: seen.append(m)), **kw)
    assert not stage.exists()
    import_dataset(kind, src, tmp_path / "fresh.btfd", **kw)
    with open_dataset(tmp_path / "r.btfd") as a, open_dataset(tmp_path / "fresh.btfd") as b:
        assert a.complete
        for v in range(5):
            np.testing.assert_array_equal(a.read_reflectance_field(v), b.read_reflectance_field(v))
    # the images already written were skipped, not redone
    assert len(seen) == 25 - n_done if kind == "utia" else len(seen) < 15


@pytest.mark.parametrize("direct_bytes", [0, 1 << 30])
def test_dfmf_svd_streamed_and_direct_are_exact_at_full_rank(tmp_path, rng, direct_bytes):
    src = _dataset(tmp_path, rng)
    with open_dataset(src) as ds:
        A = np.vstack([ds.read_reflectance_field(v)[..., 1].reshape(5, H * W) for v in range(5)])
        U, S, SV = u14._streamed_svd(ds, list(range(5)), list(range(5)), lambda rf: rf[..., 1], 25, 2, 0,
                                     direct_bytes=direct_bytes)
    np.testing.assert_allclose(U @ SV.T, A, atol=1e-10)
    assert np.all(np.diff(S) <= 1e-12)                     # singular values in decreasing order
