"""Every recon option changes the output (issue 14.4: no option a user cannot see the effect of).

Each case sets one option away from its default and checks that the stage's output differs:
the silhouettes for segmentation options, the hull for carving and meshing options, the refined
mask for the GrabCut options (on the fold frame of ``test_segment_refine``). The option lists
come from the config dataclasses, so a new option without a case fails here. Two options only
change how the same result is computed or whether it may be: ``lookup_table`` (the same voxels,
faster for long sequences: tested equal) and ``max_memory_gb`` (refuses a grid over budget).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from mvtrack.checks import MvtrackError
from mvtrack.recon.config import CarvingConfig, MeshingConfig, SegmentationConfig
from mvtrack.recon.frames import make_grid
from mvtrack.recon.hull import FrameReconstructor
from mvtrack.recon.scene import Scene
from mvtrack.recon.segment import Segmenter

from mvtrack.cli import main
from tests.recon.test_segment_refine import _masks as refine_masks

SEGMENTATION_CASES = {
    "method": {"method": "given"},
    "color_threshold": {"color_threshold": 12.0},
    "min_std": {"min_std": 8.0},
    "shadow_ratio": {"shadow_ratio": (0.9, 0.95)},
    "shadow_chroma": {"shadow_chroma": 0.0},
    "open_radius": {"open_radius": 3},
    "close_radius": {"close_radius": 6},
    "max_hole_area": {"max_hole_area": 0, "close_radius": 0},
    "min_blob_area": {"min_blob_area": 0},
    "mog2_var_threshold": {"method": "mog2", "mog2_var_threshold": 100.0},
}
CONSISTENCY = {"consistency", "consistency_min_coverage", "consistency_min_share"}
# on the fold frame (tests/recon/test_segment_refine.py), relative to refine="grabcut"
REFINE_CASES = {
    "refine_core_factor": {"refine_core_factor": 1.5},
    "refine_band": {"refine_band": 30},
    "refine_iterations": {"refine_iterations": 1},
    "refine_min_radius": {"refine_min_radius": 25},  # wider than the fold: it stays
    "refine_min_area": {"refine_min_area": 100_000},
}
CARVING_CASES = {
    "resolution": {"resolution": 32},
    "max_outside": {"max_outside": 1},
    "tolerance_px": {"tolerance_px": 1.5},
    "margin": {"margin": 0.1},
    "floor_z": {"floor_z": 0.5},
}
MESHING_CASES = {
    "band": {"band": 1},
    "min_component_faces": {"min_component_faces": 100_000},
    "decimate_faces": {"decimate_faces": 400},
    "remesh_edge": {"remesh_edge": 0.06},
    "n_points": {"n_points": 100},
    "seed": {"seed": 1},
}
SAME_RESULT = {"lookup_table", "max_memory_gb"}
# shown in tests/recon/test_fusion.py: the method keeps what one view's ambiguous miss carves
# away (test_an_ambiguous_miss_...), each prior changes the hull (test_weaker_priors_...); and in
# tests/recon/test_plate_check.py: plate_check turns a smeared view's vote into its mask (the hull
# with it is the exact one, without it larger: test_a_trusted_views_miss_...)
FUSION = {"method", "false_negative", "false_positive", "plate_check"}
# shown in tests/recon/test_segment.py (test_plate_refit_removes_what_the_plate_gets_wrong): the
# refit needs frames to refit on, the dancer here has one
REFIT = {"plate_refit_frames"}


def test_every_option_has_a_case():
    names = lambda cls: {f.name for f in dataclasses.fields(cls)}  # noqa: E731
    assert names(SegmentationConfig) == set(SEGMENTATION_CASES) | set(REFINE_CASES) | {"refine"} | CONSISTENCY | REFIT
    assert names(CarvingConfig) == set(CARVING_CASES) | SAME_RESULT | {"min_views"} | FUSION
    assert names(MeshingConfig) == set(MESHING_CASES)


@pytest.fixture(scope="module")
def dancer(tmp_path_factory):
    """4 cameras 160x120, two frames, floor shadows, a phantom blob painted into cam01's frame 0."""
    root = tmp_path_factory.mktemp("dancer")
    assert main(["synth", "dancer", str(root), "-q", "--frames", "1", "--cameras", "4", "--resolution", "160x120",
                 "--format", "png", "--degrade", "shadows=0.6", "--workers", "1"]) == 0
    import cv2

    path = root / "images" / "cam01" / "000000.png"
    img = cv2.imread(str(path))
    img[100:107, 150:157] = (20, 200, 20)  # a 7 px speck: only min_blob_area removes it
    cv2.imwrite(str(path), img)
    return root


def _silhouettes(root, **changes):
    scene = Scene.open(root)
    seg = Segmenter(scene, SegmentationConfig(**{"method": "plate", **changes}))
    return [seg.mask(c.name, 0) for c in scene.cameras]


def _hull(root, carving=None, meshing=None):
    scene = Scene.open(root)
    carving = carving or CarvingConfig(resolution=40)
    masks = [scene.given_mask(c.name, 0) for c in scene.cameras]
    rec = FrameReconstructor(scene.cameras, make_grid(scene, carving), carving=carving,
                             meshing=meshing or MeshingConfig(n_points=500))
    return rec(masks, frame=0).hull


@pytest.fixture(scope="module")
def default_silhouettes(dancer):
    return _silhouettes(dancer)


@pytest.mark.parametrize("option", sorted(SEGMENTATION_CASES))
def test_segmentation_option_changes_the_silhouettes(dancer, default_silhouettes, option):
    changed = _silhouettes(dancer, **SEGMENTATION_CASES[option])
    default = default_silhouettes
    differ = sum(int(np.count_nonzero(a ^ b)) for a, b in zip(default, changed, strict=True))
    assert differ >= 5, f"{option}: {differ} pixels differ"  # a pixel count, not float noise


def test_refine_option_changes_the_mask():
    mask, refined = refine_masks(SegmentationConfig(refine="grabcut"))[:2]
    assert np.count_nonzero(mask ^ refined) >= 1000  # the fold (2400 px) leaves the mask


@pytest.mark.parametrize("option", sorted(CONSISTENCY))
def test_consistency_options_change_the_silhouettes_and_hull(option):
    """A blob in cam00 crosses the lobe two other views leave beside a sphere (the set-up of
    test_consistency.py): dropped by default (and the phantom volume re-carved), kept when the
    step is off or either threshold is below the blob's coverage / share (both > 1e-3)."""
    from mvtrack.recon.grid import VoxelGrid

    from tests.recon.rigs import masks_of, ring, sphere

    cams = ring(3, 96, 72)
    clean = masks_of(cams, *sphere(center=(0.0, 0.0, 0.8), radius=0.35))
    dirty = [m.copy() for m in clean]
    dirty[0][34:36, 2:30] = True
    grid = VoxelGrid.from_volume([-0.8, -0.8, 0.2], [0.8, 0.8, 1.4], 48)
    change = {"consistency": False, "consistency_min_coverage": 1e-3, "consistency_min_share": 1e-3}[option]

    def run(**seg):
        rec = FrameReconstructor(cams, grid, segmentation=SegmentationConfig(**seg),
                                 carving=CarvingConfig(resolution=48), meshing=MeshingConfig(n_points=100))
        return rec(dirty)

    default, changed = run(), run(**{option: change})
    assert np.array_equal(default.masks[0], clean[0]) and default.recarved
    assert np.array_equal(changed.masks[0], dirty[0]) and not changed.recarved
    assert changed.hull.occupancy.sum() > default.hull.occupancy.sum()  # the phantom stays


@pytest.mark.parametrize("option", sorted(REFINE_CASES))
def test_refine_option_changes_the_refined_mask(option):
    base = refine_masks(SegmentationConfig(refine="grabcut"))[1]
    changed = refine_masks(SegmentationConfig(refine="grabcut", **REFINE_CASES[option]))[1]
    assert np.count_nonzero(base ^ changed) >= 5


def _differ(a, b) -> bool:
    return a.vertices.shape != b.vertices.shape or not np.allclose(a.vertices, b.vertices, atol=1e-4) or (
        a.points.shape != b.points.shape or not np.allclose(a.points, b.points, atol=1e-4))


@pytest.fixture(scope="module")
def default_hull(dancer):
    return _hull(dancer)


@pytest.mark.parametrize("option", sorted(CARVING_CASES))
def test_carving_option_changes_the_hull(dancer, default_hull, option):
    changed = _hull(dancer, carving=CarvingConfig(**{"resolution": 40, **CARVING_CASES[option]}))
    assert _differ(default_hull, changed)


@pytest.mark.parametrize("option", sorted(MESHING_CASES))
def test_meshing_option_changes_the_hull(dancer, default_hull, option):
    if option == "min_component_faces":  # the only component is the body: removing it empties the hull
        with pytest.raises(MvtrackError, match="empty"):
            _hull(dancer, meshing=MeshingConfig(n_points=500, **MESHING_CASES[option]))
        return
    changed = _hull(dancer, meshing=MeshingConfig(**{"n_points": 500, **MESHING_CASES[option]}))
    assert _differ(default_hull, changed)


def test_min_views_carves_what_too_few_cameras_see():
    """A tall box seen whole by two high cameras, its top outside the two low ones' images:
    min_views=3 carves the top that only two cameras see."""
    from tests.recon.rigs import box, masks_of, ring

    cams = ring(4, 64, 48, z=2.2, fov_deg=30)[:2] + ring(4, 64, 48, z=0.0, fov_deg=30, target=(0, 0, 0.4))[2:]
    masks = masks_of(cams, *box(center=(0, 0, 0.8), extents=(0.3, 0.3, 1.4)))
    grid = make_grid_for_box()
    hulls = {}
    for k in (2, 3):
        carving = CarvingConfig(resolution=32, min_views=k)
        hulls[k] = FrameReconstructor(cams, grid, carving=carving, meshing=MeshingConfig(n_points=100))(masks).hull
    # the top is gone: the highest vertex drops by more than two voxels
    assert hulls[3].vertices[:, 2].max() < hulls[2].vertices[:, 2].max() - 2 * grid.spacing


def make_grid_for_box():
    from mvtrack.recon.grid import VoxelGrid

    return VoxelGrid.from_volume([-0.3, -0.3, 0.0], [0.3, 0.3, 1.6], 32)


def test_lookup_table_gives_the_same_hull_and_the_memory_budget_refuses(dancer, default_hull):
    same = _hull(dancer, carving=CarvingConfig(resolution=40, lookup_table=True))
    assert np.array_equal(same.occupancy, default_hull.occupancy)
    assert np.array_equal(same.vertices, default_hull.vertices)
    with pytest.raises(MvtrackError, match="max_memory_gb"):
        _hull(dancer, carving=CarvingConfig(resolution=40, max_memory_gb=1e-4))
