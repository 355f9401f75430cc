"""Silhouettes from colour frames: background-plate model with shadow rejection, or frozen MOG2.

Plate model (per pixel, per channel mean and standard deviation over the plate frames, the
deviation floored at ``min_std``): a pixel is a foreground candidate when the RMS of its
per-channel differences to the mean, in deviations, exceeds ``color_threshold``. A candidate is
a cast **shadow**, not foreground, when it is the background colour dimmed: its brightness ratio
``r = <I, B> / <B, B>`` lies in ``shadow_ratio`` and its chromaticity change
``|I - r B| / |B|`` is at most ``shadow_chroma``. Then: opening and closing, filling holes
smaller than ``max_hole_area``, removing blobs smaller than ``min_blob_area``.

**Outline by luma** (plate model, frames read from a video): lossy video stores chroma at half
resolution (4:2:0) and rings at edges, so the subject's colour bleeds onto the background pixels next to its
outline and the colour test takes them for foreground: a band about one pixel wide, 3.7-5.3% of
the silhouette's area on the crane and pdance renders read from their mp4 videos (docs/recon.md,
"Outline by luma"). Luma is stored at full resolution. Each mask pixel on the outline (a
background 8-neighbour) is read as a mix ``Y = a Y_s + (1 - a) Y_b`` of the subject's luma
``Y_s`` (the mean over the mask pixels ``_OUTLINE_INNER_PX`` inside, within a
``_OUTLINE_WINDOW``-pixel window) and the plate's ``Y_b``; below ``_OUTLINE_COVERAGE`` it leaves
the mask. Not at half coverage: the subject's own outline reads darker or lighter than the pixels
just inside it (shading at grazing angles, texture), and at 0.5 a lossless render and the studio's
real video lose true outline pixels (0.5: png dancer error 0.38 -> 0.45% of the area, studio IoU
0.838 -> 0.837; 0.3: 0.37%, 0.840; docs/recon.md). Where the two lumas differ by less than
``color_threshold`` deviations of the plate's luma, luma cannot tell and the pixel stays. Frames
read from images are left alone (``Scene.is_video``): there is no bleed to undo there, and the
rule cost the lossless renders and the dino's stills what it gains on video (camouflaged
dancer's exact hull 7.94 -> 8.91% error, the dino's worst view 99.36 -> 99.26% coverage;
docs/recon.md). Frames decoded from a video into ``images/`` keep the bleed but are not
trimmed: import the videos as videos.

Optional refinement (``refine="grabcut"``, plate model only): a threshold lets through dim
background that differs from the plate (a lit fold of a dark backdrop cloth) and, when that
region touches the subject, no component filter can separate them. OpenCV GrabCut, initialised
with the mask (sure foreground: the eroded pixels far above the threshold; probable foreground:
the mask; probable background: a band around it; sure background: the rest), re-labels the
uncertain pixels with colour models of both sides and a contrast-sensitive smoothness term, so
its cut follows the strong edge between the subject and the dim region. The cut only decides
regions: the mask loses what the cut rejects where that is thick (contains a disk of
``refine_min_radius``) and large (``refine_min_area``); the pixels the cut adds are kept.

Plate refit (``plate_refit_frames``, plate model only): a plate that is not what the videos show
of the empty scene (a lossless still beside lossy videos, whose codec paints a stable pattern of
errors over a textured backdrop; lighting that drifted since the plate was shot) makes every
frame's mask full of false positives. The run's own frames tell the truth where they are
confidently background: outside the reprojected visual hull. On ``plate_refit_frames`` evenly
spaced frames the plate masks are carved (64 voxels along the volume; a voxel outside the masks
of at most a quarter of the cameras, two at most, is kept: what the plate test missed in a few
views, a camouflaged limb, must not be learned as background), each camera's hull footprint is
grown by ``_REFIT_MARGIN_PX`` (codec smear and shadows at the subject's outline), pixels the
plate test classifies as cast shadow are no samples either (the subject's shadow moves over the
floor: a pixel lit in some sampled frames and shadowed in others gets a median between the two
and a MAD that hides a limb standing there in another frame), and a pixel background in at
least ``_REFIT_MIN_SAMPLES`` of those frames takes their median colour as its mean and
``max(plate deviation, 1.4826 MAD)`` as its deviation (robust to the subject passing in a
minority of them); other pixels keep
the plate's. Scenes with fewer frames than that (a single still per camera) keep their plate.

MOG2 (``method="mog2"``) learns a Gaussian mixture per pixel from the plate frames and is then
frozen (``learningRate=0``): a subtractor that keeps learning absorbs a subject who stands still.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from mvtrack.checks import EmptyResultError, InputError, check_array, check_int
from mvtrack.recon.config import SegmentationConfig
from mvtrack.recon.foreground import checked_probability, foreground_probability

__all__ = [
    "PlateModel",
    "plate_foreground",
    "clean_mask",
    "trim_outline",
    "plate_distance",
    "grabcut_refine",
    "Mog2Model",
    "Segmenter",
    "resolve_method",
    "refit_plate",
]


@dataclass(frozen=True, eq=False)
class PlateModel:
    """Per-pixel background colour statistics.

    Attributes
    ----------
    mean, std : (H, W, 3) float32
        RGB mean and standard deviation (grey levels) over the plate frames.
    """

    mean: np.ndarray
    std: np.ndarray

    @classmethod
    def from_frames(cls, frames: np.ndarray, *, min_std: float = 3.0) -> PlateModel:
        """Build from (N, H, W, 3) uint8 RGB frames of the empty scene (N >= 1)."""
        f = check_array(frames, "plate frames", shape=(None, None, None, 3), dtype=np.uint8)
        if f.shape[0] == 0:
            raise ValueError("plate frames: need at least one frame")
        # sums in float64 frame by frame: no float copy of the whole stack
        total = np.zeros(f.shape[1:], np.float64)
        total_sq = np.zeros(f.shape[1:], np.float64)
        for img in f:
            x = img.astype(np.float64)
            total += x
            total_sq += x * x
        mean = total / f.shape[0]
        var = np.maximum(total_sq / f.shape[0] - mean * mean, 0.0)
        std = np.maximum(np.sqrt(var), min_std)
        return cls(mean.astype(np.float32), std.astype(np.float32))


_REFIT_MARGIN_PX = 5  # footprint growth: codec smear and contact shadows at the subject's outline
_REFIT_MIN_SAMPLES = 3  # background samples a pixel needs for its median to replace the plate
_REFIT_RESOLUTION = 64  # voxels along the volume of the refit's hulls (footprints only)


def refit_plate(model: PlateModel, frames: np.ndarray, background: np.ndarray, *,
                min_samples: int = _REFIT_MIN_SAMPLES) -> PlateModel:
    """The plate re-estimated from frames where they are known to show the background.

    Parameters
    ----------
    model : PlateModel
        The plate's own statistics (kept where there are too few samples; its deviation is the
        floor of the new one).
    frames : (K, H, W, 3) uint8
        RGB frames of the scene.
    background : (K, H, W) bool
        Where each frame shows the unshadowed background (outside the reprojected hull, not
        classified as cast shadow).
    min_samples : int
        Background samples (>= 1) a pixel needs.

    Returns
    -------
    PlateModel
        Per pixel with at least ``min_samples`` samples: the median colour, and the larger of
        the plate's deviation and ``1.4826`` times the median absolute deviation.
    """
    f = check_array(frames, "frames", shape=(None, *model.mean.shape), dtype=np.uint8)
    bg = check_array(background, "background", shape=f.shape[:3], dtype=bool)
    check_int(min_samples, "min_samples", minimum=1)
    ok = bg.sum(axis=0) >= min_samples
    mean, std = model.mean.copy(), model.std.copy()
    if not ok.any():
        return PlateModel(mean, std)
    x = f[:, ok].astype(np.float32)  # (K, N, 3)
    x[~bg[:, ok]] = np.nan
    with np.errstate(invalid="ignore"):
        med = np.nanmedian(x, axis=0)
        mad = 1.4826 * np.nanmedian(np.abs(x - med), axis=0)
    mean[ok] = med
    std[ok] = np.maximum(mad, model.std[ok])
    return PlateModel(mean.astype(np.float32), std.astype(np.float32))


def plate_foreground(image: np.ndarray, model: PlateModel, config: SegmentationConfig):
    """Raw per-pixel classification against a plate model (no morphology).

    Parameters
    ----------
    image : (H, W, 3) uint8
        RGB frame.
    model : PlateModel
    config : SegmentationConfig

    Returns
    -------
    foreground : (H, W) bool
    shadow : (H, W) bool
        Pixels that differ from the background but were rejected as cast shadow.
    """
    img = check_array(image, "image", shape=model.mean.shape, dtype=np.float32)
    B = model.mean
    # squared RMS distance in deviations, compared squared (no square root per pixel)
    cand = _distance2(img, model) > np.float32(3.0 * config.color_threshold**2)
    shadow = np.zeros_like(cand)
    # the shadow test only on the candidates (a few % of the pixels)
    idx = np.flatnonzero(cand)
    if idx.size:
        i_c = img.reshape(-1, 3)[idx]
        b_c = B.reshape(-1, 3)[idx]
        bb = np.einsum("nc,nc->n", b_c, b_c) + np.float32(1e-6)
        ratio = np.einsum("nc,nc->n", i_c, b_c) / bb
        off = i_c - ratio[:, None] * b_c
        chroma2 = np.einsum("nc,nc->n", off, off) / bb
        lo, hi = config.shadow_ratio
        is_shadow = (ratio >= lo) & (ratio <= hi) & (chroma2 <= np.float32(config.shadow_chroma**2))
        shadow.reshape(-1)[idx[is_shadow]] = True
    return cand & ~shadow, shadow


def _distance2(img: np.ndarray, model: PlateModel) -> np.ndarray:
    """(H, W) float32 sum over channels of squared differences to the mean, in deviations."""
    z = (img - model.mean) / model.std
    return np.einsum("hwc,hwc->hw", z, z)


def plate_distance(image: np.ndarray, model: PlateModel) -> np.ndarray:
    """(H, W) float32 RMS colour distance of an (H, W, 3) uint8 RGB frame to the plate, in
    per-pixel deviations (what ``color_threshold`` is compared with)."""
    img = check_array(image, "image", shape=model.mean.shape, dtype=np.float32)
    return np.sqrt(_distance2(img, model) / np.float32(3.0))


def _disk(radius: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))


def clean_mask(mask: np.ndarray, config: SegmentationConfig) -> np.ndarray:
    """Opening, closing, small-hole filling and small-blob removal of a (H, W) bool mask."""
    m = check_array(mask, "mask", shape=(None, None), dtype=bool).astype(np.uint8)
    if config.open_radius:
        m = cv2.morphologyEx(m, cv2.MORPH_OPEN, _disk(config.open_radius))
    if config.close_radius:
        m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, _disk(config.close_radius))
    if config.max_hole_area:
        _, lab, stats, _ = cv2.connectedComponentsWithStats(1 - m, connectivity=4)
        x, y, w, h, area = stats.T
        H, W = m.shape
        inner = (x > 0) & (y > 0) & (x + w < W) & (y + h < H)  # holes do not touch the border
        fill = inner & (area < config.max_hole_area)
        fill[0] = False  # label 0 is the foreground itself
        holes = np.nonzero(fill)[0]
        if holes.size:
            m[np.isin(lab, holes)] = 1
    if config.min_blob_area:
        _, lab, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
        small = np.nonzero(stats[:, cv2.CC_STAT_AREA] < config.min_blob_area)[0]
        small = small[small > 0]  # label 0 is the background
        if small.size:
            m[np.isin(lab, small)] = 0
    return m > 0


_LUMA = np.array([0.299, 0.587, 0.114], np.float32)  # Rec. 601, the weights of the codecs' Y
_OUTLINE_INNER_PX = 1  # the subject's luma is read this far inside the outline (luma does not bleed)
_OUTLINE_WINDOW = 5  # pixels: the window the subject's luma is averaged over
_OUTLINE_COVERAGE = 0.3  # below this luma coverage an outline pixel is background (module doc)


def trim_outline(image: np.ndarray, mask: np.ndarray, model: PlateModel, config: SegmentationConfig) -> np.ndarray:
    """The mask without the outline pixels whose luma says they are mostly background.

    Parameters
    ----------
    image : (H, W, 3) uint8
        RGB frame.
    mask : (H, W) bool
        Its plate mask (``plate_foreground`` then ``clean_mask``).
    model : PlateModel
    config : SegmentationConfig
        ``color_threshold``: the lumas of subject and plate must differ by this many
        deviations of the plate's luma for an outline pixel to be judged.

    Returns
    -------
    (H, W) bool
        ``mask`` less the outline pixels below ``_OUTLINE_COVERAGE`` (module doc, "Outline by luma").
    """
    img = check_array(image, "image", shape=model.mean.shape, dtype=np.uint8)
    m = check_array(mask, "mask", shape=model.mean.shape[:2], dtype=bool)
    m8 = m.astype(np.uint8)
    outline = m & ~(cv2.erode(m8, np.ones((3, 3), np.uint8), borderValue=1) > 0)
    if not outline.any():
        return m.copy()
    y = img.astype(np.float32) @ _LUMA
    y_b = model.mean @ _LUMA
    sigma_b = np.sqrt((model.std * model.std) @ (_LUMA * _LUMA))  # the plate's luma deviation
    core = cv2.erode(m8, _disk(_OUTLINE_INNER_PX)).astype(np.float32)
    win = (_OUTLINE_WINDOW, _OUTLINE_WINDOW)
    count = cv2.boxFilter(core, -1, win, normalize=False, borderType=cv2.BORDER_CONSTANT)
    y_s = cv2.boxFilter(y * core, -1, win, normalize=False, borderType=cv2.BORDER_CONSTANT) / np.maximum(count, 1.0)
    contrast = y_s - y_b
    judged = outline & (count > 0) & (np.abs(contrast) >= np.float32(config.color_threshold) * sigma_b)
    coverage = (y - y_b) / np.where(judged, contrast, np.float32(1.0))
    return m & ~(judged & (coverage < _OUTLINE_COVERAGE))


_CORE_ERODE_PX = 3  # outline pixels mix subject and background: never sure foreground


def grabcut_refine(image: np.ndarray, mask: np.ndarray, core: np.ndarray, config: SegmentationConfig):
    """Edge- and colour-aware refinement of a threshold mask (OpenCV GrabCut, see module doc).

    Parameters
    ----------
    image : (H, W, 3) uint8
        RGB frame.
    mask : (H, W) bool
        The cleaned threshold mask (probable foreground).
    core : (H, W) bool
        Pixels far from the background (sure foreground once inside ``mask`` and eroded).
    config : SegmentationConfig
        ``refine_band``, ``refine_iterations``, ``refine_min_radius``, ``refine_min_area``.

    Returns
    -------
    (H, W) bool
        The refined mask (not cleaned again); ``mask`` itself when it is empty or leaves no
        background (nothing to learn a colour model from).
    """
    img = check_array(image, "image", shape=(None, None, 3), dtype=np.uint8)
    m = check_array(mask, "mask", shape=img.shape[:2], dtype=bool)
    c = check_array(core, "core", shape=img.shape[:2], dtype=bool)
    band = cv2.dilate(m.astype(np.uint8), _disk(config.refine_band)) > 0
    if not m.any() or band.all():
        return m
    # GrabCut on the band's bounding box plus one band of sure background: the background model
    # is learned near the subject (a whole frame of far background swamps the few colours that
    # matter, such as the backdrop next to the subject; measured in docs/recon.md), and faster
    ys, xs = np.nonzero(band)
    pad = config.refine_band
    y0, y1 = max(ys.min() - pad, 0), min(ys.max() + pad + 1, m.shape[0])
    x0, x1 = max(xs.min() - pad, 0), min(xs.max() + pad + 1, m.shape[1])
    crop = (slice(y0, y1), slice(x0, x1))
    labels = np.full((y1 - y0, x1 - x0), cv2.GC_BGD, np.uint8)
    labels[band[crop]] = cv2.GC_PR_BGD
    labels[m[crop]] = cv2.GC_PR_FGD
    sure = cv2.erode((c & m).astype(np.uint8), _disk(_CORE_ERODE_PX)) > 0
    labels[sure[crop]] = cv2.GC_FGD
    bgd, fgd = np.zeros((1, 65)), np.zeros((1, 65))
    bgr = np.ascontiguousarray(img[crop][..., ::-1])
    # GrabCut's mixtures start from k-means on OpenCV's global RNG: seeded, the cut of a frame
    # does not depend on what ran before it in the process (worker pools gave different masks)
    cv2.setRNGSeed(0)
    cv2.grabCut(bgr, labels, None, bgd, fgd, config.refine_iterations, cv2.GC_INIT_WITH_MASK)
    cut = np.zeros_like(m)
    cut[crop] = (labels == cv2.GC_FGD) | (labels == cv2.GC_PR_FGD)
    # only thick, large rejected regions leave the mask: the cut shaves dim outlines and thin
    # dim parts (a pixel lost in one view is volume lost in all), the threshold keeps them
    rejected = (m & ~cut).astype(np.uint8)
    disk = _disk(config.refine_min_radius)
    thick = cv2.morphologyEx(rejected, cv2.MORPH_OPEN, disk)
    _, lab, stats, _ = cv2.connectedComponentsWithStats(thick, connectivity=8)
    large = np.nonzero(stats[:, cv2.CC_STAT_AREA] >= config.refine_min_area)[0]
    thick = np.isin(lab, large[large > 0]).astype(np.uint8)
    removed = (cv2.dilate(thick, disk) > 0) & (rejected > 0)
    return (m & ~removed) | cut


# passes over the plate frames while training MOG2 (a single plate image needs several for the
# mixture to settle); it was an option: 1 and 20 passes give the same masks on the rendered
# dancer, so it left the config (docs/recon.md)
_MOG2_TRAIN_REPEATS = 20


class Mog2Model:
    """OpenCV MOG2 trained on plate frames, then frozen.

    Parameters
    ----------
    frames : (N, H, W, 3) uint8
        RGB frames of the empty scene.
    config : SegmentationConfig
    """

    def __init__(self, frames: np.ndarray, config: SegmentationConfig):
        f = check_array(frames, "plate frames", shape=(None, None, None, 3), dtype=np.uint8)
        n_train = f.shape[0] * _MOG2_TRAIN_REPEATS
        self.sub = cv2.createBackgroundSubtractorMOG2(
            history=n_train, varThreshold=config.mog2_var_threshold, detectShadows=True
        )
        self.sub.setVarMin(config.min_std**2)
        self.sub.setVarInit(max(config.min_std**2, 15.0))
        self.sub.setShadowThreshold(config.shadow_ratio[0])
        for _ in range(_MOG2_TRAIN_REPEATS):
            for img in f:
                self.sub.apply(cv2.cvtColor(img, cv2.COLOR_RGB2BGR))

    def foreground(self, image: np.ndarray) -> np.ndarray:
        """(H, W) bool raw foreground of an RGB frame (shadow pixels, labelled 127, excluded)."""
        out = self.sub.apply(cv2.cvtColor(image, cv2.COLOR_RGB2BGR), learningRate=0)
        return out == 255


def resolve_method(config: SegmentationConfig, scene) -> str:
    """The concrete method for ``scene`` (``auto`` -> given masks if present, else plate)."""
    method = config.method
    if method == "auto":
        method = "given" if scene.has_masks else "plate"
    if method == "given" and not scene.has_masks:
        raise InputError(f"{scene.root}: segmentation 'given' needs masks/<camera>/NNNNNN.png")
    if config.refine != "none" and method != "plate":
        raise InputError(
            f"{scene.root}: segmentation refine={config.refine!r} needs method 'plate' "
            f"(the colour distance to the plate marks its sure foreground), not {method!r}"
        )
    if method in ("plate", "mog2"):
        if not scene.has_background:
            raise InputError(
                f"{scene.root}: segmentation {method!r} needs background plates "
                "(background/<camera>.png or .mp4); or give masks/ and use 'given'"
            )
        if not scene.has_frames:
            raise InputError(
                f"{scene.root}: segmentation {method!r} needs colour frames (videos/ or images/)"
            )
    return method


class Segmenter:
    """Silhouettes of a scene's frames, background models built once per camera.

    Parameters
    ----------
    scene : recon.scene.Scene
    config : SegmentationConfig
    """

    def __init__(self, scene, config: SegmentationConfig):
        self.scene = scene
        self.config = config
        self.method = resolve_method(config, scene)
        self._models: dict[str, object] = {}
        self._refitted = False

    def _model(self, camera: str):
        if (self.method == "plate" and self.config.plate_refit_frames and not self._refitted
                and self.scene.n_frames >= _REFIT_MIN_SAMPLES):
            self._refitted = True
            self._refit()
        if camera not in self._models:
            plate = self.scene.background(camera)
            self._models[camera] = (
                PlateModel.from_frames(plate, min_std=self.config.min_std)
                if self.method == "plate"
                else Mog2Model(plate, self.config)
            )
        return self._models[camera]

    def _refit(self) -> None:
        """Every camera's plate refitted on the run's own frames (module doc)."""
        from mvtrack.recon.carve import carve
        from mvtrack.recon.config import CarvingConfig
        from mvtrack.recon.consistency import hull_footprint
        from mvtrack.recon.grid import VoxelGrid
        from mvtrack.recon.volume import volume_from_silhouettes

        scene, cams = self.scene, self.scene.cameras
        n = min(self.config.plate_refit_frames, scene.n_frames)
        ts = np.unique(np.linspace(0, scene.n_frames - 1, n).round().astype(int))
        if len(ts) < _REFIT_MIN_SAMPLES:
            return
        for c in cams:
            self._model(c.name)  # the plates themselves (self._refitted is already set)
        images = {c.name: np.stack([scene.frame(c.name, int(t)) for t in ts]) for c in cams}
        masks = {c.name: np.stack([self._mask(c.name, img) for img in images[c.name]]) for c in cams}
        # cast shadow is no sample of the plate: the subject's shadow moves over the floor, so a
        # pixel near its feet is shadowed in some sampled frames and lit in others, and the
        # median and MAD of that mixture shift the mean and widen the deviation (5-8x on the
        # horse from the videos) until the limb standing there in another frame passes as plate
        shadows = {c.name: np.stack([plate_foreground(img, self._models[c.name], self.config)[1]
                                     for img in images[c.name]]) for c in cams}
        if scene.volume is not None:
            lo, hi = (np.asarray(v, float) for v in scene.volume)
        else:
            floor = 0.0 if scene.meta.get("up") == "z" else None
            try:
                lo, hi = volume_from_silhouettes(cams, [masks[c.name] for c in cams], floor_z=floor)
            except (EmptyResultError, InputError):  # no common hull in the sampled frames: nothing to refit from
                return
        grid = VoxelGrid.from_volume(lo, hi, _REFIT_RESOLUTION)
        grow = _disk(_REFIT_MARGIN_PX)
        # the hull that tolerates misses in a quarter of the views (at most two): a part of the
        # subject the plate test missed in some views (camouflage) is not background either
        tolerated = min(2, len(cams) // 4)
        background = {c.name: np.zeros(masks[c.name].shape, bool) for c in cams}
        for i in range(len(ts)):
            occ = carve(cams, [masks[c.name][i] for c in cams], grid,
                        CarvingConfig(resolution=_REFIT_RESOLUTION, max_outside=tolerated))
            if not occ.any():
                continue  # no hull: this frame tells nothing about where the background is
            for c in cams:
                foot = cv2.dilate(hull_footprint(c, occ, grid).astype(np.uint8), grow) > 0
                background[c.name][i] = ~foot & ~shadows[c.name][i]
        for c in cams:
            self._models[c.name] = refit_plate(self._models[c.name], images[c.name], background[c.name])

    def mask(self, camera: str, t: int) -> np.ndarray:
        """(H, W) bool silhouette of ``camera`` at frame ``t``."""
        if self.method == "given":
            return self.scene.given_mask(camera, t)
        return self._mask(camera, self.scene.frame(camera, t))

    def mask_and_probability(self, camera: str, t: int, *, plate_check: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """The silhouette and the (H, W) float32 foreground probability of ``camera`` at frame
        ``t`` (``recon.foreground``, plate method; the other methods have no colour model and
        give the mask as 0/1), decoding the frame once. The probability is quantised to
        multiples of 1/255, as ``run/foreground/`` stores it, so a resumed frame reads back what
        a fresh one computes. With ``plate_check`` (``[carving] plate_check``) a view whose plate
        model fails the check on this frame (``recon.foreground.plate_check``) gives its mask as
        0/1 (``mask_probability_check`` has the check)."""
        m, p, check = self.mask_probability_check(camera, t)
        return m, (checked_probability(m, p, check) if plate_check else p)

    def mask_probability_check(self, camera: str, t: int):
        """``mask_and_probability`` without the check applied: the mask, the probability and
        the view's ``PlateCheck`` (None for the methods without a colour model)."""
        if self.method == "given":
            m = self.scene.given_mask(camera, t)
            return m, m.astype(np.float32), None
        image = self.scene.frame(camera, t)
        if self.method != "plate":
            m = self._mask(camera, image)
            return m, m.astype(np.float32), None
        m, cut = self._mask(camera, image, with_cut=True)
        p, check = foreground_probability(image, self._model(camera), m, self.config, check=True)
        # what the GrabCut refinement removed it decided is background (a lit fold of the
        # backdrop): the colours alone would call it foreground again
        p[cut] = 0.0
        return m, (np.rint(p * 255.0) / 255.0).astype(np.float32), check

    def _mask(self, camera: str, image: np.ndarray, *, with_cut: bool = False):
        """The mask (and with ``with_cut`` the pixels the refinement removed from the threshold's)."""
        model = self._model(camera)
        if self.method != "plate":
            return clean_mask(model.foreground(image), self.config)
        mask = clean_mask(plate_foreground(image, model, self.config)[0], self.config)
        if self.scene.is_video(camera):  # the codec's chroma bleed at the outline (module doc)
            mask = trim_outline(image, mask, model, self.config)
        cut = np.zeros_like(mask)
        if self.config.refine == "grabcut":
            core = plate_distance(image, model) > self.config.refine_core_factor * self.config.color_threshold
            refined = clean_mask(grabcut_refine(image, mask, core, self.config), self.config)
            cut, mask = mask & ~refined, refined
        return (mask, cut) if with_cut else mask
