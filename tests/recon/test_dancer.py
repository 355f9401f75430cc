"""The synthetic dancer (data_synth): hull containment, silhouette agreement, segmentation."""

import dataclasses

import numpy as np
import pytest
from mvtrack.data_synth.degrade import shadow_region
from mvtrack.data_synth.render import Light, studio
from mvtrack.data_synth.rigs import ring_rig
from mvtrack.data_synth.scenes import make_scene
from mvtrack.data_synth.writer import write_scene
from mvtrack.recon.config import SegmentationConfig
from mvtrack.recon.grid import VoxelGrid
from mvtrack.recon.hull import reconstruct
from mvtrack.recon.raster import silhouette
from mvtrack.recon.scene import Scene
from mvtrack.recon.segment import Segmenter
from scipy.spatial import cKDTree
from trimesh.triangles import closest_point

from tests.recon.rigs import masks_of

FRAMES = (0, 9)  # two different poses (arms apart / crossing)


@pytest.fixture(scope="module")
def dancer():
    return make_scene("dancer", n_frames=10, seed=0)


def _rig(dancer, width, height, n=8):
    return ring_rig(n, width=width, height=height, volume=dancer.volume)


def _masks(cams, vertices, faces):
    masks = masks_of(cams, vertices, faces)
    for cam, m in zip(cams, masks, strict=True):  # the whole body in every view, or the hull may be cut
        assert not (m[0].any() or m[-1].any() or m[:, 0].any() or m[:, -1].any()), cam.name
    return masks


@pytest.mark.parametrize("frame", FRAMES)
def test_every_true_vertex_is_inside_the_hull_or_within_one_voxel(dancer, frame):
    cams = _rig(dancer, 320, 240)
    v, f = dancer.vertices[frame], dancer.faces
    grid = VoxelGrid.from_volume(*dancer.volume, 96)  # about 20 mm voxels
    hull = reconstruct(cams, _masks(cams, v, f), grid)
    # A visual hull contains the object; the discrete one can miss only what lies between voxel
    # centres (a feature thinner than a voxel, e.g. a hand seen edge-on), so a true vertex is
    # inside a carved voxel or at most a voxel from the surface (measured: 0.72 voxel at worst).
    idx = np.floor((v - grid.volume_min) / grid.spacing).astype(np.int64)
    inside = hull.occupancy[idx[:, 0], idx[:, 1], idx[:, 2]]
    dist = cKDTree(hull.vertices).query(v)[0]  # to the nearest mesh vertex: an upper bound
    far = np.flatnonzero(~inside & (dist > 0.5 * grid.spacing))
    tri = hull.vertices[hull.faces]
    centroids = cKDTree(tri.mean(axis=1))
    for i in far:  # the exact distance to the surface, over the faces nearby
        nearby = centroids.query_ball_point(v[i], dist[i] + grid.spacing)
        dist[i] = np.linalg.norm(closest_point(tri[nearby], np.repeat(v[i][None], len(nearby), 0)) - v[i], axis=1).min()
    near = dist <= grid.spacing
    assert np.all(inside | near), f"{np.count_nonzero(~(inside | near))} vertices outside"


@pytest.mark.slow
@pytest.mark.parametrize("frame", FRAMES)
def test_reprojected_hull_matches_the_masks_at_128(dancer, frame):
    cams = _rig(dancer, 640, 480)
    v, f = dancer.vertices[frame], dancer.faces
    masks = _masks(cams, v, f)
    grid = VoxelGrid.from_volume(*dancer.volume, 128)
    hull = reconstruct(cams, masks, grid)
    for cam, mask in zip(cams, masks, strict=True):
        err = np.count_nonzero(silhouette(cam, hull.vertices, hull.faces) ^ mask) / mask.sum()
        # The exact hull reprojects onto the masks; the mesh loses the tips of fingers and toes
        # thinner than a 15 mm voxel and marching cubes rounds sharp rims: measured 0.5-1.1% of
        # 7-12k-pixel silhouettes, bounded by 2%.
        assert err <= 0.02, (cam.name, err)


def _f1(pred, truth):
    return 2 * np.count_nonzero(pred & truth) / (np.count_nonzero(pred) + np.count_nonzero(truth))


@pytest.fixture(scope="module")
def shadowed_dancer(dancer, tmp_path_factory):
    """data_synth's scene writer: four cameras at 640x480, two frames of the dancer over the
    studio with floor shadows (strength 0.6), mp4 videos only, png clean plates."""
    truth = dataclasses.replace(dancer, vertices=dancer.vertices[list(FRAMES)])
    cams = _rig(dancer, 640, 480, n=4)
    root = write_scene(tmp_path_factory.mktemp("dancer"), truth, cams, degrade="shadows=0.6",
                       formats=("mp4",))
    light = Light().unit()  # the writer's light
    floors = [studio(cam)[1] for cam in cams]
    shadows = []
    for t in range(truth.n_frames):
        row = []
        for cam, floor in zip(cams, floors, strict=True):
            subject = silhouette(cam, truth.vertices[t], truth.faces)
            row.append(shadow_region(cam, truth.vertices[t], truth.faces, light) & floor & ~subject)
        shadows.append(row)
    return root, shadows


@pytest.mark.parametrize("method,min_f1", [("plate", 0.97), ("mog2", 0.96)])
def test_segmentation_of_the_shadowed_dancer(shadowed_dancer, method, min_f1):
    root, shadows = shadowed_dancer
    scene = Scene.open(root)
    seg = Segmenter(scene, SegmentationConfig(method=method))
    for t in range(len(FRAMES)):
        for c, cam in enumerate(scene.cameras):
            mask, truth = seg.mask(cam.name, t), scene.gt_mask(cam.name, t)
            # The errors are a one-pixel band along the contour (mp4 compression bleeds colour
            # across it) on 7-12k-pixel silhouettes: plate F1 0.984-0.992 measured, MOG2 (a
            # frozen mixture, wider on textured plates) 0.976-0.987.
            assert _f1(mask, truth) >= min_f1, (method, t, cam.name)
            assert shadows[t][c].sum() > 1000  # a real floor shadow in every view
            # the shadow is background: what survives is a sliver along the feet, where the
            # closing bridges the gap (at most 0.16% of the shadow measured; 1% allowed)
            assert np.count_nonzero(mask & shadows[t][c]) <= 0.01 * shadows[t][c].sum()
