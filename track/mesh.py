"""The reference mesh handed to the tracker, and the mesh helpers the tracker needs.

Pure arrays: the mean edge length (normals and edges come from ``mvtrack.geometry``), which sets every
length scale of the tracker (patch blending width, initial sigma, convergence threshold).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from mvtrack.checks import check_array
from mvtrack.geometry import mesh_edges, vertex_normals

__all__ = ["Reference", "mean_edge_length"]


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


def mean_edge_length(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Mean length (metres) of the unique edges of the mesh."""
    e = mesh_edges(faces)
    return float(np.linalg.norm(vertices[e[:, 0]] - vertices[e[:, 1]], axis=1).mean())
