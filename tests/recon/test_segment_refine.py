"""GrabCut refinement of plate masks (``SegmentationConfig.refine = "grabcut"``).

The synthetic frame mimics the Middlebury dino's failure: a bright disk shaded down to dim grey
on one side, over a near-black background, with a dim lit "fold" of backdrop attached to its
top (sharp edge against the disk, soft falloff into the background) and a thin dim "leg".
A 15 grey-level threshold keeps the fold as part of the disk's component; the refinement must
drop it and keep the disk's dim side and the leg.
"""

from types import SimpleNamespace

import cv2
import numpy as np
import pytest
from mvtrack.checks import InputError
from mvtrack.recon.config import SegmentationConfig
from mvtrack.recon.segment import (
    PlateModel,
    Segmenter,
    clean_mask,
    grabcut_refine,
    plate_distance,
    plate_foreground,
    resolve_method,
)

H, W = 220, 240
CENTER, RADIUS = (120, 125), 50  # (row, col), px


def _frame(seed: int = 0):
    """RGB frame and the truth: disk (subject), fold (background), dim side, leg (subject)."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:H, 0:W]
    disk = (yy - CENTER[0]) ** 2 + (xx - CENTER[1]) ** 2 <= RADIUS**2
    # the leg: 5 px wide, dim, hanging from the disk's bottom-left
    leg = (np.abs(xx - 95) <= 2) & (yy > CENTER[0]) & (yy < CENTER[0] + RADIUS + 25) & ~disk
    subject = disk | leg
    # fold: an ellipse over the disk's top-right rim, its brightness falling off softly outwards
    fold_alpha = (((yy - 62) / 22.0) ** 2 + ((xx - 165) / 34.0) ** 2 <= 1).astype(np.float64)
    fold_alpha = cv2.GaussianBlur(fold_alpha, (0, 0), 3.0)
    img = np.full((H, W, 3), 4.0) + fold_alpha[..., None] * np.array([34.0, 30.0, 26.0])
    # plaster shaded from 210 (top) to 28 grey levels (bottom): the dim side is below 45, the
    # refinement's sure-foreground level, and above the 15 grey-level threshold
    shade = 210.0 - 182.0 * np.clip((yy - (CENTER[0] - RADIUS)) / (2.0 * RADIUS), 0, 1)
    img[disk] = (shade[..., None] * np.array([1.0, 0.98, 0.95]))[disk]
    img[leg] = [30.0, 29.0, 28.0]
    img += rng.normal(0.0, 1.5, img.shape)
    fold = (fold_alpha * 34.0 > 20.0) & ~subject
    dim = disk & (shade < 45.0)
    return np.clip(img, 0, 255).astype(np.uint8), subject, fold, dim, leg


def _masks(config):
    img, subject, fold, dim, leg = _frame()
    model = PlateModel.from_frames(np.zeros((1, H, W, 3), np.uint8), min_std=config.min_std)
    mask = clean_mask(plate_foreground(img, model, config)[0], config)
    core = plate_distance(img, model) > config.refine_core_factor * config.color_threshold
    refined = clean_mask(grabcut_refine(img, mask, core, config), config)
    return mask, refined, subject, fold, dim, leg


def test_grabcut_drops_an_attached_dim_fold_and_keeps_the_dim_subject():
    config = SegmentationConfig(method="plate", refine="grabcut")  # 15 grey levels
    mask, refined, subject, fold, dim, leg = _masks(config)
    assert fold.sum() > 1000 and dim.sum() > 300
    # the threshold alone keeps the fold, in one component with the disk (no component filter
    # can separate them)
    assert (mask & fold).sum() > 0.9 * fold.sum()
    _, lab = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
    assert len(np.unique(lab[mask & (fold | subject)])) == 1
    # refined: the fold is gone and the error is within about a pixel of the outline
    # (2 pi r = 314 px for the disk alone)
    assert (refined & fold).sum() < 0.02 * fold.sum()
    assert (refined ^ subject).sum() < 320
    # the disk's dim side (below the sure-foreground level, colour close to the fold's) and
    # the thin leg stay
    assert (refined & dim).sum() > 0.97 * dim.sum()
    assert (refined & leg).sum() > 0.9 * leg.sum()


def test_segmenter_applies_the_refinement_to_plate_masks():
    img, subject, fold, *_ = _frame()
    scene = SimpleNamespace(
        root="scene_dir", has_masks=False, has_background=True, has_frames=True, n_frames=1,
        background=lambda cam: np.zeros((1, H, W, 3), np.uint8), frame=lambda cam, t: img,
        is_video=lambda cam: False,
    )
    plain = Segmenter(scene, SegmentationConfig(method="plate")).mask("cam00", 0)
    refined = Segmenter(scene, SegmentationConfig(method="plate", refine="grabcut")).mask("cam00", 0)
    assert np.array_equal(refined, _masks(SegmentationConfig(method="plate", refine="grabcut"))[1])
    assert (plain & fold).sum() > 0.9 * fold.sum() and (refined & fold).sum() < 0.02 * fold.sum()
    assert (refined ^ subject).sum() < 320


def test_the_fold_the_cut_removed_has_zero_foreground_probability():
    """The colours alone would call the lit fold foreground (it is far above the black plate and
    the subject's dim side shares its colour); the refinement decided it is background, and the
    probability the occupancy fusion reads says so too."""
    img, subject, fold, *_ = _frame()
    scene = SimpleNamespace(
        root="scene_dir", has_masks=False, has_background=True, has_frames=True, n_frames=1,
        background=lambda cam: np.zeros((1, H, W, 3), np.uint8), frame=lambda cam, t: img,
        is_video=lambda cam: False,
    )
    seg = Segmenter(scene, SegmentationConfig(method="plate", refine="grabcut"))
    mask, p = seg.mask_and_probability("cam00", 0)
    assert np.array_equal(mask, seg.mask("cam00", 0))
    assert np.quantile(p[fold], 0.99) == 0.0
    assert np.median(p[subject]) > 0.99


def test_only_thick_large_regions_leave_the_mask():
    config = SegmentationConfig(method="plate", refine="grabcut")
    _, refined, *_ = _masks(config)
    # a rejected region smaller than refine_min_area never leaves the mask: with the whole fold
    # below that area, the refinement changes nothing but additions
    keep_all = SegmentationConfig(method="plate", refine="grabcut", refine_min_area=100_000)
    mask, kept, subject, fold, *_ = _masks(keep_all)
    assert np.all(kept[mask]) and (kept & fold).sum() > 0.9 * fold.sum()
    assert (refined & fold).sum() < 0.02 * fold.sum()


def test_grabcut_leaves_empty_and_full_masks_alone():
    config = SegmentationConfig(method="plate", refine="grabcut")
    img = np.zeros((40, 50, 3), np.uint8)
    empty = np.zeros((40, 50), bool)
    assert not grabcut_refine(img, empty, empty, config).any()
    full = np.ones((40, 50), bool)
    assert grabcut_refine(img, full, full, config).all()
    with pytest.raises(ValueError, match="mask"):
        grabcut_refine(img, full[:10], full, config)


@pytest.mark.parametrize(
    "option,value",
    [
        ("refine", "watershed"),
        ("refine_core_factor", 1.0),
        ("refine_core_factor", float("nan")),
        ("refine_core_factor", True),
        ("refine_band", 0),
        ("refine_iterations", 0),
        ("refine_min_radius", 0),
        ("refine_min_area", -1),
        ("refine_min_area", 2.5),
    ],
)
def test_refine_options_are_validated(option, value):
    with pytest.raises(ValueError, match=option):
        SegmentationConfig(**{option: value})


@pytest.mark.parametrize("method", ["mog2", "given"])
def test_refine_needs_the_plate_method(method):
    scene = SimpleNamespace(root="scene_dir", has_masks=True, has_background=True, has_frames=True)
    with pytest.raises(InputError, match="refine='grabcut' needs method 'plate'"):
        resolve_method(SegmentationConfig(method=method, refine="grabcut"), scene)
    assert resolve_method(SegmentationConfig(method="plate", refine="grabcut"), scene) == "plate"
