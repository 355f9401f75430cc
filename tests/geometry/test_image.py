"""Signed distance and bilinear sampling on analytic images: a rectangle's distances are known
in closed form, and bilinear interpolation reproduces an affine image exactly."""

import numpy as np
import pytest
from mvtrack.geometry import mask_signed_distance, sample_bilinear


def rectangle():
    mask = np.zeros((40, 60), bool)
    mask[10:30, 20:45] = True  # boundary on the pixel edges x = 19.5 / 44.5, y = 9.5 / 29.5
    return mask


def test_signed_distance_is_positive_inside_with_the_zero_level_on_pixel_edges():
    """The old copies had opposite signs (recon: positive inside, track's refinement: negative
    inside); positive inside is kept (an occupancy-like field: ``> 0`` is the silhouette), the
    refinement negates it. Distances to the rectangle's edges are exact to 1e-3 px (the precise
    OpenCV transform)."""
    d = mask_signed_distance(rectangle())
    assert d.dtype == np.float32
    assert d[20, 20] == pytest.approx(0.5) and d[20, 19] == pytest.approx(-0.5)
    assert d[20, 32] == pytest.approx(9.5, abs=1e-3)  # nearest edge: row 29.5
    assert d[20, 0] == pytest.approx(-19.5, abs=1e-3)
    assert np.array_equal(d > 0, rectangle())


def test_signed_distance_crop_is_exact_within_the_margin():
    yy, xx = np.mgrid[:240, :320]
    mask = (xx - 160.3) ** 2 + (yy - 118.7) ** 2 < 45.0**2
    full = mask_signed_distance(mask)
    crop = mask_signed_distance(mask, margin=12)
    near = full >= -12
    assert np.allclose(crop[near], full[near], atol=1e-4)  # same transform, float32 rounding
    assert np.all(crop[~near] <= -12)
    # a disc: the distance at the centre is its radius (to half a pixel of discretisation)
    assert full[119, 160] == pytest.approx(45.0, abs=1.0)


def test_signed_distance_of_empty_and_full_masks():
    assert np.all(mask_signed_distance(np.zeros((5, 7), bool)) == -1e6)
    assert np.all(mask_signed_distance(np.ones((5, 7), bool)) == 1e6)
    with pytest.raises(ValueError, match="mask"):
        mask_signed_distance(np.zeros((5, 7)))


def test_bilinear_reproduces_an_affine_image_exactly():
    """Bilinear interpolation is exact on an affine image: to 1e-12 of values ~100 (float64)."""
    H, W = 30, 50
    yy, xx = np.mgrid[:H, :W]
    img = 0.7 * xx + 1.3 * yy + 2.0
    rng = np.random.default_rng(0)
    uv = rng.uniform([0, 0], [W - 1, H - 1], size=(2000, 2))
    want = 0.7 * uv[:, 0] + 1.3 * uv[:, 1] + 2.0
    assert np.abs(sample_bilinear(img, uv) - want).max() < 1e-12
    # float32 images (distance images) are read in float64: only their own rounding remains
    got32 = sample_bilinear(img.astype(np.float32), uv)
    assert got32.dtype == np.float64 and np.abs(got32 - want).max() < 1e-5


def test_bilinear_replicates_the_border_and_keeps_shapes():
    img = np.arange(12, dtype=np.float64).reshape(3, 4)
    assert sample_bilinear(img, np.array([[-5.0, 1.0]]))[0] == img[1, 0]
    assert sample_bilinear(img, np.array([[10.0, 10.0]]))[0] == img[2, 3]
    assert sample_bilinear(img, np.array([[3.0, 2.0]]))[0] == img[2, 3]  # the last pixel centre
    assert sample_bilinear(img, np.zeros((5, 7, 2))).shape == (5, 7)
    assert sample_bilinear(img, np.zeros((0, 2))).shape == (0,)
    out = sample_bilinear(img, np.array([[np.nan, 1.0], [1.0, 1.0]]))
    assert np.isnan(out[0]) and out[1] == img[1, 1]
    # one-pixel-wide images
    col = np.array([[1.0], [3.0]])
    assert sample_bilinear(col, np.array([[0.0, 0.5]]))[0] == pytest.approx(2.0)
