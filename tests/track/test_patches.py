"""Patch invariants, blending weights and the rigidity energy (Eqs. 1, 2, 4)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
import trimesh
from mvtrack.geometry import mesh_edges, rotations_from_axis_angle, vertex_normals
from mvtrack.track.deform import (
    Motions,
    blend_normals,
    blend_vertices,
    blending_weights,
    rigidity_energy,
    rigidity_terms,
)
from mvtrack.track.patches import grow_patches
from scipy.sparse import csgraph
from scipy.spatial.transform import Rotation


def two_spheres():
    """Two disjoint icospheres in one mesh (two connected components)."""
    a = trimesh.creation.icosphere(subdivisions=3, radius=0.3)
    b = trimesh.creation.icosphere(subdivisions=2, radius=0.2)
    v = np.concatenate([a.vertices, b.vertices + [1.0, 0.0, 0.0]])
    f = np.concatenate([a.faces, b.faces + len(a.vertices)]).astype(np.int64)
    comp = np.r_[np.zeros(len(a.vertices), int), np.ones(len(b.vertices), int)]
    return v, f, comp


def adjacency(n, edges):
    i, j = edges[:, 0], edges[:, 1]
    return sp.csr_matrix((np.ones(2 * len(i)), (np.r_[i, j], np.r_[j, i])), shape=(n, n))


@pytest.mark.parametrize("size", [1, 2, 4])
def test_patch_invariants(size):
    v, f, comp = two_spheres()
    p = grow_patches(v, f, size=size)
    n = len(v)
    # each vertex in exactly one patch
    assert p.labels.shape == (n,) and p.labels.min() == 0 and p.labels.max() == p.n_patches - 1
    assert np.array_equal(np.sort(p.members), np.arange(n))
    assert np.all(p.labels[p.members[p.members_ptr[:-1]]] == np.arange(p.n_patches))
    edges = mesh_edges(f)
    for k in range(p.n_patches):
        verts = p.members[p.members_ptr[k]:p.members_ptr[k + 1]]
        # never two components
        assert len(np.unique(comp[verts])) == 1
        # connected, and radius <= S hops from the seed inside the patch
        inside = np.isin(edges, verts).all(axis=1)
        sub = adjacency(n, edges[inside])[verts][:, verts]
        seed = int(np.flatnonzero(verts == p.seeds[k])[0])
        hops = csgraph.shortest_path(sub, unweighted=True, indices=seed)
        assert np.all(np.isfinite(hops)), "patch not connected"
        assert hops.max() <= size
    # neighbours: exactly the patch pairs joined by a mesh edge
    pl = np.sort(p.labels[edges], axis=1)
    expected = np.unique(pl[pl[:, 0] != pl[:, 1]], axis=0)
    assert np.array_equal(p.neighbours, expected)
    # centres are the patch means
    k = 3
    assert np.allclose(p.centres[k], v[p.labels == k].mean(axis=0))


def test_patch_size_matches_design():
    # DESIGN.md: S = 4 gives about 26 vertices and 6 neighbours per patch on an even mesh
    m = trimesh.creation.icosphere(subdivisions=4)
    p = grow_patches(np.asarray(m.vertices), np.asarray(m.faces, dtype=np.int64), size=4)
    assert 18 <= p.sizes.mean() <= 40
    assert 4.5 <= p.degrees.mean() <= 7.5


def test_isolated_vertex_gets_its_own_patch():
    v, f, _ = two_spheres()
    v = np.concatenate([v, [[5.0, 5.0, 5.0]]])
    p = grow_patches(v, f, size=3)
    assert np.sum(p.labels == p.labels[-1]) == 1


def test_bad_size_is_refused():
    v, f, _ = two_spheres()
    with pytest.raises(ValueError, match="size"):
        grow_patches(v, f, size=0)


def test_blending_weights_sum_to_one_over_own_and_neighbours():
    v, f, _ = two_spheres()
    p = grow_patches(v, f, size=3)
    b = blending_weights(v, p, width=0.1)
    sums = np.bincount(b.vertex, weights=b.weight, minlength=len(v))
    assert np.allclose(sums, 1.0, atol=1e-12)
    assert np.all(b.weight > 0)
    # support of v: its own patch and that patch's neighbours, each once
    k = p.labels[0]
    support = set(b.patch[b.vertex == 0])
    assert support == {k} | set(p.adj[p.adj_ptr[k]:p.adj_ptr[k + 1]])
    assert np.count_nonzero(b.own) == len(v)


def test_rigid_motion_has_zero_rigidity_and_blends_rigidly():
    v, f, _ = two_spheres()
    p = grow_patches(v, f, size=3)
    b = blending_weights(v, p, width=0.1)
    terms = rigidity_terms(p, b)
    R = Rotation.from_rotvec([0.3, -0.5, 0.2]).as_matrix()
    t = np.array([0.1, -0.2, 0.3])
    rigid = Motions(np.repeat(R[None], p.n_patches, axis=0), p.centres @ R.T + t)
    # tolerance: float64 round-off on 1 m coordinates
    assert rigidity_energy(v, p.centres, rigid, terms) < 1e-20
    assert np.allclose(blend_vertices(v, p.centres, rigid, b), v @ R.T + t, atol=1e-12)
    n0 = vertex_normals(v, f)
    assert np.allclose(blend_normals(n0, rigid, b), n0 @ R.T, atol=1e-12)
    # a non-rigid motion (one patch turned) costs rigidity
    rot = rigid.rotations.copy()
    rot[0] = rotations_from_axis_angle(np.array([[0.0, 0.0, 0.2]]))[0] @ rot[0]
    assert rigidity_energy(v, p.centres, Motions(rot, rigid.centres), terms) > 1e-6


def test_axis_angle_matches_scipy():
    w = np.array([[0.0, 0.0, 0.0], [1e-10, 0, 0], [0.3, -1.2, 2.0], [np.pi, 0, 0]])
    assert np.allclose(rotations_from_axis_angle(w), Rotation.from_rotvec(w).as_matrix(),
                       atol=1e-12)
