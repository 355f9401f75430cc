"""Triangle-mesh primitives: face normals and areas, vertex normals, the edge list and graph."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from mvtrack.checks import check_array

__all__ = ["face_normals", "face_areas", "vertex_normals", "mesh_edges", "vertex_adjacency"]


def face_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F, 3) float64 face normals, *not* normalised: length = twice the face's area.

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int64
        Counter-clockwise seen from outside, so the normals point outward.
    """
    v0 = vertices[faces[:, 0]]
    return np.cross(vertices[faces[:, 1]] - v0, vertices[faces[:, 2]] - v0)


def face_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F,) float64 face areas (square units of ``vertices``)."""
    return 0.5 * np.linalg.norm(face_normals(vertices, faces), axis=1)


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals.

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int64
        Counter-clockwise seen from outside.

    Returns
    -------
    (V, 3) float64
        Unit normals, outward for outward-wound faces. A vertex in no face, or only in faces of
        zero area, has no orientation and gets the zero vector: it is never taken for a surface
        facing some arbitrary way (the tracker's normal test rejects it, sampled normals ignore it).
    """
    v = check_array(vertices, "vertices", shape=(None, 3))
    f = check_array(faces, "faces", shape=(None, 3), dtype=np.int64)
    fn = face_normals(v, f)  # length = 2 * area: area weighting for free
    n = np.zeros_like(v)
    for a in range(3):
        for corner in range(3):
            n[:, a] += np.bincount(f[:, corner], weights=fn[:, a], minlength=len(v))
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return n / np.where(length > 0, length, 1.0)


def mesh_edges(faces: np.ndarray) -> np.ndarray:
    """Unique undirected edges of a triangle mesh.

    Parameters
    ----------
    faces : (F, 3) int64

    Returns
    -------
    (E, 2) int64
        Each edge once, smaller index first, sorted lexicographically.
    """
    faces = np.asarray(faces, dtype=np.int64)
    if faces.size == 0:
        return np.zeros((0, 2), dtype=np.int64)
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    lo, hi = e.min(axis=1), e.max(axis=1)
    n = int(hi.max()) + 1
    key = np.unique(lo * n + hi)  # 1-D unique: much faster than unique(axis=0), same order
    return np.stack([key // n, key % n], axis=1)


def vertex_adjacency(faces: np.ndarray, n_vertices: int) -> sp.csr_matrix:
    """(V, V) symmetric 0/1 adjacency of the mesh's edge graph (canonical CSR: sorted indices).

    Parameters
    ----------
    faces : (F, 3) int64
    n_vertices : int
        V (vertices in no face are rows of zeros).
    """
    e = mesh_edges(faces)
    adj = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n_vertices, n_vertices))
    return (adj + adj.T).tocsr()


def graph_laplacian(faces: np.ndarray, n_vertices: int) -> sp.csr_matrix:
    """(V, V) graph Laplacian of the mesh's edge graph: degree minus ``vertex_adjacency``."""
    adj = vertex_adjacency(faces, n_vertices)
    return (sp.diags(np.asarray(adj.sum(axis=1)).ravel()) - adj).tocsr()
