"""Image reading, Otsu threshold, mask cleaning (seaice_jax.scene.image)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from seaice_jax.errors import ConfigError, SceneError
from seaice_jax.scene import image as im
from _paths import BAFFIN, BAFFIN_LAND, BEAUFORT, CROP, CROP_LAND, NARES_JPG, needs_shared


def otsu_reference(values: np.ndarray, nbins: int = 256) -> float:
    """docs/model.md 9.1: argmax_t w0 w1 (mu0 - mu1)^2 over a histogram; returns the bin edge."""
    hist, edges = np.histogram(values, bins=nbins, range=(0.0, 1.0))
    centres = 0.5 * (edges[1:] + edges[:-1])
    w0 = np.cumsum(hist)
    w1 = w0[-1] - w0
    s0 = np.cumsum(hist * centres)
    m0 = s0 / np.maximum(w0, 1)
    m1 = (s0[-1] - s0) / np.maximum(w1, 1)
    k = int(np.argmax(w0 * w1 * (m0 - m1) ** 2))
    return float(edges[k + 1])


# ------------------------------------------------------------------------------ reading
def test_read_committed_rgba_png():
    a = im.read_image(CROP)
    assert a.shape == (160, 160, 4) and a.dtype == np.uint8
    colour, valid = im.split_alpha(a)
    assert colour.shape == (160, 160, 3) and valid is None  # opaque everywhere
    g = im.to_grey(a)
    assert g.shape == (160, 160) and 0.0 <= g.min() < g.max() <= 1.0


def test_bgr_converted_to_rgb(tmp_path):
    rgb = np.zeros((4, 5, 3), np.uint8)
    rgb[..., 0] = 200  # red
    cv2.imwrite(str(tmp_path / "red.png"), rgb[..., ::-1])
    a = im.read_image(tmp_path / "red.png")
    assert np.all(a[..., 0] == 200) and np.all(a[..., 2] == 0)
    assert np.allclose(im.to_grey(a), 0.299 * 200 / 255)


def test_16bit_grey_scaled_by_dtype(tmp_path):
    g = np.zeros((20, 30), np.uint16)
    g[:, 15:] = 60000
    cv2.imwrite(str(tmp_path / "g16.png"), g)
    a = im.read_image(tmp_path / "g16.png")
    assert a.dtype == np.uint16
    grey = im.to_grey(a)
    assert np.isclose(grey.max(), 60000 / 65535)
    ice, land, info = im.ice_mask(a, clean=False)
    assert ice[:, 15:].all() and not ice[:, :15].any()
    assert 0.0 <= info["threshold"] < 60000 / 65535


@needs_shared
def test_shared_geotiffs_and_jpegs_read():
    a = im.read_image(BAFFIN)
    assert a.shape == (800, 800, 4) and a.dtype == np.uint8
    land = im.to_mask(BAFFIN_LAND)
    assert land.shape == (800, 800)
    assert 0.005 < land.mean() < 0.02  # the land in the south-west corner
    n = im.read_image(NARES_JPG)
    assert n.shape == (1044, 1029, 3)
    b = im.read_image(BEAUFORT)
    assert b.shape == (1060, 2460, 3)


def test_landmask_alpha_band_half_coverage():
    m = im.read_image(CROP_LAND)
    land = im.to_mask(m)
    alpha = m[..., 3]
    assert np.array_equal(land, alpha > 127.5)
    assert 0.05 < land.mean() < 0.3


# ------------------------------------------------------------------------------ Otsu
def test_otsu_matches_reference_on_bimodal_image():
    rng = np.random.default_rng(3)
    g = np.concatenate([rng.normal(0.2, 0.05, 4000), rng.normal(0.75, 0.08, 6000)])
    g = np.clip(g, 0, 1).reshape(100, 100)
    t = im.otsu_threshold(g)
    assert abs(t - otsu_reference(g.ravel())) < 2.0 / 255
    assert 0.35 < t < 0.6


def test_otsu_uses_only_valid_pixels():
    g = np.full((50, 50), 0.1)
    g[:, 25:] = 0.9
    g[:10] = 0.5  # "land" rows that would move the threshold
    valid = np.ones_like(g, bool)
    valid[:10] = False
    t = im.otsu_threshold(g, valid)
    assert 0.1 <= t < 0.9
    assert np.all((g > t)[10:, 25:]) and not np.any((g > t)[10:, :25])


def test_otsu_constant_image_is_an_error():
    with pytest.raises(SceneError, match="no ice/water contrast"):
        im.otsu_threshold(np.full((10, 10), 0.3))


def test_crop_threshold_and_ice_fraction():
    ice, land, info = im.ice_mask(CROP, landmask=CROP_LAND)
    print(f"\ncrop: Otsu threshold {info['threshold']:.4f}, ice fraction over non-land {info['ice_fraction']:.4f}")
    assert not (ice & land).any()
    assert 0.3 < info["threshold"] < 0.55
    assert 0.3 < info["ice_fraction"] < 0.6
    assert info["ice_fraction"] == pytest.approx(ice.sum() / (~land).sum())


@needs_shared
def test_baffin_threshold_and_ice_fraction():
    ice, land, info = im.ice_mask(BAFFIN, landmask=BAFFIN_LAND)
    print(f"\nBaffin Bay: Otsu threshold {info['threshold']:.4f} (x255 = {info['threshold_uint8']:.1f}), "
          f"ice fraction over non-land pixels {info['ice_fraction']:.4f} (raw {info['ice_fraction_raw']:.4f})")
    assert info["threshold"] == pytest.approx(0.4733, abs=0.01)
    assert info["ice_fraction"] == pytest.approx(0.828, abs=0.01)


# ------------------------------------------------------------------------------ cleaning
def test_clean_mask_removes_specks_fills_holes_and_respects_land():
    m = np.zeros((60, 60), bool)
    m[10:50, 10:50] = True
    m[28:31, 28:31] = False  # small hole
    m[2, 2] = True  # speck
    valid = np.ones_like(m)
    valid[:, 45:] = False  # land
    c = im.clean_mask(m, valid=valid)
    assert not c[2, 2]
    assert c[29, 29]
    assert not c[:, 45:].any()
    assert c[20:40, 20:40].all()


def test_binary_mask_input_skips_threshold():
    m = np.zeros((30, 30), bool)
    m[5:25, 5:25] = True
    ice, land, info = im.ice_mask(m, clean=False)
    assert np.array_equal(ice, m) and info["threshold"] is None


# ------------------------------------------------------------------------------ bad input
def test_unreadable_file(tmp_path):
    p = tmp_path / "broken.png"
    p.write_bytes(b"this is not an image at all")
    with pytest.raises(ConfigError, match="unreadable"):
        im.read_image(p)
    with pytest.raises(ConfigError, match="no such file"):
        im.read_image(tmp_path / "missing.tif")


def test_landmask_of_another_size():
    a = im.read_image(CROP)
    with pytest.raises(SceneError, match=r"landmask: shape 20 x 30 .* differs from the image's 160 x 160"):
        im.ice_mask(a, landmask=np.zeros((20, 30), bool))


def test_image_without_ice():
    dark = np.full((40, 40, 3), 12, np.uint8)
    dark[::7, ::5] = 15  # a little texture, still no ice after cleaning
    with pytest.raises(SceneError, match="no ice"):
        im.ice_mask(dark)
    with pytest.raises(SceneError, match="no ice"):
        im.ice_mask(np.zeros((10, 10), bool))
