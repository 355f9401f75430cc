import cv2
import numpy as np
import pytest
from mvtrack.checks import MvtrackError
from mvtrack.recon.carve import VoxelLUT, carve, carve_full, carve_octree, distortion_limit, project_points
from mvtrack.recon.config import CarvingConfig
from mvtrack.recon.grid import VoxelGrid, volume_from_cameras
from mvtrack.recon.mesh import dilate_silhouettes

from tests.recon.rigs import masks_of, ring, sphere


def _random_scene(seed):
    """Jittered ring (lens distortion on odd seeds) and random blob masks; a volume larger than
    what every camera sees, so the 'unseen voxels are not carved' rule is exercised."""
    rng = np.random.default_rng(seed)
    dist = np.array([-0.25, 0.06, 0.002, -0.001, 0.01]) if seed % 2 else None
    cams = ring(6, 120, 90, jitter=0.25, seed=seed, dist=dist, fov_deg=40)
    masks = []
    for c in cams:
        m = np.zeros((c.height, c.width), np.uint8)
        for _ in range(int(rng.integers(3, 9))):
            centre = (int(rng.integers(0, c.width)), int(rng.integers(0, c.height)))
            cv2.circle(m, centre, int(rng.integers(4, 40)), 255, -1)
        masks.append(m > 0)
    grid = VoxelGrid.from_volume([-1.5, -1.2, -0.3], [1.4, 1.3, 2.0], 37 + 3 * seed)
    return cams, masks, grid


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize("max_outside,min_views", [(0, 1), (1, 2), (2, 4)])
def test_octree_and_lookup_table_equal_full_grid_voxel_for_voxel(seed, max_outside, min_views):
    cams, masks, grid = _random_scene(seed)
    full = carve_full(cams, masks, grid, max_outside=max_outside, min_views=min_views)
    assert 0 < full.sum() < full.size  # a non-trivial hull, or the comparison proves nothing
    for levels in (2, 3):
        octree = carve_octree(cams, masks, grid, max_outside=max_outside, min_views=min_views, levels=levels)
        assert np.array_equal(octree, full)
    lut = VoxelLUT(cams, grid).carve(masks, max_outside=max_outside, min_views=min_views)
    assert np.array_equal(lut, full)


def test_projection_matches_camera_model():
    cams, _, grid = _random_scene(1)
    pts = np.random.default_rng(0).uniform(-1, 2, size=(500, 3))
    for cam in cams:
        u, v, z = project_points(cam, *pts.T)
        uv, depth = cam.project_with_depth(pts)
        front = depth > 0
        # same formula evaluated elementwise instead of by matrix product: rounding-level agreement
        assert np.allclose(np.stack([u, v], 1)[front], uv[front], atol=1e-9)
        assert np.allclose(z, depth, atol=1e-12)


def test_voxels_outside_an_image_are_not_carved_by_it():
    cams = ring(4, 160, 120)
    v, f = sphere(radius=0.3)
    masks = masks_of(cams, v, f)
    grid = VoxelGrid.from_volume([-0.5, -0.5, 0.3], [0.5, 0.5, 1.3], 32)
    base = carve_full(cams, masks, grid, min_views=1)
    # a fifth camera that sees only a corner of the volume and whose mask is all background
    narrow = cams[0].replace(name="narrow", K=np.array([[2000.0, 0, -300], [0, 2000.0, 60], [0, 0, 1]]))
    empty = np.zeros((narrow.height, narrow.width), bool)
    with_narrow = carve_full(cams + [narrow], masks + [empty], grid, min_views=1)
    ijk = np.argwhere(np.ones(grid.shape, bool))
    uv, z = narrow.project_with_depth(grid.world_from_voxel(ijk))
    seen = (z > 0) & narrow.in_image(uv)
    seen = seen.reshape(grid.shape)
    assert 0 < seen.sum() < seen.size
    assert np.array_equal(with_narrow, base & ~seen)  # carves exactly what it sees, nothing else


def test_hull_contains_the_object_and_is_close_to_it():
    cams = ring(8, 160, 120)
    v, f = sphere(radius=0.4)
    masks = masks_of(cams, v, f)
    grid = VoxelGrid.from_volume([-0.6, -0.6, 0.2], [0.6, 0.6, 1.4], 40)
    occ = carve(cams, masks, grid, CarvingConfig(resolution=40))
    centres = grid.world_from_voxel(np.argwhere(np.ones(grid.shape, bool))).reshape(*grid.shape, 3)
    r = np.linalg.norm(centres - [0, 0, 0.8], axis=-1)
    # every voxel centre well inside the sphere projects inside every silhouette; half a voxel
    # diagonal plus one pixel's footprint (about 5 mm at 3 m with f = 129 px) covers rounding
    margin = 0.5 * np.sqrt(3) * grid.spacing + 3.0 / 129
    assert occ[r < 0.4 - margin].all()
    # 8 ring cameras: the hull exceeds the sphere by the gaps between the cones, but not by 25%
    assert 0.0 < occ.sum() * grid.spacing**3 / (4 / 3 * np.pi * 0.4**3) - 1 < 0.25


def test_memory_estimate_refuses_before_allocating():
    cams = ring(8, 64, 48)
    masks = [np.ones((48, 64), bool)] * 8
    grid = VoxelGrid.from_volume([0, 0, 0], [1, 1, 1], 4096)  # 6.9e10 voxels
    with pytest.raises(MvtrackError, match=r"GiB.*budget of 4\.00 GiB"):
        carve(cams, masks, grid, CarvingConfig(resolution=4096))
    with pytest.raises(MvtrackError, match="GiB"):
        carve(
            cams,
            masks,
            VoxelGrid.from_volume([0, 0, 0], [1, 1, 1], 256),
            CarvingConfig(lookup_table=True, max_memory_gb=0.25),
        )


def test_volume_from_cameras_is_the_common_view_above_the_floor():
    cams = ring(8, 160, 120, radius=3.0, z=1.5, target=(0, 0, 0.8), fov_deg=50)
    lo, hi = volume_from_cameras(cams, floor_z=0.0)
    assert lo[2] == 0.0
    # the ring's centre column is seen by all; points outside the ring are not
    assert np.all(lo[:2] < -0.3) and np.all(hi[:2] > 0.3) and hi[2] > 1.6
    assert np.all(hi[:2] < 3.0) and np.all(lo[:2] > -3.0)


def test_grid_convention_voxel_centres():
    grid = VoxelGrid.from_volume([0.0, -1.0, 0.0], [2.0, 1.0, 1.0], 20)
    assert grid.shape == (20, 20, 10) and grid.spacing == pytest.approx(0.1)
    assert np.allclose(grid.world_from_voxel(np.array([[0, 0, 0]])), [[0.05, -0.95, 0.05]])
    assert np.allclose(grid.volume_min, [0, -1, 0]) and np.allclose(grid.volume_max, [2, 1, 1])


def test_strong_barrel_distortion_fold_is_unseen_and_octree_still_exact():
    """k1 = -0.42 (the real 4-camera studio's lens) folds back at 42 degrees off-axis: points
    beyond would land inside the image; they are unseen, and the octree stays exact."""
    cams = ring(4, 120, 90, fov_deg=70, dist=np.array([-0.42, 0.0, 0.0, 0.0, 0.0]))
    limit = distortion_limit(cams[0])
    assert limit == pytest.approx(1 / (3 * 0.42), rel=1e-3)
    pts = cams[0].R.T @ (np.array([[0.0, 0.0, 1.0], [1.2, 0.0, 1.0]]).T - cams[0].t[:, None])
    u, _, _ = project_points(cams[0], *pts)
    assert np.isfinite(u[0]) and np.isnan(u[1])  # r^2 = 1.44 > 0.79: beyond the fold
    masks = [np.ones((90, 120), bool)] * 4
    grid = VoxelGrid.from_volume([-4, -4, -1], [4, 4, 3], 36)  # reaches far past every fold
    for min_views in (1, 4):  # with 4, a voxel beyond one camera's fold is carved
        full = carve_full(cams, masks, grid, min_views=min_views)
        assert np.array_equal(carve_octree(cams, masks, grid, min_views=min_views), full)
        assert 0 < full.sum() < full.size


def test_volume_seen_by_no_camera_is_refused():
    from mvtrack.checks import InputError
    from mvtrack.recon.grid import check_volume_seen

    from tests.conftest import make_camera

    cams = [make_camera((3.0 * np.cos(a), 3.0 * np.sin(a), 1.5), name=f"c{i}")
            for i, a in enumerate(np.linspace(0, 2 * np.pi, 4, endpoint=False))]
    check_volume_seen(cams, np.array([-0.5, -0.5, 0.5]), np.array([0.5, 0.5, 1.5]))
    # a box 20 m behind the rig: no camera sees any of it
    with pytest.raises(InputError, match=r"volume .* is seen by at most 0 camera\(s\), 2 needed"):
        check_volume_seen(cams, np.array([-0.5, -0.5, 20.0]), np.array([0.5, 0.5, 21.0]))


def test_dilated_silhouettes_hold_the_pixels_within_the_tolerance():
    mask = np.zeros((40, 50), bool)
    mask[10:30, 15:35] = True
    mask[20, 5] = True  # an isolated pixel
    assert np.array_equal(dilate_silhouettes([mask], 0.4)[0], mask)  # under half a pixel: none
    grown = dilate_silhouettes([mask], 1.6)[0]
    rows, cols = np.mgrid[:40, :50]
    fg = np.argwhere(mask)
    # the Euclidean distance from each pixel centre to the nearest foreground centre
    dist = np.min(np.hypot(rows[..., None] - fg[:, 0], cols[..., None] - fg[:, 1]), axis=-1)
    # the zero crossing sits half a pixel past the last centre: 1.6 px keeps centres within 2.1
    assert np.array_equal(grown, dist <= 2.1)
    with pytest.raises(ValueError, match="tolerance_px"):
        dilate_silhouettes([mask], -1.0)
    with pytest.raises(ValueError, match="tolerance_px"):
        CarvingConfig(tolerance_px=-0.5)


def test_tolerance_restores_coverage_under_a_one_pixel_calibration_error():
    """Every camera's principal point off by one pixel (each in another direction): the exact
    hull of the masks loses their rims; a one-pixel tolerance covers them again, growing the
    sphere by about one pixel's footprint."""
    import dataclasses

    from mvtrack.recon.hull import reconstruct
    from mvtrack.recon.raster import silhouette

    true = ring(8, 320, 240)
    masks = masks_of(true, *sphere(radius=0.4))
    cams = []
    for i, c in enumerate(true):
        a = 2 * np.pi * i / 8 + 0.3
        K = c.K.copy()
        K[0, 2] += np.cos(a)
        K[1, 2] += np.sin(a)
        cams.append(dataclasses.replace(c, K=K))
    grid = VoxelGrid.from_volume([-0.6, -0.6, 0.2], [0.6, 0.6, 1.4], 48)
    cover, radius = {}, {}
    for tol in (0.0, 1.0):
        h = reconstruct(cams, masks, grid, carving=CarvingConfig(tolerance_px=tol))
        cover[tol] = min(
            np.count_nonzero(silhouette(c, h.vertices, h.faces) & m) / m.sum()
            for c, m in zip(cams, masks, strict=True)
        )
        radius[tol] = np.linalg.norm(h.vertices - [0, 0, 0.8], axis=1).mean()
    # a 1 px shift of a 60 px disc uncovers ~1% of it in the worst view (98.6% measured)
    assert cover[0.0] < 0.99
    # with the tolerance the rims are back (99.9% measured; a staircase pixel may stay out)
    assert cover[1.0] > 0.995
    # the sphere grows by about one pixel at the rim's depth (2.9 m / 343 px = 8.5 mm): 25%
    px = 2.9 / true[0].K[0, 0]
    assert 0.75 * px < radius[1.0] - radius[0.0] < 1.25 * px
