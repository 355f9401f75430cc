"""Mesh primitives on analytic shapes: a sphere's normals are its radial directions, a cube's
edges and areas are known in closed form."""

import numpy as np
import pytest
import trimesh
from mvtrack.geometry import face_areas, face_normals, mesh_edges, vertex_adjacency, vertex_normals


def sphere(subdivisions=3):
    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


def test_sphere_normals_are_radial():
    v, f = sphere()
    n = vertex_normals(v, f)
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
    # area weighting on a 642-vertex icosphere (edges ~9 degrees): within 1 degree of radial
    assert np.degrees(np.arccos(np.clip(np.sum(n * v, axis=1), -1, 1))).max() < 1.0


def test_vertex_without_orientation_gets_zero_normal():
    """The two old copies differed here: track's gave (0, 0, 1), recon's the zero vector. Zero
    is kept: an isolated vertex (or one of only zero-area faces) faces no way, and a made-up +z
    would pass the tracker's normal test against upward-facing observations."""
    v, f = sphere(1)
    v = np.vstack([v, [[5.0, 0, 0], [6.0, 0, 0], [7.0, 0, 0], [8.0, 0, 0]]])
    n0 = len(v) - 4
    f = np.vstack([f, [[n0 + 1, n0 + 2, n0 + 3]]])  # collinear: zero area
    n = vertex_normals(v, f)
    assert np.all(n[n0:] == 0.0)
    assert np.allclose(np.linalg.norm(n[:n0], axis=1), 1.0)


def test_vertex_normals_validate_their_input():
    with pytest.raises(ValueError, match="faces"):
        vertex_normals(np.zeros((3, 3)), np.zeros((1, 3)))


def test_cube_areas_normals_and_edges():
    m = trimesh.creation.box(extents=(2.0, 2.0, 2.0))
    v, f = np.asarray(m.vertices, float), np.asarray(m.faces, np.int64)
    assert face_areas(v, f).sum() == pytest.approx(24.0, abs=1e-12)  # 6 faces of 4 m^2
    fn = face_normals(v, f)
    centroid_dir = v[f].mean(axis=1)
    assert np.all(np.sum(fn * centroid_dir, axis=1) > 0)  # outward
    e = mesh_edges(f)
    assert len(e) == 18  # 12 cube edges + 6 face diagonals
    assert np.all(e[:, 0] < e[:, 1])
    # the same set as the straightforward unique over sorted pairs, in the same order
    ref = np.unique(np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1), axis=0)
    assert np.array_equal(e, ref)
    # Euler characteristic of a closed genus-0 surface: V - E + F = 2
    assert len(v) - len(e) + len(f) == 2
    assert mesh_edges(np.zeros((0, 3), np.int64)).shape == (0, 2)


def test_vertex_adjacency_of_a_tetrahedron():
    """Every pair of a tetrahedron's 4 vertices is an edge: adjacency = ones minus identity."""
    f = np.array([[0, 1, 2], [0, 3, 1], [1, 3, 2], [0, 2, 3]])
    a = vertex_adjacency(f, 5)  # vertex 4 is in no face
    want = np.zeros((5, 5))
    want[:4, :4] = 1 - np.eye(4)
    assert np.array_equal(a.toarray(), want) and a.has_sorted_indices
