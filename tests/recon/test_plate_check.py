"""The plate check (``recon.foreground.plate_check``, ``[carving] plate_check``) on a sphere.

A sphere (radius 0.35 m) seen by 8 cameras on a ring at 320x240, rendered red over a plate that is
blue-grey on the left of cam00's image and mustard on the right (the other views: all blue-grey),
with noise of 3 grey levels against a plate model from 8 noisy plate frames. A horizontal band of
the sphere (world z within 6 cm of its centre's) is mustard: over the blue plate it is confident
foreground and teaches the subject's colour model; in cam00, where it passes over the mustard
plate, the threshold misses it (a camouflaged patch that one view misses, seven see).

*Codec-like smear*: the subject's colour bleeds into the plate around the outline, by
``0.3 exp(-d / 5 px)`` at ``d`` px off the true silhouette (the mp4 dancer's band: the plate's
chi-square 99.8% point exceeded by a third of the background pixels 3-6 px off the mask).
"""

import numpy as np
import pytest
from mvtrack.recon.config import CarvingConfig, MeshingConfig, SegmentationConfig
from mvtrack.recon.foreground import PlateCheck, check_limit, checked_probability, foreground_probability, plate_check
from mvtrack.recon.grid import VoxelGrid
from mvtrack.recon.hull import FrameReconstructor
from mvtrack.recon.segment import PlateModel, clean_mask, plate_foreground

from tests.recon.rigs import masks_of, ring, sphere

CENTRE, RADIUS = np.array([0.0, 0.0, 0.8]), 0.35
W, H = 320, 240
BLUE, MUSTARD, RED = np.array([90, 100, 140]), np.array([200, 165, 60]), np.array([190, 50, 45])
NOISE = 3.0


def _surface_z(cam, mask):
    """World z of the sphere's point each mask pixel sees (ray-sphere intersection), NaN elsewhere."""
    vv, uu = np.nonzero(mask)
    rays = np.linalg.inv(cam.K) @ np.stack([uu, vv, np.ones_like(uu)]).astype(float)
    d = (cam.R.T @ rays).T
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o = -cam.R.T @ cam.t
    oc = o - CENTRE
    b = d @ oc
    disc = np.maximum(b**2 - (oc @ oc - RADIUS**2), 0.0)
    t = -b - np.sqrt(disc)
    z = np.full(mask.shape, np.nan)
    z[vv, uu] = o[2] + t * d[:, 2]
    return z


def _render(cam, mask, index, rng, *, smear):
    import cv2

    plate = np.empty((H, W, 3))
    plate[:] = BLUE
    if index == 0:
        plate[:, W // 2 + 10:] = MUSTARD  # the sphere's right part in cam00 lies over mustard
    z = _surface_z(cam, mask)
    img = plate.copy()
    img[mask] = RED
    img[mask & (np.abs(z - CENTRE[2]) < 0.06)] = MUSTARD
    if smear:
        d = cv2.distanceTransform((~mask).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        w = np.where(mask, 0.0, 0.3 * np.exp(-d / 5.0))[..., None]
        img = (1 - w) * img + w * RED
    frame = np.clip(img + rng.normal(0, NOISE, img.shape), 0, 255).astype(np.uint8)
    plates = np.clip(plate[None] + rng.normal(0, NOISE, (8, H, W, 3)), 0, 255).astype(np.uint8)
    return frame, PlateModel.from_frames(plates)


@pytest.fixture(scope="module")
def rig():
    cams = ring(8, W, H)
    v, f = sphere(center=tuple(CENTRE), radius=RADIUS)
    truth = masks_of(cams, v, f)
    grid = VoxelGrid.from_volume(CENTRE - 0.5, CENTRE + 0.5, 48)  # 21 mm voxels
    return cams, truth, grid


def _segment(rig, smeared):
    """Masks, raw probabilities and checks of every view (``smeared``: the views with smear)."""
    cams, truth, _ = rig
    cfg = SegmentationConfig()
    rng = np.random.default_rng(0)
    out = []
    for i, (cam, m) in enumerate(zip(cams, truth, strict=True)):
        frame, model = _render(cam, m, i, rng, smear=i in smeared)
        mask = clean_mask(plate_foreground(frame, model, cfg)[0], cfg)
        p, check = foreground_probability(frame, model, mask, cfg, check=True)
        out.append((mask, p, check))
    return out


def _hull(rig, masks, probs, method):
    cams, _, grid = rig
    rec = FrameReconstructor(cams, grid, carving=CarvingConfig(resolution=48, method=method),
                             meshing=MeshingConfig(n_points=2000))
    return rec(masks, probabilities=probs).hull


def test_sign_test_level_on_the_model_itself():
    """Band pixels drawn from the model (uniform tail probabilities): the test rejects at about its
    nominal one-sided 0.1% (here: at most 1% of 2000 bands of 2000 pixels); its limit shrinks
    as 1/sqrt(n) towards 1/2."""
    rng = np.random.default_rng(3)
    rejected = sum(not plate_check(rng.uniform(size=2000), np.ones(2000, bool)).trusted for _ in range(2000))
    assert rejected <= 20
    assert check_limit(10_000) == pytest.approx(0.5 + 3.09 * 0.5 / 100)
    # the subject's misses in the band (unexplained: tail ~ 0) on an exactly calibrated model
    # (uniform tails, as quantiles): a share eps of misses moves the band's share below 1/2 to
    # (1 + eps) / 2, so the test tolerates eps up to 3.09 / sqrt(n) (4.4% of 5000 pixels) and
    # rejects more; a bulk shift of the band (every tail mapped into [0.2, 0.7]) is rejected
    n = 5000
    for eps, trusted in ((0.03, True), (0.06, False)):
        k = int(eps * n)
        tail = np.concatenate([(np.arange(n - k) + 0.5) / (n - k), np.full(k, 1e-6)])
        assert plate_check(tail, np.ones(n, bool)).trusted is trusted
    assert not plate_check(0.2 + 0.5 * (np.arange(n) + 0.5) / n, np.ones(n, bool)).trusted
    assert not plate_check(np.ones(100), np.ones(100, bool)).trusted  # too small a band to check


def test_clean_views_are_trusted_and_smeared_ones_are_not(rig):
    clean = _segment(rig, smeared=())
    smeared = _segment(rig, smeared=range(8))
    for mask, p, check in clean:
        assert isinstance(check, PlateCheck) and check.trusted and check.pixels > 2000
        assert check.share < 0.55  # the plate's own noise: about half of the band below 1/2
        assert checked_probability(mask, p, check) is p
    for mask, p, check in smeared:
        assert not check.trusted and check.share > 0.7
        fused = checked_probability(mask, p, check)
        assert fused.dtype == np.float32 and np.array_equal(fused, mask.astype(np.float32))
    # cam00's miss is in its band: the test still trusts it (its share is no larger than the others')
    assert clean[0][2].share < max(c[2].share for c in clean[1:]) + 0.05


def test_a_trusted_views_miss_is_repaired_and_a_smeared_views_is_not(rig):
    """cam00 misses the band over the mustard plate. Trusted (no smear): the seven others outvote
    its ambiguous pixels and the fused hull's image in cam00 covers at least 80% of the missed
    pixels, the exact hull's at most 20%; in no view does it exceed the true silhouette by more
    than the true masks' own hull does plus a voxel's image (2.3 px here). Every view smeared: no
    view is trusted and the fused hull is the exact hull, voxel for voxel (the mp4 case: fall back
    to the exact hull)."""
    import cv2
    from mvtrack.recon.raster import silhouette

    cams, truth, grid = rig
    clean = _segment(rig, smeared=())
    masks = [m for m, _, _ in clean]
    miss = truth[0] & ~masks[0]
    assert miss.sum() > 0.03 * truth[0].sum()  # the miss: >3% of cam00's silhouette
    exact = _hull(rig, masks, None, "exact")
    fused = _hull(rig, masks, [checked_probability(*t) for t in clean], "probabilistic")
    covered = lambda h: (silhouette(cams[0], h.vertices, h.faces) & miss).sum() / miss.sum()  # noqa: E731
    assert covered(exact) < 0.2
    assert covered(fused) > 0.8
    ref = _hull(rig, truth, None, "exact")
    for cam, m in zip(cams, truth, strict=True):
        d = cv2.distanceTransform((~m).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        own = d[silhouette(cam, ref.vertices, ref.faces)].max()  # the true masks' hull: the meshing's own
        assert d[silhouette(cam, fused.vertices, fused.faces)].max() <= own + 2.3

    smeared = _segment(rig, smeared=range(8))
    masks = [m for m, _, _ in smeared]
    exact = _hull(rig, masks, None, "exact")
    fused = _hull(rig, masks, [checked_probability(*t) for t in smeared], "probabilistic")
    unchecked = _hull(rig, masks, [p for _, p, _ in smeared], "probabilistic")
    assert np.array_equal(fused.occupancy, exact.occupancy) and np.array_equal(fused.vertices, exact.vertices)
    # the control: without the check the smear's confident band is fused and the hull grows
    assert unchecked.occupancy.sum() > exact.occupancy.sum()
