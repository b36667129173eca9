"""Tests of the texture similarity's higher-order statistics (issue 19, item 4).

The validation triplets are built from the presets and scikit-image's brick, grass and gravel (128², crops
of 64²; ``btfstudio bench mrf`` runs the same at 256² with 128² crops): (a) two disjoint crops of a texture
against a crop of another, (b) a phase-scrambled copy (textures with visible structure), (c) spectrally
shaped noise. The measure must pass ≥ 95 % of them, and the second-order measure it extends must not (so the
test can fail).
"""
from __future__ import annotations

import numpy as np
import pytest

from btfstudio.core.models.steerable import steerable_pyramid, upsample_complex
from btfstudio.core.models.texsim import (HIGHER_ORDER_GROUPS, SECOND_ORDER_GROUPS, phase_scramble, spectral_noise,
                                          texture_distance, texture_scores, texture_statistics, validation_triplets,
                                          visible_structure)


@pytest.fixture(scope="module")
def textures128():
    import skimage.data as data
    from btfstudio.core import materials
    out = {p: materials.render_image(materials.make_material(p, 128, 0), 45.0, 0.0, 0.0, 0.0).astype(np.float64)
           for p in materials.PRESETS}
    for n in ("brick", "grass", "gravel"):
        a = getattr(data, n)().astype(np.float64) / 255.0
        a = a.reshape(128, 4, 128, 4).mean(axis=(1, 3)) ** 2.2
        out[n] = np.repeat(a[..., None], 3, axis=2)
    return out


def test_validation_triplets_pass(textures128):
    trips = validation_triplets(textures128, crop=64, seed=0)
    stats = {}

    def st(x):
        if id(x) not in stats:
            stats[id(x)] = (x, texture_statistics(x))
        return stats[id(x)][1]
    counts = {"a": [0, 0], "b": [0, 0], "c": [0, 0]}
    second = 0
    for ref, better, worse, kind, name in trips:
        ok = texture_distance(st(ref), st(better)) < texture_distance(st(ref), st(worse))
        counts[kind][0] += ok
        counts[kind][1] += 1
        second += (texture_distance(st(ref), st(better), groups=SECOND_ORDER_GROUPS)
                   < texture_distance(st(ref), st(worse), groups=SECOND_ORDER_GROUPS))
    passed = sum(v[0] for v in counts.values())
    total = len(trips)
    print("triplets passed:", passed, "/", total, counts, "second-order measure alone:", second)
    assert total >= 400 and counts["b"][1] >= 16
    assert passed >= 0.95 * total, counts
    for kind in "abc":
        assert counts[kind][0] >= 0.9 * counts[kind][1], counts
    assert second < passed - 10          # the higher-order terms are what passes (b) and (c)


def test_phase_scramble_keeps_the_power_spectrum_and_noise_is_shaped(textures128):
    x = textures128["fabric"][:64, :64]
    s = phase_scramble(x, 3)
    for c in range(3):
        np.testing.assert_allclose(np.abs(np.fft.fft2(s[..., c] - s[..., c].mean())),
                                   np.abs(np.fft.fft2(x[..., c] - x[..., c].mean())), rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(s.mean(axis=(0, 1)), x.mean(axis=(0, 1)), rtol=1e-9)
    n = spectral_noise(x, 3)
    assert n.shape == x.shape and not np.allclose(n, s)
    # the finest band of the luminance keeps its autocorrelation (the coarser, decimated bands alias, and
    # so depend on phases too); what the scramble loses are the weave's higher-order statistics
    ax = texture_statistics(x).groups["autocorr"][0]
    as_ = texture_statistics(s).groups["autocorr"][0]
    assert np.abs(ax - as_).max() < 0.01
    sc = texture_scores(x, s)
    assert min(sc[g] for g in HIGHER_ORDER_GROUPS) > 0.5


def test_scores_per_term_and_basic_properties(textures128):
    a = textures128["gravel"][:64, :64]
    sc = texture_scores(a, a)
    assert set(SECOND_ORDER_GROUPS) | set(HIGHER_ORDER_GROUPS) <= set(sc)
    assert sc["distance"] == pytest.approx(0.0, abs=1e-12) and sc["similarity"] == pytest.approx(1.0)
    assert texture_scores(a, 3.0 * a)["similarity"] == pytest.approx(1.0)      # exposure invariant
    d2 = texture_scores(a, textures128["fabric"][:64, :64])
    assert d2["similarity"] < 0.5 and all(d2[g] >= 0 for g in HIGHER_ORDER_GROUPS)


def test_visible_structure_is_a_property_of_the_texture(textures128):
    assert visible_structure(textures128["fabric"])["structured"]
    flat = np.random.default_rng(0).standard_normal((64, 64))
    assert not visible_structure(flat)["structured"]


def test_steerable_pyramid_bands_are_oriented_and_analytic():
    y, x = np.mgrid[0:64, 0:64]
    vertical_stripes = np.cos(2 * np.pi * x / 2.9)                  # gradient along +x (r = 0.69): orientation 0
    pyr = steerable_pyramid(vertical_stripes, 2, 4)
    e = [float(np.mean(np.abs(b) ** 2)) for b in pyr.bands[0]]
    assert np.argmax(e) == 0 and e[0] > 20 * e[2]
    mag = np.abs(pyr.bands[0][0])
    assert mag.std() < 0.05 * mag.mean()                           # analytic: the envelope is flat
    up = upsample_complex(pyr.bands[1][0], (64, 64))
    assert up.shape == (64, 64)
    with pytest.raises(Exception):
        steerable_pyramid(np.zeros((30, 30)), 3)
