"""Occupancy fusion (``recon.fusion``, ``carving.method = "probabilistic"``) on analytic shapes.

A sphere (radius 0.35 m) seen by 8 cameras on a ring at 320x240. One camera's binary mask misses
a disk covering a side of the sphere; what that camera's probabilities say there decides:
ambiguous (0.3, a camouflaged patch) -> the other seven outvote it and the fusion keeps the
sphere; confident background (0.0) -> it carves in both methods (the fusion is no k-of-n vote).
"""

import numpy as np
import pytest
from mvtrack.recon.config import CarvingConfig, MeshingConfig
from mvtrack.recon.fusion import FOREGROUND_WEIGHT, VIEW_WEIGHT, log_likelihood_ratio, rig_false_positive, veto_level
from mvtrack.recon.grid import VoxelGrid
from mvtrack.recon.hull import FrameReconstructor

from tests.recon.rigs import masks_of, ring, sphere

CENTRE, RADIUS = np.array([0.0, 0.0, 0.8]), 0.35


@pytest.fixture(scope="module")
def setup():
    cams = ring(8, 320, 240)
    v, f = sphere(center=tuple(CENTRE), radius=RADIUS)
    masks = masks_of(cams, v, f)
    grid = VoxelGrid.from_volume(CENTRE - 0.5, CENTRE + 0.5, 48)  # 21 mm voxels
    # cam00 misses a disk of radius 12 px around the point of the sphere 0.25 m to its side
    side = CENTRE + np.array([0.0, 0.25, 0.0])
    (u, vv), = cams[0].project(side[None])
    yy, xx = np.mgrid[0:240, 0:320]
    hole = ((xx - u) ** 2 + (yy - vv) ** 2 <= 12**2) & masks[0]
    return cams, masks, grid, hole, side


def _run(cams, masks, probs, grid, method, **priors):
    rec = FrameReconstructor(cams, grid, carving=CarvingConfig(resolution=48, method=method, **priors),
                             meshing=MeshingConfig(n_points=2000))
    return rec(masks, probabilities=probs).hull


def _depth_of_side(hull, side) -> float:
    """How far the hull reaches towards ``side`` along the ray from the centre (metres)."""
    d = (side - CENTRE) / np.linalg.norm(side - CENTRE)
    along = (hull.vertices - CENTRE) @ d
    off = np.linalg.norm((hull.vertices - CENTRE) - along[:, None] * d, axis=1)
    return float(along[off < 0.05].max())


def test_an_ambiguous_miss_in_one_view_is_kept_by_the_fusion_and_lost_by_the_exact_hull(setup):
    cams, masks, grid, hole, side = setup
    broken = [m.copy() for m in masks]
    broken[0] &= ~hole
    probs = [m.astype(np.float32) for m in broken]
    probs[0][hole] = 0.3  # the plate and the subject's colours both explain these pixels
    exact = _run(cams, broken, probs, grid, "exact")
    fused = _run(cams, broken, probs, grid, "probabilistic")
    truth = _run(cams, masks, None, grid, "exact")
    # the true hull reaches the sphere's side (0.35 m, within a voxel); the exact hull of the
    # broken masks is cut back by more than 3 voxels there, the fusion within one voxel of the truth
    assert _depth_of_side(truth, side) > RADIUS - grid.spacing
    assert _depth_of_side(exact, side) < _depth_of_side(truth, side) - 3 * grid.spacing
    assert abs(_depth_of_side(fused, side) - _depth_of_side(truth, side)) < grid.spacing
    # and nowhere fatter than the true hull: every fused vertex within a voxel of it
    r = np.linalg.norm(fused.vertices - CENTRE, axis=1)
    assert r.max() < np.linalg.norm(truth.vertices - CENTRE, axis=1).max() + grid.spacing


def test_a_confident_background_vote_carves_in_both_methods(setup):
    cams, masks, grid, hole, side = setup
    broken = [m.copy() for m in masks]
    broken[0] &= ~hole
    probs = [m.astype(np.float32) for m in broken]  # 0 in the hole: the plate, certainly
    exact = _run(cams, broken, probs, grid, "exact")
    fused = _run(cams, broken, probs, grid, "probabilistic")
    assert np.array_equal(exact.occupancy, fused.occupancy)
    assert np.array_equal(exact.vertices, fused.vertices)


def test_without_ambiguous_pixels_the_fusion_is_the_exact_hull(setup):
    cams, masks, grid, _, _ = setup
    probs = [np.where(m, 0.97, 0.002).astype(np.float32) for m in masks]
    exact = _run(cams, masks, probs, grid, "exact")
    fused = _run(cams, masks, probs, grid, "probabilistic")
    assert np.array_equal(exact.vertices, fused.vertices) and np.array_equal(exact.faces, fused.faces)


@pytest.mark.parametrize("priors", [{"false_negative": 0.05}, {"false_positive": 0.25}])
def test_weaker_priors_make_one_view_unable_to_carve(setup, priors):
    """false_negative 0.05 (a background vote weighs less) or false_positive 0.25 (foreground votes
    weigh more): seven views outvote a confident background pixel, the hull grows where only
    one view carved (the k-of-n behaviour the defaults avoid)."""
    cams, masks, grid, _, _ = setup
    probs = [np.where(m, 1.0, 0.0).astype(np.float32) for m in masks]
    default = _run(cams, masks, probs, grid, "probabilistic")
    weak = _run(cams, masks, probs, grid, "probabilistic", **priors)
    assert weak.occupancy.sum() > 1.05 * default.occupancy.sum()


def test_veto_level_is_where_one_view_outweighs_all_others():
    for n, fn, fp in ((8, 1e-4, 0.5), (4, 0.01, 0.6), (13, 1e-4, 0.5)):
        p = veto_level(n, false_negative=fn, false_positive=fp)
        one = log_likelihood_ratio(1.0, false_negative=fn, false_positive=fp)
        assert log_likelihood_ratio(p, false_negative=fn, false_positive=fp) == pytest.approx(-(n - 1) * one)
    # 8 views at the defaults: below 0.4% a pixel carves whatever the other seven say
    assert 0.003 < veto_level(8, false_negative=1e-4, false_positive=0.5) < 0.004
    # at 0.5 for every rig, from 14 views on not even a certain background pixel outweighs all
    # the others; with the per-rig prior (the default) a view of certain background vetoes on any rig
    assert veto_level(14, false_negative=1e-4, false_positive=0.5) == 0.0
    # the default prior: one view's certain foreground weighs at most log 2 (fp = 0.5) and all
    # the others' together at most 7 log 2, so on 4 views a pixel below 1/16 vetoes, on 16 below 0.2%
    for n in (2, 3, 4, 6, 8, 9, 16, 32):
        fp = rig_false_positive(n, false_negative=1e-4)
        one = log_likelihood_ratio(1.0, false_negative=1e-4, false_positive=fp)
        assert one <= VIEW_WEIGHT + 1e-9 and (n - 1) * one <= FOREGROUND_WEIGHT + 1e-9
        assert one == pytest.approx(VIEW_WEIGHT) or (n - 1) * one == pytest.approx(FOREGROUND_WEIGHT)
        level = veto_level(n, false_negative=1e-4, false_positive=fp)
        assert level == pytest.approx(2.0**-n - 1e-4, rel=0.01) if n <= 8 else 0.001 < level < 0.004
    assert rig_false_positive(8, false_negative=1e-4) == pytest.approx(0.5, abs=1e-4)


def test_carving_config_validates_the_method_and_priors():
    with pytest.raises(ValueError, match="method"):
        CarvingConfig(method="bayes")
    with pytest.raises(ValueError, match="false_negative"):
        CarvingConfig(false_negative=0.0)
    with pytest.raises(ValueError, match="false_negative < 1 - false_positive"):
        CarvingConfig(false_negative=0.6, false_positive=0.5)


def _ring_outside(mask, width_px):
    """The pixels within ``width_px`` outside ``mask`` (exact Euclidean distance)."""
    import cv2

    d = cv2.distanceTransform((~mask).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return ~mask & (d <= width_px)


@pytest.mark.parametrize("width_px", [3.0, 6.0])
def test_a_band_of_confident_false_foreground_around_every_outline_is_not_kept(setup, width_px):
    """The codec's smear of a moving outline in mp4 videos: every view reads p = 0.98 in a band
    of 3 or 6 px outside its binary mask (a voxel, 21 mm at 3 m, is 2.3 px here). No view vetoes
    the shell of voxels that project into the bands, so the probabilities alone keep it (the
    control: log-odds > 0 on over 90% of it, and it is over 5% of the hull's volume; without the
    1-of-n bound the fused hull's silhouette took 15.0% / 31.8% of extra area, the whole band,
    scratch at 3dd7a4e). The bound carves every voxel outside two or more binary masks; what is
    left is the 1-of-n hull's own sliver beyond the exact hull at the polygonal hull's corners
    (3.9% of the silhouette area here, whatever the band) plus the repair's footprint of a
    voxel's image size around it (measured 1.7-1.9 points): the fused hull's silhouette exceeds
    the exact hull's by at most the 1-of-n hull's excess + 3% of the area in every view, under
    half the band's area."""
    from mvtrack.recon.carve import carve
    from mvtrack.recon.fusion import occupancy_log_odds
    from mvtrack.recon.raster import silhouette

    cams, masks, grid, _, _ = setup
    bands = [_ring_outside(m, width_px) for m in masks]
    probs = [np.where(m, 1.0, np.where(b, 0.98, 0.0)).astype(np.float32) for m, b in zip(masks, bands, strict=True)]
    hull0 = carve(cams, masks, grid, CarvingConfig(resolution=48))
    shell = carve(cams, [m | b for m, b in zip(masks, bands, strict=True)], grid, CarvingConfig(resolution=48)) & ~hull0
    assert shell.sum() > 0.05 * hull0.sum()
    fp = rig_false_positive(len(cams), false_negative=1e-4)
    odds = occupancy_log_odds(cams, probs, grid, np.argwhere(shell), false_negative=1e-4, false_positive=fp)
    assert np.mean(odds > 0) > 0.9
    exact = _run(cams, masks, probs, grid, "exact")
    k1 = _run(cams, masks, probs, grid, "exact", max_outside=1)
    fused = _run(cams, masks, probs, grid, "probabilistic")
    for cam, m, b in zip(cams, masks, bands, strict=True):
        r_exact = silhouette(cam, exact.vertices, exact.faces)
        excess_k1 = (silhouette(cam, k1.vertices, k1.faces) & ~r_exact).sum()
        excess = (silhouette(cam, fused.vertices, fused.faces) & ~r_exact).sum()
        assert excess <= excess_k1 + 0.03 * m.sum()
        assert excess < 0.5 * b.sum()  # the band itself is 15% / 32% of the area


def test_one_views_miss_is_repaired_and_the_same_miss_in_two_views_is_not(setup):
    """The same ambiguous disk (p = 0.3) punched into cam00's mask, then also into cam01's (45°
    apart, both see the sphere's side there). Of the true hull's voxels that project into both
    disks, the occupancy posterior keeps at least 90% when one view misses them (the other
    seven outvote it) and none when two do: outside two binary masks a voxel is carved. (The
    meshed hull is the exact hull of the repaired masks, and each view's repair covers its disk
    through the voxels in front of and behind these, which only that view misses: it keeps
    most of them again, 97% here; docs/recon.md.)"""
    from mvtrack.recon.carve import carve
    from mvtrack.recon.fusion import _pixels, repaired_masks

    cams, masks, grid, hole0, side = setup
    (u, vv), = cams[1].project(side[None])
    yy, xx = np.mgrid[0:240, 0:320]
    hole1 = ((xx - u) ** 2 + (yy - vv) ** 2 <= 12**2) & masks[1]
    truth = carve(cams, masks, grid, CarvingConfig(resolution=48))
    ijk = np.argwhere(truth)
    xyz = tuple(grid.origin[a] + grid.spacing * ijk[:, a] for a in range(3))
    in_both = hole0.ravel()[_pixels(cams[0], xyz)] & hole1.ravel()[_pixels(cams[1], xyz)]
    assert in_both.sum() > 20  # voxels: the region the test is about
    kept = {}
    for label, holes in (("one", {0: hole0}), ("two", {0: hole0, 1: hole1})):
        broken = [m & ~holes[c] if c in holes else m.copy() for c, m in enumerate(masks)]
        probs = [np.where(holes[c], 0.3, b).astype(np.float32) if c in holes else b.astype(np.float32)
                 for c, b in enumerate(broken)]
        occupied = repaired_masks(cams, broken, probs, grid, CarvingConfig(resolution=48, method="probabilistic"))[1]
        kept[label] = occupied[tuple(ijk[in_both].T)].mean()
    assert kept["one"] >= 0.9
    assert kept["two"] == 0.0


@pytest.fixture(scope="module")
def four_views():
    cams = ring(4, 320, 240)
    v, f = sphere(center=tuple(CENTRE), radius=RADIUS)
    return cams, masks_of(cams, v, f), VoxelGrid.from_volume(CENTRE - 0.5, CENTRE + 0.5, 48)


def test_on_four_views_weak_ambiguity_around_the_outline_is_not_kept_and_a_camouflaged_miss_is(four_views):
    """Four views, the real studio's failure: every view reads p = 0.03 (the backdrop near the
    outline, ambiguous but mostly plate) in a 6 px band outside its mask. A view's certain
    foreground weighs at most log 2 whatever the rig's size (``rig_false_positive``), so three
    views (3 log 2) cannot outvote a pixel below 1/16: the fused silhouette exceeds the exact
    hull's by at most 0.5% of the area in every view (measured 0). The control, the former prior
    (fp = 0.20 on 4 views: the three others weigh 7 log 2, a pixel above 0.6% is outvoted), takes
    15% of extra area in every view (the band is 32%; asserted > 10%). An ambiguous miss (p = 0.3,
    a camouflaged patch: a disk of 12 px on the sphere's side in cam00) is still repaired: the
    fused hull reaches within one voxel of the true hull there, the exact hull of the broken masks
    is cut back by more."""
    from mvtrack.recon.raster import silhouette

    cams, masks, grid = four_views
    bands = [_ring_outside(m, 6.0) for m in masks]
    probs = [np.where(m, 1.0, np.where(b, 0.03, 0.0)).astype(np.float32) for m, b in zip(masks, bands, strict=True)]
    exact = _run(cams, masks, probs, grid, "exact")
    fused = _run(cams, masks, probs, grid, "probabilistic")
    former = _run(cams, masks, probs, grid, "probabilistic", false_positive=0.2)
    excess, excess_former = [], []
    for cam, m in zip(cams, masks, strict=True):
        r_exact = silhouette(cam, exact.vertices, exact.faces)
        excess.append((silhouette(cam, fused.vertices, fused.faces) & ~r_exact).sum() / m.sum())
        excess_former.append((silhouette(cam, former.vertices, former.faces) & ~r_exact).sum() / m.sum())
    assert max(excess) <= 0.005
    assert min(excess_former) > 0.10

    side = CENTRE + np.array([0.0, 0.25, 0.0])
    (u, vv), = cams[0].project(side[None])
    yy, xx = np.mgrid[0:240, 0:320]
    hole = ((xx - u) ** 2 + (yy - vv) ** 2 <= 12**2) & masks[0]
    broken = [m.copy() for m in masks]
    broken[0] &= ~hole
    probs = [b.astype(np.float32) for b in broken]
    probs[0][hole] = 0.3
    truth = _run(cams, masks, None, grid, "exact")
    cut = _run(cams, broken, probs, grid, "exact")
    fused = _run(cams, broken, probs, grid, "probabilistic")
    assert _depth_of_side(cut, side) < _depth_of_side(truth, side) - grid.spacing
    assert abs(_depth_of_side(fused, side) - _depth_of_side(truth, side)) < grid.spacing
