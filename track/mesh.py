"""The reference mesh handed to the tracker, and the mesh helpers the tracker needs.

Pure arrays: vertex normals, the unique edge list and the mean edge length, which sets every
length scale of the tracker (patch blending width, initial sigma, convergence threshold).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from mvtrack.checks import check_array

__all__ = ["Reference", "edges_of", "mean_edge_length", "vertex_normals"]


@dataclass(frozen=True)
class Reference:
    """The mesh that is deformed to follow the observations; its topology never changes.

    Attributes
    ----------
    vertices : (V, 3) float64
        Reference pose x0, world frame, metres.
    faces : (F, 3) int64
        Triangles indexing ``vertices``, counter-clockwise seen from outside.
    """

    vertices: np.ndarray
    faces: np.ndarray

    def __post_init__(self) -> None:
        v = check_array(self.vertices, "reference.vertices", shape=(None, 3))
        f = check_array(self.faces, "reference.faces", shape=(None, 3), dtype=np.int64)
        if len(v) < 4 or len(f) < 1:
            raise ValueError(
                f"reference: expected a mesh with >= 4 vertices and >= 1 face, "
                f"got {len(v)} vertices and {len(f)} faces"
            )
        if f.min() < 0 or f.max() >= len(v):
            raise ValueError(
                f"reference.faces: indices must lie in [0, {len(v)}), got [{f.min()}, {f.max()}]"
            )
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "faces", f)

    @property
    def normals(self) -> np.ndarray:
        """(V, 3) float64 unit area-weighted vertex normals of the reference pose."""
        return vertex_normals(self.vertices, self.faces)


def edges_of(faces: np.ndarray) -> np.ndarray:
    """Unique undirected edges of a triangle mesh.

    Parameters
    ----------
    faces : (F, 3) int64

    Returns
    -------
    (E, 2) int64
        Each edge once, smaller index first, sorted.
    """
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    e = np.sort(e, axis=1)
    return np.unique(e, axis=0)


def mean_edge_length(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Mean length (metres) of the unique edges of the mesh."""
    e = edges_of(faces)
    return float(np.linalg.norm(vertices[e[:, 0]] - vertices[e[:, 1]], axis=1).mean())


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals.

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int64, counter-clockwise seen from outside.

    Returns
    -------
    (V, 3) float64
        Unit normals; a vertex in no face (or only degenerate faces) gets (0, 0, 1).
    """
    v0, v1, v2 = (vertices[faces[:, j]] for j in range(3))
    fn = np.cross(v1 - v0, v2 - v0)  # length = 2 * area: area weighting for free
    n = np.zeros_like(vertices)
    for j in range(3):
        for a in range(3):
            n[:, a] += np.bincount(faces[:, j], weights=fn[:, a], minlength=len(vertices))
    norm = np.linalg.norm(n, axis=1)
    bad = norm < 1e-300
    n[bad] = (0.0, 0.0, 1.0)
    norm[bad] = 1.0
    return n / norm[:, None]
