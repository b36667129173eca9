"""Raw decoding: DNGs (written here with tifffile, and by the hardware simulator's writer) decode to the
expected linear values; bad input raises InputError naming the file."""
from __future__ import annotations

import numpy as np
import pytest
import tifffile

from btfstudio.core.errors import InputError
from btfstudio.core.rectify.raw import decode_frame, demosaic_bilinear, load_flat_field, normalise


def write_test_dng(path, mosaic, black=512, white=16383, exposure=(1, 50), iso=200, wb=(0.5, 1.0, 0.8)):
    """A minimal DNG (RGGB) with tifffile: the tags LibRaw needs, no compression."""
    tags = [
        (254, 4, 1, 0, True),
        (33421, 3, 2, (2, 2), True), (33422, 1, 4, (0, 1, 1, 2), True),
        (33434, 5, 1, exposure, True), (34855, 3, 1, iso, True),
        (50706, 1, 4, (1, 4, 0, 0), True), (50707, 1, 4, (1, 1, 0, 0), True),
        (50708, 2, 0, "BTFStudio test camera", True),
        (50710, 1, 3, (0, 1, 2), True), (50711, 3, 1, 1, True),
        (50714, 4, 1, black, True), (50717, 4, 1, white, True),
        (50721, 10, 9, (1, 1, 0, 1, 0, 1, 0, 1, 1, 1, 0, 1, 0, 1, 0, 1, 1, 1), True),
        (50728, 5, 3, tuple(v for x in wb for v in (int(x * 1000), 1000)), True),
        (50778, 3, 1, 21, True),
    ]
    tifffile.imwrite(str(path), np.asarray(mosaic, np.uint16), photometric=32803, compression=None,
                     extratags=tags, metadata=None)


def _mosaic_from_linear(lin, black, white):
    """RGGB mosaic of a linear (H, W, 3) image in [0, 1]."""
    h, w = lin.shape[:2]
    m = np.empty((h, w))
    m[0::2, 0::2] = lin[0::2, 0::2, 0]
    m[0::2, 1::2] = lin[0::2, 1::2, 1]
    m[1::2, 0::2] = lin[1::2, 0::2, 1]
    m[1::2, 1::2] = lin[1::2, 1::2, 2]
    return np.round(black + m * (white - black)).astype(np.uint16)


def test_test_written_dng_decodes_to_linear_values(tmp_path):
    # uniform patches (exact for any demosaic) and a horizontal linear ramp (exact for bilinear)
    h, w = 48, 64
    lin = np.zeros((h, w, 3))
    lin[:24, :32] = (0.2, 0.5, 0.8)
    lin[:24, 32:] = (0.05, 0.1, 0.02)
    ramp = np.linspace(0.1, 0.9, w)
    lin[24:] = ramp[None, :, None] * np.array([1.0, 0.7, 0.4])
    black, white = 512, 16383
    f = tmp_path / "t.dng"
    write_test_dng(f, _mosaic_from_linear(lin, black, white), black=black, white=white)
    fr = decode_frame(f)
    assert fr.image.shape == (h, w, 3) and fr.image.dtype == np.float32
    q = 1.0 / (white - black)          # one DN
    # patch interiors (away from the patch borders, where bilinear mixes neighbours)
    np.testing.assert_allclose(fr.image[4:20, 4:28], np.broadcast_to([0.2, 0.5, 0.8], (16, 24, 3)), atol=q)
    np.testing.assert_allclose(fr.image[4:20, 36:60], np.broadcast_to([0.05, 0.1, 0.02], (16, 24, 3)), atol=q)
    np.testing.assert_allclose(fr.image[28:44, 2:-2], lin[28:44, 2:-2], atol=2 * q)
    assert fr.cfa == "RGGB" and fr.black_level == black and fr.white_level == white
    assert fr.exposure_s == pytest.approx(0.02) and fr.gain == pytest.approx(2.0)
    assert not fr.saturated.any()
    # linearity: doubling the signal doubles the decoded value (no gamma, no auto-brightness)
    f2 = tmp_path / "t2.dng"
    write_test_dng(f2, _mosaic_from_linear(lin * 0.5, black, white), black=black, white=white)
    fr2 = decode_frame(f2)
    np.testing.assert_allclose(fr2.image[4:20, 4:28] * 2, fr.image[4:20, 4:28], atol=3 * q)
    # half-resolution superpixel decode, white balance, exposure normalisation
    half = decode_frame(f, demosaic="half")
    assert half.image.shape == (h // 2, w // 2, 3)
    np.testing.assert_allclose(half.image[2:10, 2:14], np.broadcast_to([0.2, 0.5, 0.8], (8, 12, 3)), atol=q)
    wbf = decode_frame(f, colour="wb")
    np.testing.assert_allclose(wbf.image[10, 10] / fr.image[10, 10], [2.0, 1.0, 1.25], rtol=1e-3)
    nf = decode_frame(f, normalise_exposure=True)
    np.testing.assert_allclose(nf.image[10, 10], fr.image[10, 10] / (0.02 * 2.0), rtol=1e-5)


def test_saturation_is_reported(tmp_path):
    lin = np.full((32, 32, 3), 0.5)   # LibRaw refuses very small frames
    lin[4:8, 4:8] = 1.0
    f = tmp_path / "s.dng"
    write_test_dng(f, _mosaic_from_linear(lin, 512, 16383))
    fr = decode_frame(f)
    assert fr.saturated[5, 5] and not fr.saturated[12, 12]


def test_simulator_dng_decodes_to_expected_linear_values(tmp_path):
    dng = pytest.importorskip("btfstudio.hardware.sim.dng")
    rng = np.random.default_rng(3)
    black, white = 256, 4095
    mosaic = rng.integers(black, white + 1, size=(24, 32)).astype(np.uint16)
    mosaic[:8, :8] = black + 1000
    f = tmp_path / "sim.dng"
    dng.write_dng(f, mosaic, black_level=black, white_level=white, exposure_s=0.25, iso=100)
    fr = decode_frame(f, demosaic="half")
    # each 2x2 cell: R, mean of the greens, B, as (raw - black) / (white - black)
    m = (mosaic.astype(np.float64) - black) / (white - black)
    exp = np.stack([m[0::2, 0::2], 0.5 * (m[0::2, 1::2] + m[1::2, 0::2]), m[1::2, 1::2]], axis=2)
    np.testing.assert_allclose(fr.image, exp, atol=1e-6)
    full = decode_frame(f)
    # measured photosites keep their values in the bilinear demosaic
    np.testing.assert_allclose(full.image[0::2, 0::2, 0], m[0::2, 0::2], atol=1e-6)
    np.testing.assert_allclose(full.image[1::2, 1::2, 2], m[1::2, 1::2], atol=1e-6)
    np.testing.assert_allclose(full.image[2:6, 2:6], 1000 / (white - black), atol=1e-6)
    assert fr.exposure_s == pytest.approx(0.25)


def test_demosaic_exact_on_linear_ramp():
    h, w = 20, 30
    yy, xx = np.mgrid[0:h, 0:w]
    lin = np.stack([0.01 * xx + 0.02 * yy, 0.3 + 0.005 * xx, 0.6 - 0.01 * yy], axis=2)
    m = np.empty((h, w))
    colors = np.tile(np.array([[0, 1], [3, 2]]), (h // 2, w // 2))
    ch = np.where(colors == 3, 1, colors)
    m = np.take_along_axis(lin, ch[..., None], axis=2)[..., 0]
    out = demosaic_bilinear(m.astype(np.float32), colors)
    np.testing.assert_allclose(out[1:-1, 1:-1], lin[1:-1, 1:-1], atol=1e-5)


def test_sixteen_bit_tiff_and_png(tmp_path):
    import cv2
    a = (np.arange(12 * 16 * 3).reshape(12, 16, 3) * 97 % 65535).astype(np.uint16)
    tifffile.imwrite(str(tmp_path / "a.tiff"), a, photometric="rgb")
    fr = decode_frame(tmp_path / "a.tiff")
    np.testing.assert_allclose(fr.image, a / 65535.0, atol=1e-7)
    cv2.imwrite(str(tmp_path / "a.png"), cv2.cvtColor(a, cv2.COLOR_RGB2BGR))
    np.testing.assert_allclose(decode_frame(tmp_path / "a.png").image, a / 65535.0, atol=1e-7)


def test_flat_field_and_exposure_normalisation():
    rng = np.random.default_rng(0)
    radiance = rng.uniform(0.1, 1.0, (10, 12, 3)).astype(np.float32)
    response = np.linspace(0.6, 1.2, 12)[None, :].repeat(10, 0).astype(np.float32)
    flat = load_flat_field(response * 0.37)         # any uniform target level
    measured = radiance * response[..., None] * 0.04 * 2.0  # exposure 0.04 s, gain 2
    np.testing.assert_allclose(normalise(measured, flat=flat, exposure_s=0.04, gain=2.0) / response.mean(),
                               radiance, rtol=1e-5)


def test_bad_inputs_raise_input_error_naming_the_file(tmp_path):
    lin = np.full((32, 32, 3), 0.4)
    good = tmp_path / "good.dng"
    write_test_dng(good, _mosaic_from_linear(lin, 512, 16383))
    data = good.read_bytes()
    cases = {
        "truncated.dng": data[: len(data) // 2],
        "notraw.dng": b"this is not a raw file at all" * 20,
        "empty.dng": b"",
        "jpeg.png": b"\xff\xd8\xff\xe0" + b"\0" * 100,
    }
    for name, content in cases.items():
        (tmp_path / name).write_bytes(content)
        with pytest.raises(InputError) as ei:
            decode_frame(tmp_path / name)
        assert name in str(ei.value)
    # truncated PNG
    import cv2
    ok, buf = cv2.imencode(".png", np.zeros((8, 8), np.uint16))
    (tmp_path / "cut.png").write_bytes(buf.tobytes()[:-20])
    with pytest.raises(InputError, match="cut.png"):
        decode_frame(tmp_path / "cut.png")
    # 8-bit images are not raw
    cv2.imwrite(str(tmp_path / "eight.png"), np.zeros((8, 8, 3), np.uint8))
    with pytest.raises(InputError, match="8-bit"):
        decode_frame(tmp_path / "eight.png")
    with pytest.raises(InputError, match="no such file"):
        decode_frame(tmp_path / "missing.dng")
    with pytest.raises(InputError, match="extension"):
        decode_frame(good.with_suffix(".txt")) if good.with_suffix(".txt").write_bytes(b"x") else None
