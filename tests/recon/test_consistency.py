import cv2
import numpy as np
import pytest
from mvtrack.recon.carve import carve
from mvtrack.recon.config import CarvingConfig, MeshingConfig, SegmentationConfig
from mvtrack.recon.consistency import consistent_masks, hull_footprint
from mvtrack.recon.fileio import read_mask
from mvtrack.recon.frames import ReconJob, make_grid, run_frames
from mvtrack.recon.grid import VoxelGrid
from mvtrack.recon.scene import Scene

from tests.recon.rigs import masks_of, plate_texture, ring, sphere, write_scene

SUBJECT = dict(center=(0.0, 0.0, 0.8), radius=0.35)


def _rect(shape, rows, cols):
    m = np.zeros(shape, bool)
    m[rows[0] : rows[1], cols[0] : cols[1]] = True
    return m


@pytest.fixture(scope="module")
def three_views():
    """Three cameras 120 degrees apart and a sphere: two views leave lobes beside the sphere
    (their cones' intersection), where a blob in the third view would find phantom volume."""
    cams = ring(3, 96, 72)
    clean = masks_of(cams, *sphere(**SUBJECT))
    grid = VoxelGrid.from_volume(np.array([-0.8, -0.8, 0.2]), np.array([0.8, 0.8, 1.4]), 48)
    return cams, clean, grid


def test_blob_no_voxel_explains_is_dropped_and_the_subject_kept_exactly(three_views):
    cams, clean, grid = three_views
    dirty = [m.copy() for m in clean]
    blob = _rect(clean[1].shape, (2, 12), (2, 14))  # image corner, far from the subject
    dirty[1] |= blob
    occ = carve(cams, dirty, grid, CarvingConfig())
    assert np.array_equal(occ, carve(cams, clean, grid, CarvingConfig()))  # the hull ignores it
    out, reports = consistent_masks(cams, dirty, occ, grid)
    for c in range(3):  # components are kept whole: not a pixel of the subject is lost
        assert np.array_equal(out[c], clean[c]), c
    assert set(reports) == {"cam01"}
    r = reports["cam01"]
    assert (r.components, r.pixels, r.supported) == (1, int(blob.sum()), False)
    assert np.array_equal(dirty[1], clean[1] | blob)  # inputs untouched


def test_blob_with_phantom_support_is_dropped_below_the_coverage_threshold(three_views):
    cams, clean, grid = three_views
    occ_clean = carve(cams, clean, grid, CarvingConfig())
    # a thin blob in cam00 left of the sphere, crossing the lobe cam01 and cam02 leave there
    # (9-12 px beside the sphere's 24 px disc in this 96x72 view) and reaching far beyond it
    blob = _rect(clean[0].shape, (34, 36), (2, 30))
    assert not (cv2.dilate(clean[0].astype(np.uint8), np.ones((5, 5))) > 0)[blob].any()
    dirty = [clean[0] | blob, clean[1], clean[2]]
    occ = carve(cams, dirty, grid, CarvingConfig())
    phantom = occ & ~occ_clean
    assert phantom.sum() > 0  # the blob made volume: the case re-carving is for
    foot = hull_footprint(cams[0], occ, grid)
    coverage, share = foot[blob].mean(), foot[blob].sum() / foot[dirty[0]].sum()
    # the set-up: partly explained, below both default thresholds (0.5 and 0.05)
    assert 0 < coverage < 0.5 and share < 0.05
    out, reports = consistent_masks(cams, dirty, occ, grid)
    assert np.array_equal(out[0], clean[0]) and reports["cam00"].supported
    assert np.array_equal(carve(cams, out, grid, CarvingConfig()), occ_clean)
    # a threshold below the blob's coverage keeps it, and so does one below its share
    kept, reports = consistent_masks(cams, dirty, occ, grid, min_coverage=coverage / 2)
    assert np.array_equal(kept[0], dirty[0]) and not reports
    kept, reports = consistent_masks(cams, dirty, occ, grid, min_share=share / 2)
    assert np.array_equal(kept[0], dirty[0]) and not reports


def test_a_camera_that_missed_most_of_the_subject_does_not_erase_the_others(three_views):
    # cam01 keeps only the top of the sphere (an occluder, a segmentation failure): the hull
    # shrinks to that cap and covers only part of cam00's and cam02's true discs, but all of
    # its projection falls into them, so they stay whole
    cams, clean, grid = three_views
    cut = [clean[0], clean[1] & _rect(clean[1].shape, (0, 30), (0, 96)), clean[2]]
    assert cut[1].any() and cut[1].sum() < 0.3 * clean[1].sum()
    occ = carve(cams, cut, grid, CarvingConfig())
    foot = hull_footprint(cams[0], occ, grid)
    assert foot[clean[0]].mean() < 0.5  # coverage alone would drop cam00's disc
    out, reports = consistent_masks(cams, cut, occ, grid)
    for c in range(3):
        assert np.array_equal(out[c], cut[c]), c
    assert not reports


def test_hull_footprint_contains_the_projected_voxels_and_little_more(three_views):
    cams, clean, grid = three_views
    occ = carve(cams, clean, grid, CarvingConfig())
    ijk = np.argwhere(occ).astype(float)
    corners = np.concatenate([grid.world_from_voxel(ijk + 0.5 * np.array(s))
                              for s in np.ndindex(2, 2, 2) for s in [np.array(s) * 2 - 1]])
    for cam, m in zip(cams, clean, strict=True):
        foot = hull_footprint(cam, occ, grid)
        # every voxel cube's corners fall inside (so the whole voxel union does)
        uv = np.rint(cam.project(corners)).astype(int)
        assert foot[uv[:, 1], uv[:, 0]].all()
        assert foot[m].all()  # the hull contains the sphere
        # and little more: the 3-view hull's lobes beside the sphere plus a 2 px rim
        # (a voxel is 1.4 px here) make 1.38x the sphere's silhouette
        assert foot.sum() < 1.6 * m.sum()


def test_validation_names_the_parameter(three_views):
    cams, clean, grid = three_views
    occ = np.zeros(grid.shape, bool)
    with pytest.raises(ValueError, match="min_coverage"):
        consistent_masks(cams, clean, occ, grid, min_coverage=0.0)
    with pytest.raises(ValueError, match="masks: expected one per camera"):
        consistent_masks(cams, clean[:2], occ, grid)
    with pytest.raises(ValueError, match="consistency_min_coverage"):
        SegmentationConfig(consistency_min_coverage=1.5)
    with pytest.raises(ValueError, match="min_share"):
        consistent_masks(cams, clean, occ, grid, min_share=-0.1)
    with pytest.raises(ValueError, match="consistency_min_share"):
        SegmentationConfig(consistency_min_share=2)
    with pytest.raises(ValueError, match="consistency"):
        SegmentationConfig(consistency="yes")


# ------------------------------------------------------------------ through the frame jobs
CHECKER = (slice(4, 28), slice(4, 36))  # rows, columns of cam01's spurious checkerboard


@pytest.fixture(scope="module")
def checker_scene(tmp_path_factory):
    """Four cameras, colour frames over textured plates; cam01's frames also show a
    checkerboard its plate lacks (the studio set's cam3)."""
    cams = ring(4, 128, 96)
    truth = masks_of(cams, *sphere(**SUBJECT))
    plates = [plate_texture(96, 128, seed=c) for c in range(4)]
    rng = np.random.default_rng(0)
    frames = []
    for c in range(len(cams)):
        img = plates[c].copy()
        img[truth[c]] = (200, 40, 60)
        if c == 1:
            rows, cols = np.mgrid[CHECKER[0], CHECKER[1]]
            img[CHECKER] = np.where((((rows // 6) + (cols // 6)) % 2 == 0)[..., None], 20, 235)
        frames.append(np.clip(img + rng.normal(0, 2.0, img.shape), 0, 255).astype(np.uint8))
    root = write_scene(tmp_path_factory.mktemp("checker"), cams, [truth], colour=[frames],
                       background=plates, gt_masks=True,
                       volume=([-0.7, -0.7, 0.3], [0.7, 0.7, 1.3]))
    return root, truth


def _silhouettes(root, run_dir, consistency):
    seg = SegmentationConfig(method="plate", consistency=consistency)
    carving = CarvingConfig(resolution=40)
    job = ReconJob(str(root), str(run_dir), make_grid(Scene.open(root), carving), seg, carving,
                   MeshingConfig(n_points=300))
    (result,) = run_frames(job, [0], workers=1)
    scene = Scene.open(root)
    return result, [read_mask(run_dir / "silhouettes" / c.name / "000000.png", shape=(c.height, c.width))
                    for c in scene.cameras]


def test_frame_job_saves_silhouettes_without_the_checkerboard(checker_scene, tmp_path):
    root, truth = checker_scene
    raw_result, raw = _silhouettes(root, tmp_path / "raw", consistency=False)
    assert raw[1][CHECKER].mean() > 0.9  # the plate model does find the checkerboard
    result, masks = _silhouettes(root, tmp_path / "clean", consistency=True)
    assert not masks[1][CHECKER].any()
    assert result["dropped"]["cam01"]["components"] >= 1 and not result["recarved"]
    for c, (m, t) in enumerate(zip(masks, truth, strict=True)):
        # the subject's silhouette is kept: every wrong pixel within 2 px of the true contour
        # (opening r = 1 and closing r = 2 round the rasterised disc's staircase edge)
        edge = cv2.morphologyEx(t.astype(np.uint8), cv2.MORPH_GRADIENT, np.ones((3, 3))) > 0
        dist = cv2.distanceTransform((~edge).astype(np.uint8), cv2.DIST_L2, 3)
        wrong = m ^ t
        assert not wrong.any() or dist[wrong].max() <= 2.0, c
        assert m.sum() > 0.95 * t.sum(), c
