"""Photometric-stereo sets: the DiLiGenT, Seitz and CSV importers, masks, ground truth from files, encodings."""
import json
import warnings

import cv2
import numpy as np
import pytest

from _psfixtures import observed, scene, write_csv, write_diligent, write_seitz
from btfstudio.cli import main
from btfstudio.core import formats
from btfstudio.core.errors import ColourEncodingWarning, FormatError
from btfstudio.core.formats.photometric import read_normals, vectors_to_angles
from btfstudio.core.rangemap import range_map_from_dataset
from btfstudio.core.rangemap.photometric import angular_error_deg
from btfstudio.core.store import open_dataset


@pytest.fixture(scope="module")
def sc():
    return scene()


def _json(capsys):
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


def _check_common(ds, sc, file_vectors, tol):
    U = file_vectors / np.linalg.norm(file_vectors, axis=1, keepdims=True)
    assert ds.n_views == 1 and ds.n_lights == len(U)
    # the exact vectors of the file: not rounded to any grid
    assert np.allclose(ds.lights.vectors, U, atol=1e-12, rtol=0)
    assert np.allclose(ds.attrs["light_vectors"], U, atol=1e-15, rtol=0)
    assert np.allclose(ds.lights.angles_deg, vectors_to_angles(U), atol=1e-9)
    # intensities divided out: the stored images are the radiance per unit light
    rf = ds.read_reflectance_field(0)
    assert np.max(np.abs(rf - sc["radiance"])) < tol
    m = ds.load_derived("mask").array("mask")
    assert m.dtype == bool and np.array_equal(m, sc["mask"])


@pytest.mark.parametrize("normals_as", ["mat", "txt"])
def test_diligent_roundtrip(tmp_path, sc, normals_as, capsys):
    src = write_diligent(tmp_path / "capPNG", sc, normals_as=normals_as)
    assert main(["info", str(src), "--json"]) == 0
    info = _json(capsys)
    assert info["format"] == "photometric" and info["layout"] == "diligent" and info["lights"] == 12
    assert info["source_encoding"] == "png-linear16" and info["intensities"] and info["mask"] == "mask.png"
    assert main(["import", "photometric", str(src), "--out", str(tmp_path / "ds.btfd"), "--json"]) == 0
    res = _json(capsys)
    assert res["layout"] == "diligent" and res["intensities_divided"] and res["ground_truth"]
    assert res["source_encodings"] == {"png-linear16": 12} and res["mask_pixels"] == int(sc["mask"].sum())
    assert set(res["saved_paths"]) == {"mask", "ground_truth"}
    file_L = np.loadtxt(src / "light_directions.txt")
    with open_dataset(tmp_path / "ds.btfd") as ds:
        _check_common(ds, sc, file_L, tol=2e-4)
        _, inten = observed(sc)
        assert np.allclose(ds.attrs["light_intensities"], inten, rtol=1e-15)
        gt = ds.load_derived("ground_truth")
        assert gt.ground_truth
        e = angular_error_deg(gt.array("normals"), sc["normals"])[sc["mask"]]
        assert e.max() < 1e-3
        assert np.all(gt.array("normals")[~sc["mask"]] == 0)


def test_seitz_roundtrip_tga_and_vector_lengths(tmp_path, sc):
    folder = write_seitz(tmp_path / "psmImages", sc)
    assert formats.detect(folder) == "photometric"
    res = formats.import_dataset("photometric", folder, tmp_path / "s.btfd")
    assert res["layout"] == "seitz" and res["source_encoding"] == "tga-srgb8"
    raw = np.loadtxt(tmp_path / "psmImages" / "lights.txt", skiprows=1)
    with open_dataset(tmp_path / "s.btfd") as ds:
        # 8-bit sRGB: a quantisation step is at most 1/255 of the encoded value, about 1e-2 of the radiance
        _check_common(ds, sc, raw, tol=2e-2 / 0.6)
        # the vectors' lengths were the intensities: recorded and divided out
        assert np.allclose(np.asarray(ds.attrs["light_intensities"])[:, 0], np.linalg.norm(raw, axis=1))
        assert ds.material == "cap"


def test_csv_roundtrip(tmp_path, sc):
    src = write_csv(tmp_path / "generic", sc)
    d = formats.describe(src)
    assert d["layout"] == "csv" and d["ground_truth"] == "normals.npy" and d["ignored"] == 0
    formats.import_dataset("photometric", src, tmp_path / "c.btfd")
    with open_dataset(tmp_path / "c.btfd") as ds:
        _check_common(ds, sc, sc["lights"], tol=2e-4)
        assert ds.has_derived("ground_truth")


def test_csv_theta_phi_columns_and_errors(tmp_path, sc):
    src = write_csv(tmp_path / "g", sc)
    ang = vectors_to_angles(sc["lights"])
    rows = ["image,theta,phi,intensity"] + [f"img_{k:02d}.png,{t!r},{p!r},2.0" for k, (t, p) in enumerate(ang.tolist())]
    (src / "lights.csv").write_text("\n".join(rows) + "\n")
    formats.import_dataset("photometric", src, tmp_path / "a.btfd", divide_intensities=False)
    with open_dataset(tmp_path / "a.btfd") as ds:
        assert np.allclose(ds.lights.vectors, sc["lights"], atol=1e-12)
        assert ds.attrs["intensities_divided"] is False and ds.attrs["light_intensities"][0] == [2.0, 2.0, 2.0]
    (src / "lights.csv").write_text("file,x,y,z\nimg_00.png,0,0,-1\n")
    with pytest.raises(FormatError, match="lights.csv.*z < 0"):
        formats.import_dataset("photometric", src, tmp_path / "b.btfd")
    (src / "lights.csv").write_text("file,x,y,z\n../escape.png,0,0,1\n")
    with pytest.raises(FormatError, match="relative"):
        formats.import_dataset("photometric", src, tmp_path / "b.btfd")
    assert not (tmp_path / "b.btfd").exists() and not list(tmp_path.glob(".b.btfd*"))


def test_16bit_linear_and_8bit_srgb_sets_give_the_same_normals(tmp_path, sc, capsys):
    a = write_diligent(tmp_path / "lin16", sc, bits=16)
    b = write_diligent(tmp_path / "srgb8", sc, bits=8)
    assert main(["import", "photometric", str(a), "--out", str(tmp_path / "a.btfd"), "--json"]) == 0
    assert _json(capsys)["source_encoding"] == "png-linear16"
    assert main(["import", "photometric", str(b), "--out", str(tmp_path / "b.btfd"), "--json"]) == 0
    assert _json(capsys)["source_encoding"] == "png-srgb8"
    ra = range_map_from_dataset(tmp_path / "a.btfd", save=False)
    rb = range_map_from_dataset(tmp_path / "b.btfd", save=False)
    e = angular_error_deg(ra.normals, rb.normals)[sc["mask"]]
    assert np.mean(e) < 0.5 and np.percentile(e, 95) < 0.5
    # declaring the 8-bit set linear is wrong and warns; its normals are then visibly off
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        res = formats.import_dataset("photometric", b, tmp_path / "c.btfd", encoding="linear")
    assert any(issubclass(w.category, ColourEncodingWarning) for w in rec)
    assert res["source_encoding"] == "png-linear8" and "declared linear" in res["warnings"][0]
    rc = range_map_from_dataset(tmp_path / "c.btfd", save=False)
    assert np.mean(angular_error_deg(ra.normals, rc.normals)[sc["mask"]]) > 2.0


def test_encoding_reported_per_file_for_utia(tmp_path, rng):
    from btfstudio.core.formats.utia import image_file_name, view_folder_name
    src = tmp_path / "u"
    (src / view_folder_name(0, 0)).mkdir(parents=True)
    img16 = rng.integers(0, 65535, (8, 8, 3)).astype(np.uint16)
    cv2.imwrite(str(src / view_folder_name(0, 0) / image_file_name(0, 0, 0, 0)), img16)
    cv2.imwrite(str(src / view_folder_name(0, 0) / image_file_name(30, 0, 0, 0)), (img16 >> 8).astype(np.uint8))
    res = formats.import_dataset("utia", src, tmp_path / "u.btfd")
    assert res["source_encoding"] == "mixed"
    assert res["source_encodings"] == {"png-linear16": 1, "png-srgb8": 1}
    with open_dataset(tmp_path / "u.btfd") as ds:
        im = ds.read_image(0, 0)
        assert np.allclose(im, img16[..., ::-1] / 65535.0, atol=1e-6)      # 16-bit: linear, not sRGB-decoded
    res = formats.import_dataset("utia", src, tmp_path / "v.btfd", encoding="srgb")
    assert res["source_encodings"] == {"png-srgb16": 1, "png-srgb8": 1}


def test_bomb_png_refused_naming_the_file(tmp_path, sc):
    import struct
    import zlib
    src = write_diligent(tmp_path / "bomb", sc)
    f = src / "003.png"
    b = bytearray(f.read_bytes())
    b[16:24] = struct.pack(">II", 60000, 60000)
    b[29:33] = struct.pack(">I", zlib.crc32(bytes(b[12:29])) & 0xFFFFFFFF)
    f.write_bytes(bytes(b))
    with pytest.raises(FormatError) as ei:
        formats.import_dataset("photometric", src, tmp_path / "x.btfd")
    assert "003.png" in str(ei.value) and "60000 x 60000" in str(ei.value)
    assert not (tmp_path / "x.btfd").exists() and not list(tmp_path.glob(".x.btfd*"))


def test_virtual_material_exported_to_diligent_gives_the_same_error(tmp_path, capsys):
    """A virtual material with a mask and known normals, exported to the DiLiGenT layout (with random
    light intensities multiplied in) and imported back: rangemap --json reports the same error inside
    the mask as on the original dataset."""
    from btfstudio.core.materials import simulate_dataset
    orig = tmp_path / "orig.btfd"
    simulate_dataset("leather", 32, "sparse", "sparse", orig, seed=3)   # glossy: a real error
    yy, xx = np.mgrid[0:32, 0:32]
    mask = (xx - 15.5) ** 2 + (yy - 15.5) ** 2 < 13 ** 2
    cv2.imwrite(str(tmp_path / "mask.png"), mask.astype(np.uint8) * 255)
    assert main(["truth", "attach", str(orig), "--mask", str(tmp_path / "mask.png"), "--json"]) == 0
    assert _json(capsys)["mask"]["pixels"] == int(mask.sum())
    assert main(["rangemap", str(orig), "--json", "--quiet"]) == 0
    a = _json(capsys)
    assert main(["export", str(orig), "--format", "diligent", "--intensities", "random", "--seed", "1",
                 "--out", str(tmp_path / "dil"), "--json"]) == 0
    _json(capsys)
    assert main(["import", "photometric", str(tmp_path / "dil"), "--out", str(tmp_path / "back.btfd"), "--json"]) == 0
    imp = _json(capsys)
    assert imp["intensities_divided"] and imp["mask_pixels"] == int(mask.sum()) and imp["ground_truth"]
    # DiLiGenT has no depth file: the original's true heights (sample widths) are attached in pixels
    with open_dataset(orig) as ds:
        np.save(tmp_path / "h.npy", ds.load_derived("ground_truth").array("height"))
    assert main(["truth", "attach", str(tmp_path / "back.btfd"), "--depth", str(tmp_path / "h.npy"),
                 "--depth-scale", "32", "--json"]) == 0
    assert _json(capsys)["ground_truth"]["arrays"] == ["height", "normals"]
    assert main(["rangemap", str(tmp_path / "back.btfd"), "--json", "--quiet"]) == 0
    b = _json(capsys)
    print("original", a["normal_error_deg"], a["errors"]["height_rmse_relative"])
    print("via DiLiGenT", b["normal_error_deg"], b["errors"]["height_rmse_relative"])
    for r in (a, b):
        assert r["normal_error_deg"]["pixels"] == int(mask.sum()) and r["mask_pixels"] == int(mask.sum())
        assert set(r["paths"]) == {"normal_map", "albedo", "range_map"}
    assert abs(a["normal_error_deg"]["mean"] - b["normal_error_deg"]["mean"]) < 0.02
    assert abs(a["normal_error_deg"]["median"] - b["normal_error_deg"]["median"]) < 0.02
    assert abs(a["errors"]["height_rmse_relative"] - b["errors"]["height_rmse_relative"]) < 0.01
    assert abs(b["height_rmse"] - 32 * a["height_rmse"]) < 0.01 * 32 * a["height_rmse"] + 1e-3


def test_mask_changes_what_is_solved_and_compared(tmp_path, sc, capsys):
    src = write_diligent(tmp_path / "m", sc)
    formats.import_dataset("photometric", src, tmp_path / "m.btfd")
    masked = range_map_from_dataset(tmp_path / "m.btfd", save=False)
    assert np.all(np.isnan(masked.height[~sc["mask"]])) and np.all(np.isfinite(masked.height[sc["mask"]]))
    whole = range_map_from_dataset(tmp_path / "m.btfd", mask="none", save=False)
    assert np.all(np.isfinite(whole.height))
    # the true normals are unknown outside the object: both compare the same pixels, but the heights
    # integrated across the background are a different surface inside the object
    assert masked.errors["normal_error_deg"]["pixels"] == whole.errors["normal_error_deg"]["pixels"]
    sub = sc["mask"].copy()
    sub[:, : sub.shape[1] // 2] = False
    np.save(tmp_path / "half.npy", sub)
    assert main(["rangemap", str(tmp_path / "m.btfd"), "--mask", str(tmp_path / "half.npy"), "--json",
                 "--quiet", "--no-save"]) == 0
    out = _json(capsys)
    assert out["normal_error_deg"]["pixels"] == int(sub.sum()) and out["mask"].endswith("half.npy")


@pytest.mark.parametrize("kind", ["npy", "png16", "mat", "txt", "png8"])
def test_truth_attach_formats(tmp_path, sc, capsys, kind):
    import scipy.io as sio
    src = write_csv(tmp_path / "t", sc)
    (src / "normals.npy").unlink()
    formats.import_dataset("photometric", src, tmp_path / "t.btfd")
    gt = np.where(sc["mask"][..., None], sc["normals"], 0.0)
    f = tmp_path / f"n.{ 'png' if kind.startswith('png') else kind}"
    if kind == "npy":
        np.save(f, gt)
    elif kind == "mat":
        sio.savemat(str(f), {"Normal_gt": gt})
    elif kind == "txt":
        np.savetxt(f, gt.reshape(-1, 3))
    else:
        scale = 65535 if kind == "png16" else 255
        code = np.where(sc["mask"][..., None], np.round((gt + 1) / 2 * scale), 0)
        cv2.imwrite(str(f), cv2.cvtColor(code.astype(np.uint16 if scale > 255 else np.uint8), cv2.COLOR_RGB2BGR))
    np.save(tmp_path / "z.npy", sc["height"])
    assert main(["truth", "attach", str(tmp_path / "t.btfd"), "--normals", str(f), "--depth", str(tmp_path / "z.npy"),
                 "--json"]) == 0
    res = _json(capsys)
    assert res["ground_truth"]["arrays"] == ["height", "normals"]
    n = read_normals(f, sc["mask"].shape)
    tol = {"png8": 0.5, "png16": 0.01}.get(kind, 1e-4)
    assert angular_error_deg(n, sc["normals"])[sc["mask"]].max() < tol
    assert main(["rangemap", str(tmp_path / "t.btfd"), "--json", "--quiet"]) == 0
    out = _json(capsys)
    assert out["normal_error_deg"]["mean"] < 0.05 + (0.3 if kind == "png8" else 0)
    assert out["height_rmse"] < 0.05


def test_truth_attach_refuses_wrong_shapes(tmp_path, sc):
    from btfstudio.core.truth import attach_truth
    src = write_csv(tmp_path / "w", sc)
    formats.import_dataset("photometric", src, tmp_path / "w.btfd")
    np.save(tmp_path / "bad.npy", np.zeros((5, 5, 3)))
    with pytest.raises(FormatError, match="bad.npy.*40x44"):
        attach_truth(tmp_path / "w.btfd", normals=tmp_path / "bad.npy")
