import numpy as np
import pytest
import trimesh
from mvtrack.checks import EmptyResultError
from mvtrack.geometry import vertex_normals
from mvtrack.recon.config import CarvingConfig, MeshingConfig
from mvtrack.recon.grid import VoxelGrid
from mvtrack.recon.hull import reconstruct
from mvtrack.recon.mesh import (
    clean_mesh,
    sample_points,
)
from mvtrack.recon.raster import silhouette
from scipy.spatial import cKDTree

from tests.recon.rigs import box, masks_of, ring, sphere

CENTRE = np.array([0.0, 0.0, 0.8])


@pytest.fixture(scope="module")
def sphere_hull():
    cams = ring(8, 320, 240)
    v, f = sphere(radius=0.4)
    masks = masks_of(cams, v, f)
    grid = VoxelGrid.from_volume([-0.6, -0.6, 0.2], [0.6, 0.6, 1.4], 48)
    return cams, masks, grid, reconstruct(cams, masks, grid, meshing=MeshingConfig(n_points=3000))


def test_sphere_hull_is_closed_outward_and_sub_voxel_accurate(sphere_hull):
    cams, masks, grid, hull = sphere_hull
    mesh = trimesh.Trimesh(hull.vertices, hull.faces, process=False)
    assert mesh.is_watertight and mesh.volume > 0  # positive signed volume: outward faces
    r = np.linalg.norm(hull.vertices - CENTRE, axis=1)
    radial = (hull.vertices - CENTRE) / r[:, None]
    assert np.mean(np.sum(hull.normals * radial, axis=1) > 0.9) > 0.99
    # a visual hull contains the object; the fused distance places the surface to a fraction of
    # a voxel (25 mm here): pixel footprint at 3 m with f = 343 px is 9 mm, and the bilinear
    # distance images are exact to a fraction of that
    assert r.min() > 0.4 - 0.25 * grid.spacing
    # 8 cameras leave gaps between their tangent cones: the bulge stays under 7% of the radius
    assert r.max() < 0.4 * 1.07


def test_reprojected_hull_matches_the_masks(sphere_hull):
    cams, masks, grid, hull = sphere_hull
    for cam, mask in zip(cams, masks, strict=True):
        err = np.count_nonzero(silhouette(cam, hull.vertices, hull.faces) ^ mask) / mask.sum()
        # the hull is tangent to every viewing cone; boundary pixels flip at most along the
        # contour (~1.3% of the area of a 60-px-radius disc): 2% of the silhouette area
        assert err < 0.02, cam.name


def test_smooth_field_beats_the_binary_grid():
    """At a coarse grid, the fused signed distance reprojects onto the masks several times better
    than marching cubes on the carved occupancy."""
    from skimage.measure import marching_cubes

    cams = ring(8, 320, 240)
    v, f = box(extents=(0.5, 0.37, 0.83))
    masks = masks_of(cams, v, f)
    grid = VoxelGrid.from_volume([-0.6, -0.6, 0.2], [0.6, 0.6, 1.4], 48)  # 25 mm voxels
    hull = reconstruct(cams, masks, grid)
    occ = np.pad(hull.occupancy, 1).astype(np.float32)
    bv, bf, _, _ = marching_cubes(occ, 0.5, gradient_direction="ascent")
    bv = grid.world_from_voxel(bv.astype(np.float64) - 1)

    def error(vertices, faces):
        return np.mean(
            [
                np.count_nonzero(silhouette(c, vertices, faces) ^ m) / m.sum()
                for c, m in zip(cams, masks, strict=True)
            ]
        )

    smooth, binary = error(hull.vertices, hull.faces), error(bv, bf.astype(np.int64))
    # one voxel is ~9 px here: the binary surface is off by up to half of it (4.7% measured);
    # the field's error is what the faces cut off the box's sharp edges (1.3% measured, snapped)
    assert smooth < 0.02 and smooth * 2 < binary


def test_points_deterministic_on_surface_with_unit_normals(sphere_hull):
    *_, hull = sphere_hull
    assert hull.points.shape == (3000, 3)
    assert np.allclose(np.linalg.norm(hull.point_normals, axis=1), 1.0)
    rng = np.random.default_rng([0, 0])
    p2, n2 = sample_points(hull.vertices, hull.faces, hull.normals, 3000, rng)
    assert np.array_equal(p2, hull.points) and np.array_equal(n2, hull.point_normals)
    p3, _ = sample_points(
        hull.vertices, hull.faces, hull.normals, 3000, np.random.default_rng([0, 1])
    )
    assert not np.array_equal(p3, hull.points)
    # on the surface: within one edge length of a vertex, and on the hull's radius band
    edge = np.linalg.norm(
        hull.vertices[hull.faces[:, 0]] - hull.vertices[hull.faces[:, 1]], axis=1
    ).max()
    assert cKDTree(hull.vertices).query(hull.points)[0].max() < edge
    r = np.linalg.norm(hull.points - CENTRE, axis=1)
    assert r.min() > 0.39 and r.max() < 0.43


def test_clean_mesh_drops_small_components_and_degenerate_faces():
    v1, f1 = sphere(radius=0.3, subdivisions=3)  # 1280 faces
    v2, f2 = sphere(center=(1, 0, 0), radius=0.05, subdivisions=1)  # 80 faces: a floater
    mid = (v1[0] + v1[1]) / 2  # a zero-area face attached to the big component
    v = np.vstack([v1, v2, [[5, 5, 5]], [mid]])
    n = len(v1) + len(v2)
    f = np.vstack([f1, f2 + len(v1), [[0, 0, 1]], [[0, 1, n + 1]]])
    cv, cf = clean_mesh(v, f, min_component_faces=100)
    assert len(cf) == len(f1) and len(cv) == len(v1)
    assert np.allclose(cv, v1)


def test_vertex_normals_point_outward():
    v, f = sphere(radius=1.0, center=(0, 0, 0), subdivisions=3)
    n = vertex_normals(v, f)
    assert np.allclose(np.sum(n * v, axis=1), 1.0, atol=1e-2)


def test_k_of_n_voting_restores_a_part_missing_in_one_view():
    cams = ring(8, 160, 120)
    v, f = sphere(radius=0.4)
    masks = masks_of(cams, v, f)
    broken = [m.copy() for m in masks]
    broken[2][:, : cams[2].width // 2] = False  # an occluder hides half the subject in one view
    grid = VoxelGrid.from_volume([-0.6, -0.6, 0.2], [0.6, 0.6, 1.4], 32)
    vol = {}
    for k in (0, 1):
        h = reconstruct(cams, broken, grid, carving=CarvingConfig(max_outside=k))
        vol[k] = trimesh.Trimesh(h.vertices, h.faces, process=False).volume
    true = 4 / 3 * np.pi * 0.4**3
    assert vol[0] < 0.8 * true  # the plain hull loses the hidden half
    assert vol[1] > 0.97 * true  # one vote out of eight ignored: the sphere is back


def test_decimation_reaches_the_target(sphere_hull):
    cams, masks, grid, _ = sphere_hull
    h = reconstruct(cams, masks, grid, meshing=MeshingConfig(decimate_faces=2000, n_points=100))
    assert 1900 <= len(h.faces) <= 2000
    assert trimesh.Trimesh(h.vertices, h.faces, process=False).volume > 0


def test_empty_hull_raises():
    cams = ring(4, 64, 48)
    masks = [np.zeros((48, 64), bool)] * 4
    grid = VoxelGrid.from_volume([-0.5, -0.5, 0.3], [0.5, 0.5, 1.3], 16)
    with pytest.raises(EmptyResultError, match="empty"):
        reconstruct(cams, masks, grid)


def test_hull_is_cut_at_the_volume_boundary():
    """A sphere standing through the floor: the mesh stops at the volume's floor (z = 0.55)."""
    cams = ring(8, 160, 120)
    masks = masks_of(cams, *sphere(radius=0.4))
    grid = VoxelGrid.from_volume([-0.6, -0.6, 0.55], [0.6, 0.6, 1.4], 32)
    hull = reconstruct(cams, masks, grid)
    # the field is at most +clamp inside and -clamp just outside: the cut closes between the
    # last voxel centres and the volume's face, half a voxel below them
    assert hull.vertices[:, 2].min() >= grid.volume_min[2] - 1e-9
    assert trimesh.Trimesh(hull.vertices, hull.faces, process=False).is_watertight


def test_isotropic_remeshing_reaches_the_edge_length(sphere_hull):
    cams, masks, grid, _ = sphere_hull
    h = reconstruct(cams, masks, grid, meshing=MeshingConfig(remesh_edge=0.05, n_points=100))
    edges = h.vertices[h.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)]
    length = np.linalg.norm(edges[:, 0] - edges[:, 1], axis=1)
    # pymeshlab's remesher splits edges above 4/3 and collapses below 4/5 of the target
    assert 0.04 < np.median(length) < 0.06
    assert trimesh.Trimesh(h.vertices, h.faces, process=False).volume > 0


def _box_hull_distance(cameras, corners, points):
    """Signed distance (m, > 0 inside) of points to the exact visual hull of a convex polyhedron:
    per camera the distance of the projection to the convex silhouette polygon, times depth / f
    (as the fused field measures it), min over cameras."""
    from scipy.spatial import ConvexHull

    out = np.full(len(points), np.inf)
    for cam in cameras:
        uv = cam.project(corners)
        poly = uv[ConvexHull(uv).vertices]  # counter-clockwise in (u, v)
        q, depth = cam.project_with_depth(points)
        inside = np.ones(len(q), bool)
        d_in = np.full(len(q), np.inf)
        d_out = np.full(len(q), np.inf)
        for a, b in zip(poly, np.roll(poly, -1, axis=0), strict=True):
            e = b - a
            d_in = np.minimum(d_in, (q - a) @ np.array([-e[1], e[0]]) / np.linalg.norm(e))
            inside &= (q - a) @ np.array([-e[1], e[0]]) >= 0
            s = np.clip((q - a) @ e / (e @ e), 0, 1)
            d_out = np.minimum(d_out, np.linalg.norm(q - a - s[:, None] * e, axis=1))
        out = np.minimum(out, np.where(inside, d_in, -d_out) * depth / cam.K[0, 0])
    return out


def test_box_hull_lies_on_its_analytic_visual_hull_to_a_fraction_of_a_voxel():
    """A box's visual hull is all creases (silhouette edges meeting): linear interpolation of the
    min of distances between voxel centres cuts them, inward, by a fraction of a voxel; nothing
    lies outside by a pixel (snapping the vertices onto the continuous field removed that bias
    but cost the tracker: measured and left out, docs/recon.md)."""
    cams = ring(8, 640, 480)
    v, f = box(extents=(0.5, 0.37, 0.83))
    masks = masks_of(cams, v, f)
    grid = VoxelGrid.from_volume([-0.6, -0.6, 0.2], [0.6, 0.6, 1.4], 32)  # 37.5 mm voxels
    h = reconstruct(cams, masks, grid, meshing=MeshingConfig(n_points=10))
    d = _box_hull_distance(cams, v, h.vertices)
    px = 3.4 / cams[0].K[0, 0]  # one pixel at the far side of the box (3.4 m): 5.0 mm
    # one-sided: crease vertices inside, 6.1 mm at the 95th percentile measured (a sixth of a
    # voxel), at most a third of a voxel; nothing outside by a pixel
    assert grid.spacing / 8 < np.quantile(d, 0.95) < grid.spacing / 3
    assert d.min() > -px
    err = np.mean([np.count_nonzero(silhouette(c, h.vertices, h.faces) ^ m) / m.sum()
                   for c, m in zip(cams, masks, strict=True)])
    assert err < 0.03  # 2.1% of the silhouette area measured
