"""A watertight human-like body mesh in rest pose, with linear-blend-skinning weights.

The body is an implicit surface: tapered capsules along the bones and ellipsoids for pelvis,
chest and head, fused with a smooth minimum. Marching cubes on a grid gives a closed surface,
which is remeshed isotropically to about 5k vertices (even triangles suit the tracker's
patches). Skinning weights are a soft-min over the distance to each bone, normalised by the
bone's radius, then smoothed over the mesh so joints bend without creases.
"""

from __future__ import annotations

import functools

import numpy as np
import pymeshlab
from mvtrack.data_synth.skeleton import JOINT_INDEX, JOINTS, REST_JOINTS
from mvtrack.geometry import vertex_adjacency
from skimage.measure import marching_cubes

__all__ = ["BodyMesh", "body_mesh", "skin"]

_BLEND = 0.025  # metres: smooth-union radius between parts
_GRID = 0.012  # metres: marching-cubes spacing before remeshing
_TARGET_VERTICES = 5300

# (joint a, joint b, radius at a, radius at b): tapered capsules; the bone is a -> b
_CAPSULES = (
    ("neck", "head", 0.055, 0.05),
    ("l_shoulder", "l_elbow", 0.052, 0.042),
    ("l_elbow", "l_wrist", 0.041, 0.030),
    ("l_wrist", "l_hand", 0.031, 0.026),
    ("r_shoulder", "r_elbow", 0.052, 0.042),
    ("r_elbow", "r_wrist", 0.041, 0.030),
    ("r_wrist", "r_hand", 0.031, 0.026),
    ("l_hip", "l_knee", 0.080, 0.052),
    ("l_knee", "l_ankle", 0.052, 0.036),
    ("l_ankle", "l_toe", 0.040, 0.030),
    ("r_hip", "r_knee", 0.080, 0.052),
    ("r_knee", "r_ankle", 0.052, 0.036),
    ("r_ankle", "r_toe", 0.040, 0.030),
    ("spine", "chest", 0.12, 0.13),
    ("chest", "l_shoulder", 0.07, 0.055),
    ("chest", "r_shoulder", 0.07, 0.055),
)
# (joint that carries it, centre, radii): ellipsoids
_ELLIPSOIDS = (
    ("pelvis", (0.0, 0.0, 0.96), (0.165, 0.115, 0.13)),
    ("chest", (0.0, 0.0, 1.32), (0.175, 0.115, 0.17)),
    ("head", (0.0, -0.012, 1.635), (0.083, 0.098, 0.112)),
)

# bones for skinning: (joint that drives the bone, from, to, radius)
_BONES = (
    ("pelvis", "pelvis", "spine", 0.15),
    ("spine", "spine", "chest", 0.13),
    ("chest", "chest", "neck", 0.15),
    ("neck", "neck", "head", 0.05),
    ("head", "head", "head", 0.10),
    ("l_shoulder", "l_shoulder", "l_elbow", 0.05),
    ("l_elbow", "l_elbow", "l_wrist", 0.04),
    ("l_wrist", "l_wrist", "l_hand", 0.03),
    ("r_shoulder", "r_shoulder", "r_elbow", 0.05),
    ("r_elbow", "r_elbow", "r_wrist", 0.04),
    ("r_wrist", "r_wrist", "r_hand", 0.03),
    ("l_hip", "l_hip", "l_knee", 0.07),
    ("l_knee", "l_knee", "l_ankle", 0.05),
    ("l_ankle", "l_ankle", "l_toe", 0.04),
    ("r_hip", "r_hip", "r_knee", 0.07),
    ("r_knee", "r_knee", "r_ankle", 0.05),
    ("r_ankle", "r_ankle", "r_toe", 0.04),
)


class BodyMesh:
    """Rest-pose body: ``vertices (V, 3) float64`` metres, ``faces (F, 3) int64`` outward,
    ``weights (V, J) float64`` skinning weights (rows sum to 1)."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, weights: np.ndarray):
        self.vertices = vertices
        self.faces = faces
        self.weights = weights
        for a in (vertices, faces, weights):
            a.setflags(write=False)


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance of points (N, 3) to segment a-b and the segment parameter in [0, 1]."""
    ab = b - a
    L2 = float(ab @ ab)
    s = np.zeros(p.shape[0]) if L2 == 0.0 else np.clip((p - a) @ ab / L2, 0.0, 1.0)
    return np.linalg.norm(p - a - s[:, None] * ab, axis=1), s


def _smin(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    """Polynomial smooth minimum (blends surfaces within ``k`` of each other)."""
    h = np.clip(0.5 + 0.5 * (b - a) / k, 0.0, 1.0)
    return b * (1 - h) + a * h - k * h * (1 - h)


def _capsule(points, ja, jb, ra, rb):
    dist, s = _segment_distance(points, REST_JOINTS[JOINT_INDEX[ja]], REST_JOINTS[JOINT_INDEX[jb]])
    return dist - (ra + (rb - ra) * s)


def _ellipsoid(points, c, r):
    q = (points - np.asarray(c)) / np.asarray(r)
    return (np.linalg.norm(q, axis=1) - 1.0) * min(r)


def _primitives():
    """(bounding box lo, hi, signed-distance function) of every body part."""
    out = []
    for ja, jb, ra, rb in _CAPSULES:
        a, b = REST_JOINTS[JOINT_INDEX[ja]], REST_JOINTS[JOINT_INDEX[jb]]
        r = max(ra, rb)
        out.append((np.minimum(a, b) - r, np.maximum(a, b) + r,
                    functools.partial(_capsule, ja=ja, jb=jb, ra=ra, rb=rb)))
    for _, c, r in _ELLIPSOIDS:
        out.append((np.asarray(c) - r, np.asarray(c) + r, functools.partial(_ellipsoid, c=c, r=r)))
    return out


def _marching_cubes() -> tuple[np.ndarray, np.ndarray]:
    """Closed rest-pose surface from the smooth union of the parts, on a grid."""
    lo = np.array([-0.72, -0.22, -0.02])
    hi = np.array([0.72, 0.16, 1.78])
    n = np.ceil((hi - lo) / _GRID).astype(int) + 1
    # Far from every part the field only needs its sign: cap it, and evaluate each part in its
    # own box (grown by the blend radius), which is ~10x cheaper than the whole grid.
    cap = 4 * _GRID + _BLEND
    sdf = np.full(tuple(n), cap)
    for plo, phi, fn in _primitives():
        i0 = np.maximum(np.floor((plo - cap - lo) / _GRID).astype(int), 0)
        i1 = np.minimum(np.ceil((phi + cap - lo) / _GRID).astype(int) + 1, n)
        axes = [lo[k] + _GRID * np.arange(i0[k], i1[k]) for k in range(3)]
        X, Y, Z = np.meshgrid(*axes, indexing="ij")
        d = fn(np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)).reshape(X.shape)
        box = tuple(slice(i0[k], i1[k]) for k in range(3))
        sdf[box] = _smin(sdf[box], np.minimum(d, cap), _BLEND)
    # sdf is negative inside: 'descent' winds the faces outward
    verts, faces, _, _ = marching_cubes(sdf, level=0.0, spacing=(_GRID,) * 3, gradient_direction="descent")
    return verts.astype(np.float64) + lo, faces.astype(np.int64)


def _remesh(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=vertices, face_matrix=faces.astype(np.int32)))
    area = float(np.linalg.norm(np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]],
                                         vertices[faces[:, 2]] - vertices[faces[:, 0]]), axis=1).sum() / 2)
    # equilateral triangles, F = 2V: area = 2V * sqrt(3)/4 * L^2
    edge = np.sqrt(area / (_TARGET_VERTICES * np.sqrt(3) / 2))
    ms.meshing_isotropic_explicit_remeshing(iterations=6, targetlen=pymeshlab.PureValue(edge),
                                            featuredeg=180.0)
    m = ms.current_mesh()
    return np.asarray(m.vertex_matrix(), dtype=np.float64), np.asarray(m.face_matrix(), dtype=np.int64)


def _vertex_adjacency_mean(values: np.ndarray, faces: np.ndarray, n_vertices: int, iterations: int) -> np.ndarray:
    A = vertex_adjacency(faces, n_vertices)
    deg = np.asarray(A.sum(axis=1)).ravel()
    for _ in range(iterations):
        values = 0.5 * values + 0.5 * (A @ values) / deg[:, None]
    return values


def _weights(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    J = len(JOINTS)
    cost = np.full((vertices.shape[0], len(_BONES)), np.inf)
    for b, (_, ja, jb, r) in enumerate(_BONES):
        dist, _ = _segment_distance(vertices, REST_JOINTS[JOINT_INDEX[ja]], REST_JOINTS[JOINT_INDEX[jb]])
        cost[:, b] = dist / r
    # soft-min over normalised distance: rigid far from joints, blended near them
    w_bone = np.exp(-8.0 * (cost - cost.min(axis=1, keepdims=True)))
    w_bone[w_bone < 1e-3] = 0.0
    w = np.zeros((vertices.shape[0], J))
    for b, (joint, _, _, _) in enumerate(_BONES):
        w[:, JOINT_INDEX[joint]] += w_bone[:, b]
    w /= w.sum(axis=1, keepdims=True)
    w = _vertex_adjacency_mean(w, faces, vertices.shape[0], iterations=4)
    return w / w.sum(axis=1, keepdims=True)


@functools.lru_cache(maxsize=1)
def body_mesh() -> BodyMesh:
    """The rest-pose body (cached; deterministic).

    Returns
    -------
    BodyMesh
        About 5k vertices, watertight, faces counter-clockwise seen from outside, lowest point
        near z = 0 (floor), about 1.75 m tall.
    """
    v, f = _marching_cubes()
    v, f = _remesh(v, f)
    return BodyMesh(v, f, _weights(v, f))


def skin(body: BodyMesh, rotations: np.ndarray, translations: np.ndarray) -> np.ndarray:
    """Linear blend skinning.

    Parameters
    ----------
    body : BodyMesh
    rotations : (T, J, 3, 3) float64
    translations : (T, J, 3) float64
        Joint transforms from ``skeleton.forward_kinematics``.

    Returns
    -------
    (T, V, 3) float64
        Posed vertices, metres, world.
    """
    # blend 3x4 matrices per vertex, then apply: (T, V, 3, 4)
    M = np.concatenate([rotations, translations[..., None]], axis=-1)
    Mv = np.einsum("vj,tjab->tvab", body.weights, M, optimize=True)
    return np.einsum("tvab,vb->tva", Mv[..., :3], body.vertices, optimize=True) + Mv[..., 3]
