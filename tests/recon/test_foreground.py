"""Per-pixel foreground probability (``recon.foreground``) on a synthetic frame.

Plate: two colours in halves (left grey-blue, right mustard), noise of 4.5 grey levels in the
frame against a plate model floored at 3 (so the noise scale must be estimated). Subject: a disk
of a red colour unlike the plate, with a patch in the mustard colour: over the left half
(blue plate) that patch is confident foreground and teaches the subject's colour model; over the
right half it is the plate's own colour, which the threshold calls background. A dark floor
shadow (the plate dimmed to 0.6) beside the disk.
"""

import numpy as np
import pytest
from mvtrack.recon.config import SegmentationConfig
from mvtrack.recon.foreground import foreground_probability, noise_scale
from mvtrack.recon.segment import PlateModel, clean_mask, plate_foreground

H, W = 160, 240
BLUE, MUSTARD, RED = np.array([90, 100, 140]), np.array([200, 165, 60]), np.array([190, 50, 45])


def _scene(seed=0):
    rng = np.random.default_rng(seed)
    plate = np.zeros((H, W, 3))
    plate[:, : W // 2] = BLUE
    plate[:, W // 2:] = MUSTARD
    yy, xx = np.mgrid[0:H, 0:W]
    disk = (yy - 80) ** 2 + (xx - 120) ** 2 <= 50**2
    patch = disk & (np.abs(yy - 80) < 12)  # a band across the disk, over both plate halves
    img = plate.copy()
    img[disk] = RED
    img[patch] = MUSTARD
    shadow = ((yy - 140) ** 2 + (xx - 200) ** 2 <= 12**2) & ~disk
    img[shadow] *= 0.6
    img += rng.normal(0, 4.5, img.shape)
    frame = np.clip(img, 0, 255).astype(np.uint8)
    model = PlateModel.from_frames(np.clip(plate, 0, 255).astype(np.uint8)[None], min_std=3.0)
    camo = patch & (xx >= W // 2)
    return frame, model, disk, camo, shadow


def test_probability_separates_subject_plate_shadow_and_flags_the_camouflaged_patch():
    frame, model, disk, camo, shadow = _scene()
    cfg = SegmentationConfig(color_threshold=8.0)  # 4.5 grey-level noise against a 3 floor
    mask = clean_mask(plate_foreground(frame, model, cfg)[0], cfg)
    assert mask[camo].mean() < 0.05  # the threshold misses the patch over its own colour
    p = foreground_probability(frame, model, mask, cfg)
    assert p.dtype == np.float32 and p.shape == (H, W) and 0 <= p.min() and p.max() <= 1
    inner = disk & ~camo
    assert np.median(p[inner]) > 0.99  # the subject: certain
    xx = np.mgrid[0:H, 0:W][1]
    blue = ~disk & ~shadow & (xx < W // 2)
    assert np.quantile(p[blue], 0.99) < 0.01  # a plate colour the subject does not wear: certain
    assert np.quantile(p[shadow], 0.9) < 0.01  # the shadow model explains the dimmed plate
    # the patch over its own colour: ambiguous, neither the plate's ~0 nor the subject's ~1, and
    # far above the plate it does not share a colour with; the colours alone cannot tell it from
    # the mustard plate (the other views' geometry does: recon.fusion)
    assert 0.02 < np.median(p[camo]) < 0.9
    assert np.median(p[camo]) > 10 * np.quantile(p[blue], 0.99)


def test_noise_scale_matches_the_frame_noise():
    rng = np.random.default_rng(1)
    z = rng.normal(0, 2.0, (50_000, 3))  # twice the plate's deviation
    k = noise_scale((z**2).sum(axis=1), np.ones(50_000, bool))
    assert k == pytest.approx(2.0, rel=0.03)
    assert noise_scale(np.ones(10), np.ones(10, bool)) == 1.0  # too few pixels: the plate's own


def test_empty_mask_gives_zero_probability():
    frame, model, *_ = _scene()
    p = foreground_probability(frame, model, np.zeros((H, W), bool), SegmentationConfig())
    assert not p.any()
