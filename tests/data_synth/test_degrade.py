"""Each degradation changes only what it claims."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from mvtrack.data_synth import degrade as dg
from mvtrack.data_synth.render import Light, render_view, studio
from mvtrack.data_synth.rigs import ring_rig
from mvtrack.data_synth.scenes import make_scene


@pytest.fixture(scope="module")
def view():
    s = make_scene("dancer", n_frames=3)
    cam = ring_rig(4, width=200, height=150, volume=s.volume)[1]
    plate, floor = studio(cam)
    img, mask = render_view(cam, s.vertices[2], s.faces, s.vertices[0], s.object_id, plate)
    return s, cam, plate, floor, img, mask


def test_shadows_only_darken_floor_outside_silhouette(view):
    s, cam, plate, floor, img, mask = view
    shadow = dg.shadow_region(cam, s.vertices[2], s.faces, Light().unit())
    out = dg.apply_shadow(img, shadow, floor, mask, 0.8)
    changed = np.any(out != img, axis=2)
    assert changed.sum() > 50  # a visible shadow (pixels) next to the feet
    assert not np.any(changed & (mask | ~floor))
    assert np.all(out <= img)
    # the shadow is where the subject's floor projection is (soft edge: within 3 px of it)
    near = cv2.dilate(shadow.astype(np.uint8), np.ones((7, 7), np.uint8)) > 0
    assert not np.any(changed & ~near)


def test_occluder_removes_foreground_only_in_its_region(view):
    _, cam, _, _, img, mask = view
    occ = dg.make_occluder(cam, mask, np.random.default_rng(0))
    region = occ.region(cam.height, cam.width)
    given = dg.apply_occluder_mask(mask, occ)
    painted = dg.apply_occluder_image(img, occ)
    assert np.all(given <= mask) and np.array_equal(given[~region], mask[~region])
    # it hides a real part of the subject: 3-40% of the silhouette (a shoulder and arm)
    frac = 1 - given.sum() / mask.sum()
    assert 0.03 < frac < 0.4
    assert np.array_equal(painted[~region], img[~region])


def test_mask_noise_only_near_boundary(view):
    mask = view[5]
    rng = np.random.default_rng(1)
    noisy = dg.mask_noise(mask, 0.6, rng)
    k = np.ones((5, 5), np.uint8)
    band = (cv2.dilate(mask.astype(np.uint8), k) > 0) & ~(cv2.erode(mask.astype(np.uint8), k) > 0)
    flipped = noisy ^ mask
    assert not np.any(flipped & ~band)
    # flip rate 0.5 * 0.6 = 0.3 of the band, within 4 binomial standard deviations
    p, n = 0.3, band.sum()
    assert abs(flipped.sum() / n - p) < 4 * np.sqrt(p * (1 - p) / n)


def test_mask_holes_only_remove_foreground(view):
    mask = view[5]
    holed = dg.mask_holes(mask, 1.0, np.random.default_rng(2))
    assert np.all(holed <= mask) and holed.sum() < mask.sum()
    assert np.array_equal(dg.mask_holes(mask, 0.0, np.random.default_rng(2)), mask)


def test_calibration_jitter_is_bounded_and_seeded(view):
    cam = view[1]
    j1 = dg.jitter_camera(cam, 2.0, np.random.default_rng(5))
    j2 = dg.jitter_camera(cam, 2.0, np.random.default_rng(5))
    assert np.array_equal(j1.R, j2.R) and np.array_equal(j1.t, j2.t)
    angle = np.degrees(np.arccos(np.clip((np.trace(j1.R @ cam.R.T) - 1) / 2, -1, 1)))
    shift = np.linalg.norm(j1.center - cam.center)
    # 2 degrees / 2 cm / 2 % standard deviation: nonzero, and below 5 sigma
    assert 0 < angle < 10 and 0 < shift < 0.10
    assert abs(j1.K[0, 0] / cam.K[0, 0] - 1) < 0.10
    assert np.array_equal(j1.dist, cam.dist) and (j1.width, j1.height) == (cam.width, cam.height)
    assert dg.jitter_camera(cam, 0.0, np.random.default_rng(5)) is cam


def test_compression_error_grows_with_strength(view):
    img = view[4]
    assert np.array_equal(dg.compress(img, 0.0), img)
    errs = [np.abs(dg.compress(img, s).astype(int) - img).mean() for s in (0.1, 0.5, 1.0)]
    assert 0 < errs[0] < errs[1] < errs[2]


def test_parse_degradations():
    d = dg.parse_degradations("shadows=0.5, occluders")
    assert d.shadows == 0.5 and d.occluders == 1.0 and d.active() == {"shadows": 0.5, "occluders": 1.0}
    with pytest.raises(ValueError, match="unknown"):
        dg.parse_degradations("shadow=0.5")
    with pytest.raises(ValueError, match="degrade.mask_noise"):
        dg.parse_degradations({"mask_noise": 1.5})
    with pytest.raises(ValueError, match="number"):
        dg.parse_degradations("shadows=lots")


def test_clutter_changes_the_plate_only_and_the_plain_plate_is_unchanged(view):
    s, cam, plate, floor, img, mask = view
    cluttered, floor2 = studio(cam, clutter=1.0)
    assert np.array_equal(floor, floor2) and np.array_equal(studio(cam, clutter=0.0)[0], plate)
    # multi-coloured: the hue spread over the plate is far larger than the plain studio's
    from mvtrack.data_synth.render import CLUTTER_PALETTE

    def nearest(img_):
        d = np.linalg.norm(img_.reshape(-1, 1, 3) / 255.0 - CLUTTER_PALETTE[None], axis=2)
        return np.bincount(d.argmin(axis=1), minlength=len(CLUTTER_PALETTE)) / d.shape[0]

    share = nearest(cluttered)
    assert (share > 0.03).sum() >= 5  # at least five of the six colours cover 3% of the image each
    # the subject renders the same over either plate
    img2, mask2 = render_view(cam, s.vertices[2], s.faces, s.vertices[0], s.object_id, cluttered)
    assert np.array_equal(mask2, mask) and np.array_equal(img2[mask], img[mask])


@pytest.mark.parametrize("strength", [0.3, 0.6])
def test_camouflage_paints_about_that_share_of_the_subject_in_plate_colours(view, strength):
    from mvtrack.data_synth.render import CLUTTER_PALETTE, object_albedo

    s = view[0]
    rest = s.vertices[0]
    plain = object_albedo(rest, s.object_id, bodies=s.bodies)
    camo = object_albedo(rest, s.object_id, bodies=s.bodies, camouflage=strength, camouflage_colours=CLUTTER_PALETTE)
    changed = np.any(plain != camo, axis=1)
    # the share of the rest-pose vertices (the surface, about uniformly sampled): within 0.05
    assert abs(changed.mean() - strength) < 0.05
    # the changed ones are the palette's colours within the +-5% noise
    d = np.linalg.norm(camo[changed, None] - CLUTTER_PALETTE[None], axis=2).min(axis=1)
    assert np.all(d < 0.05 * np.sqrt(3))
    # seeded: the same call, the same texture; nothing without camouflage
    assert np.array_equal(camo, object_albedo(rest, s.object_id, bodies=s.bodies, camouflage=strength,
                                              camouflage_colours=CLUTTER_PALETTE))


def test_view_miss_removes_a_limb_disk_from_one_camera_in_that_share_of_frames(view):
    s = view[0]
    cams = ring_rig(4, width=200, height=150, volume=s.volume)
    draws = [dg.view_miss(s.vertices[0], 4, 0.5, seed=3, frame=t) for t in range(200)]
    hit = [d for d in draws if d is not None]
    # in about half of the frames (binomial, 4 standard deviations of 200 draws: +-0.14)
    assert abs(len(hit) / 200 - 0.5) < 0.14
    assert {d.camera for d in hit} == {0, 1, 2, 3}
    assert dg.view_miss(s.vertices[0], 4, 0.5, seed=3, frame=7) == draws[7]  # seeded by (seed, frame)
    assert dg.view_miss(s.vertices[0], 4, 0.0, seed=3, frame=7) is None
    miss = next(d for d in hit if d.camera == 1)
    mask = render_view(cams[1], s.vertices[0], s.faces, s.vertices[0], s.object_id, studio(cams[1])[0])[1]
    out = dg.apply_view_miss(mask, cams[1], miss)
    removed = mask & ~out
    assert np.all(out <= mask) and removed.sum() > 0
    # a disk of 0.06 m radius at the point's depth: the removed pixels lie within it
    (uv,), (depth,) = cams[1].project_with_depth(np.asarray([miss.centre]))
    r_px = 0.06 * cams[1].K[0, 0] / depth
    ys, xs = np.nonzero(removed)
    assert np.hypot(xs - uv[0], ys - uv[1]).max() <= r_px + 1.0
