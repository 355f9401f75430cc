"""Visual hulls of the synthetic dancer (data_synth): containment and silhouette agreement."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from data_synth.scenes import make_scene
from recon.grid import VoxelGrid
from recon.hull import reconstruct
from recon.raster import silhouette
from tests.recon.rigs import masks_of, ring

FRAMES = (0, 9)  # two different poses (arms apart / crossing)


@pytest.fixture(scope="module")
def dancer():
    return make_scene("dancer", n_frames=10, seed=0)


def _rig(width, height):
    return ring(8, width, height, radius=4.0, z=1.8, target=(0.0, 0.0, 1.0), fov_deg=50.0)


def _masks(cams, vertices, faces):
    masks = masks_of(cams, vertices, faces)
    for cam, m in zip(
        cams, masks, strict=True
    ):  # the whole body in every view, or the hull may be cut
        assert not (m[0].any() or m[-1].any() or m[:, 0].any() or m[:, -1].any()), cam.name
    return masks


@pytest.mark.parametrize("frame", FRAMES)
def test_every_true_vertex_is_inside_the_hull_or_within_one_voxel(dancer, frame):
    cams = _rig(320, 240)
    v, f = dancer.vertices[frame], dancer.faces
    grid = VoxelGrid.from_volume(*dancer.volume, 96)  # about 20 mm voxels
    hull = reconstruct(cams, _masks(cams, v, f), grid)
    # A visual hull contains the object; the discrete one can miss only what lies between voxel
    # centres (a feature thinner than a voxel, e.g. a hand seen edge-on), so a true vertex is
    # inside a carved voxel or at most a voxel from the surface (measured: 0.88 voxel at worst).
    # The distance to the nearest mesh vertex bounds the distance to the surface from above.
    idx = np.floor((v - grid.volume_min) / grid.spacing).astype(np.int64)
    inside = hull.occupancy[idx[:, 0], idx[:, 1], idx[:, 2]]
    near = cKDTree(hull.vertices).query(v)[0] <= grid.spacing
    assert np.all(inside | near), f"{np.count_nonzero(~(inside | near))} vertices outside"


@pytest.mark.slow
@pytest.mark.parametrize("frame", FRAMES)
def test_reprojected_hull_matches_the_masks_at_128(dancer, frame):
    cams = _rig(640, 480)
    v, f = dancer.vertices[frame], dancer.faces
    masks = _masks(cams, v, f)
    grid = VoxelGrid.from_volume(*dancer.volume, 128)
    hull = reconstruct(cams, masks, grid)
    for cam, mask in zip(cams, masks, strict=True):
        err = np.count_nonzero(silhouette(cam, hull.vertices, hull.faces) ^ mask) / mask.sum()
        # The exact hull reprojects onto the masks; the mesh loses the tips of fingers and toes
        # thinner than a 15 mm voxel and marching cubes rounds sharp rims: measured 0.7-1.2% of
        # a ~12k-pixel silhouette, bounded by 2%.
        assert err <= 0.02, (cam.name, err)
