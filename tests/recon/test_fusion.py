"""Occupancy fusion (``recon.fusion``, ``carving.method = "probabilistic"``) on analytic shapes.

A sphere (radius 0.35 m) seen by 8 cameras on a ring at 320x240. One camera's binary mask misses
a disk covering a side of the sphere; what that camera's probabilities say there decides:
ambiguous (0.3, a camouflaged patch) -> the other seven outvote it and the fusion keeps the
sphere; confident background (0.0) -> it carves in both methods (the fusion is no k-of-n vote).
"""

import numpy as np
import pytest
from mvtrack.recon.config import CarvingConfig, MeshingConfig
from mvtrack.recon.fusion import FOREGROUND_WEIGHT, log_likelihood_ratio, rig_false_positive, veto_level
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
    for n in (4, 8, 16, 32):
        fp = rig_false_positive(n, false_negative=1e-4)
        assert (n - 1) * log_likelihood_ratio(1.0, false_negative=1e-4, false_positive=fp) == pytest.approx(
            FOREGROUND_WEIGHT)
        assert 0.001 < veto_level(n, false_negative=1e-4, false_positive=fp) < 0.007  # 0.6% to 0.1%
    assert rig_false_positive(8, false_negative=1e-4) == pytest.approx(0.5, abs=1e-4)


def test_carving_config_validates_the_method_and_priors():
    with pytest.raises(ValueError, match="method"):
        CarvingConfig(method="bayes")
    with pytest.raises(ValueError, match="false_negative"):
        CarvingConfig(false_negative=0.0)
    with pytest.raises(ValueError, match="false_negative < 1 - false_positive"):
        CarvingConfig(false_negative=0.6, false_positive=0.5)
