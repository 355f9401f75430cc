"""The plate mask's outline re-decided by luma (recon.segment.trim_outline) on an analytic disk.

A lossy codec stores chroma at half resolution (4:2:0): the disk's colour bleeds onto the
background pixels next to its outline and the colour test takes them for foreground. Here the
codec is simulated exactly that way (RGB -> YCrCb, chroma averaged over 2x2 blocks and
interpolated back, luma kept), on a disk whose centre-sampled silhouette is known.
"""

from __future__ import annotations

import cv2
import numpy as np
from mvtrack.recon.config import SegmentationConfig
from mvtrack.recon.segment import PlateModel, clean_mask, plate_foreground, trim_outline

H, W, R = 160, 200, 41.3  # a disk of radius 41.3 px: its outline crosses pixels at every phase


def _chroma_420(rgb: np.ndarray) -> np.ndarray:
    ycc = cv2.cvtColor(rgb, cv2.COLOR_RGB2YCrCb).astype(np.float32)
    for k in (1, 2):
        low = cv2.resize(ycc[:, :, k], (W // 2, H // 2), interpolation=cv2.INTER_AREA)
        ycc[:, :, k] = cv2.resize(low, (W, H), interpolation=cv2.INTER_LINEAR)
    return cv2.cvtColor(np.clip(np.rint(ycc), 0, 255).astype(np.uint8), cv2.COLOR_YCrCb2RGB)


def _scene(subject_rgb, plate_rgb=(70, 90, 160), seed=0):
    rng = np.random.default_rng(seed)
    plates = np.clip(np.array(plate_rgb) + rng.normal(0, 2.0, (5, H, W, 3)), 0, 255).astype(np.uint8)
    model = PlateModel.from_frames(plates)
    yy, xx = np.mgrid[:H, :W]
    disk = (xx - 97.4) ** 2 + (yy - 81.7) ** 2 <= R**2  # the silhouette at the pixel centres
    frame = np.where(disk[:, :, None], np.array(subject_rgb, np.uint8), plates[0])
    return model, disk, _chroma_420(frame)


def _masks(subject_rgb):
    cfg = SegmentationConfig(method="plate")
    model, disk, frame = _scene(subject_rgb)
    raw = clean_mask(plate_foreground(frame, model, cfg)[0], cfg)
    return disk, raw, trim_outline(frame, raw, model, cfg)


def test_outline_bleed_of_a_lossy_codec_is_trimmed():
    """The control: the colour test's mask is grown by the chroma bleed (measured 4.9% of the
    disk's area, all outside it). Trimmed by luma, its error is a quarter of that at most
    (measured 0: luma is exact here; a real codec also rings in luma) and it never cuts into the
    disk by more than 0.5% of its area."""
    disk, raw, trimmed = _masks((200, 120, 60))  # luma 136 against the plate's 92
    area = disk.sum()
    grown = (raw & ~disk).sum() / area
    assert grown > 0.02 and (disk & ~raw).sum() == 0
    assert (trimmed ^ disk).sum() / area < 0.25 * grown
    assert (disk & ~trimmed).sum() / area < 0.005


def test_outline_is_kept_where_luma_cannot_tell():
    """A subject of the plate's own luma (it differs in chroma only): no outline pixel is
    judged, the mask is the colour test's."""
    cfg = SegmentationConfig(method="plate")
    model, disk, frame = _scene((150, 70, 50))  # luma 91.6, the plate's 92.0
    raw = clean_mask(plate_foreground(frame, model, cfg)[0], cfg)
    assert raw.sum() > 0.9 * disk.sum()
    assert np.array_equal(trim_outline(frame, raw, model, cfg), raw)


def test_the_segmenter_trims_frames_read_from_a_video_only():
    """``Segmenter``: a camera whose frames come from a video gets the trimmed mask, one read
    from images the colour test's (no bleed to undo; docs/recon.md, "Outline by luma")."""
    from types import SimpleNamespace

    from mvtrack.recon.segment import Segmenter

    cfg = SegmentationConfig(method="plate")
    model, disk, frame = _scene((200, 120, 60))
    rng = np.random.default_rng(0)  # the plate frames _scene's model was made from
    plates = np.clip(np.array((70, 90, 160)) + rng.normal(0, 2.0, (5, H, W, 3)), 0, 255).astype(np.uint8)
    masks = {}
    for video in (True, False):
        scene = SimpleNamespace(root="scene_dir", has_masks=False, has_background=True, has_frames=True,
                                n_frames=1, background=lambda cam: plates, frame=lambda cam, t: frame,
                                is_video=lambda cam, v=video: v)
        masks[video] = Segmenter(scene, cfg).mask("cam00", 0)
    raw = clean_mask(plate_foreground(frame, model, cfg)[0], cfg)
    assert np.array_equal(masks[False], raw)
    assert np.array_equal(masks[True], trim_outline(frame, raw, model, cfg)) and masks[True].sum() < raw.sum()
