"""The reference mesh of a sequence: frame 0's reconstruction decimated, or a user template
fitted to frame 0. Arrays in, arrays out (no files).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from checks import check_array
from track.config import TrackConfig
from track.mesh import Reference, edges_of

__all__ = ["decimate", "reference_from_mesh", "template_reference", "check_manifold"]


def check_manifold(faces: np.ndarray, *, name: str = "mesh") -> None:
    """Raise ValueError unless every edge is shared by at most two faces, consistently wound."""
    f = np.asarray(faces, dtype=np.int64)
    directed = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    _, counts = np.unique(directed, axis=0, return_counts=True)
    if np.any(counts > 1):
        raise ValueError(f"{name}: not an oriented manifold ({int(np.sum(counts > 1))} directed edge(s) "
                         "used twice: non-manifold edges or inconsistent winding)")
    undirected = np.sort(directed, axis=1)
    _, ucounts = np.unique(undirected, axis=0, return_counts=True)
    if np.any(ucounts > 2):
        raise ValueError(f"{name}: not a manifold ({int(np.sum(ucounts > 2))} edge(s) shared by more than two faces)")


def decimate(vertices: np.ndarray, faces: np.ndarray, *, target_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """Quadric edge-collapse decimation (pymeshlab) to about ``target_vertices`` vertices.

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int64
    target_vertices : int

    Returns
    -------
    vertices : (V', 3) float64
    faces : (F', 3) int64
        Orientation and topology preserved; unreferenced vertices removed. Returned unchanged
        when the mesh already has no more than ``target_vertices`` vertices.
    """
    v = check_array(vertices, "vertices", shape=(None, 3))
    f = check_array(faces, "faces", shape=(None, 3), dtype=np.int64)
    if len(v) <= target_vertices:
        return v, f
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=v, face_matrix=f.astype(np.int32)))
    # closed meshes have F ~ 2V: aim the face count at twice the vertex target
    ms.meshing_decimation_quadric_edge_collapse(targetfacenum=int(2 * target_vertices), preservetopology=True,
                                                preservenormal=True, qualitythr=0.5, optimalplacement=True,
                                                planarquadric=True)
    ms.meshing_remove_unreferenced_vertices()
    m = ms.current_mesh()
    return np.asarray(m.vertex_matrix(), dtype=np.float64), np.asarray(m.face_matrix(), dtype=np.int64)


def reference_from_mesh(vertices: np.ndarray, faces: np.ndarray, *, target_vertices: int = 5000) -> Reference:
    """The reference from a frame's reconstruction: decimated to ``target_vertices``."""
    v, f = decimate(vertices, faces, target_vertices=target_vertices)
    return Reference(v, f)


def _kabsch(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    cs, cd = src.mean(0), dst.mean(0)
    u, _, vt = np.linalg.svd((src - cs).T @ (dst - cd))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    R = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return R, cd - R @ cs


def template_reference(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray, normals: np.ndarray, *,
                       config: TrackConfig | None = None, max_offset: float = 0.25,
                       icp_iters: int = 30) -> Reference:
    """A user template fitted to frame 0's observations: rigid ICP, then one EM tracking pass.

    Parameters
    ----------
    vertices : (V, 3) float64
        The template, world frame, metres, roughly where the subject is at frame 0.
    faces : (F, 3) int64
        An oriented manifold.
    points, normals : (M, 3) float64
        Frame 0's observations.
    max_offset : float
        Refuse a template whose mean distance to the data, before fitting, exceeds this
        fraction of the data's bounding-box diagonal (it is not where the subject is).

    Raises
    ------
    ValueError
        Non-finite vertices, not a manifold, or too far from the data (the message says which).
    """
    from track.em import Tracker  # late: em imports this module's neighbours

    v = check_array(vertices, "template vertices", shape=(None, 3))
    f = check_array(faces, "template faces", shape=(None, 3), dtype=np.int64)
    p = check_array(points, "points", shape=(None, 3))
    n = check_array(normals, "normals", shape=(len(p), 3))
    check_manifold(f, name="template")
    if len(edges_of(f)) == 0:
        raise ValueError("template: has no edges")
    diag = float(np.linalg.norm(p.max(0) - p.min(0)))
    tree = cKDTree(p)
    d0 = float(tree.query(v)[0].mean())
    if d0 > max_offset * diag:
        raise ValueError(f"template: mean distance {d0:.3f} m to the frame-0 data exceeds {max_offset:g} x the "
                         f"data's size ({diag:.3f} m); place the template where the subject is")
    x = v.copy()
    for _ in range(icp_iters):
        _, idx = tree.query(x)
        R, t = _kabsch(x, p[idx])
        x = x @ R.T + t
    fitted = Tracker(Reference(x, f), config).track_frame(p, n)
    return Reference(fitted.vertices, f)
