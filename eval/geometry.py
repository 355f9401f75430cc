"""Ground-truth metrics: per-vertex error, symmetric surface distance, temporal jitter.

All distances are metres in the world frame; callers divide by ``subject_height`` for the
fraction-of-height figures. Correspondence between tracked and truth vertices is decided once,
at the first frame (``vertex_correspondence``), and kept for the whole sequence.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from mvtrack.checks import check_array
from mvtrack.eval.config import CORRESPONDENCES
from mvtrack.geometry import face_areas
from scipy.spatial import cKDTree

__all__ = [
    "subject_height",
    "vertex_correspondence",
    "vertex_errors",
    "sample_surface",
    "point_mesh_distance",
    "SurfaceDistance",
    "surface_distance",
    "acceleration",
    "Jitter",
    "jitter",
]

_K0 = 16  # nearest-centroid candidates tried first per point (fastest on body meshes)
_BATCH = 400_000  # (point, candidate triangle) pairs per batch: bounds the temporaries to ~30 MB each


def _mesh(vertices, faces, name: str) -> tuple[np.ndarray, np.ndarray]:
    v = check_array(vertices, f"{name} vertices", shape=(None, 3))
    f = check_array(faces, f"{name} faces", shape=(None, 3), dtype=np.int64)
    if f.shape[0] == 0:
        raise ValueError(f"{name} faces: the mesh has no triangles")
    if f.min() < 0 or f.max() >= v.shape[0]:
        raise ValueError(f"{name} faces: indices must lie in [0, {v.shape[0]}), got [{f.min()}, {f.max()}]")
    return v, f


def subject_height(truth_vertices: np.ndarray) -> float:
    """The subject's height: the z extent (metres, +z up) of the truth at its first frame.

    Parameters
    ----------
    truth_vertices : (V, 3) float64
        Truth vertices of frame 0 in world metres.
    """
    v = check_array(truth_vertices, "truth_vertices", shape=(None, 3))
    if v.shape[0] == 0:
        raise ValueError("truth_vertices: empty")
    h = float(v[:, 2].max() - v[:, 2].min())
    if h <= 0:
        raise ValueError("truth_vertices: zero z extent, the subject height is undefined")
    return h


def vertex_correspondence(
    tracked_vertices: np.ndarray,
    tracked_faces: np.ndarray,
    truth_vertices: np.ndarray,
    truth_faces: np.ndarray,
    *,
    method: str = "auto",
) -> tuple[np.ndarray, str]:
    """Which truth vertex each tracked vertex stands for.

    Parameters
    ----------
    tracked_vertices : (V, 3) float64
        The tracked mesh at the first evaluated frame (metres).
    tracked_faces : (F, 3) int64
    truth_vertices : (Vt, 3) float64
        The truth at the same frame (metres).
    truth_faces : (Ft, 3) int64
    method : {"auto", "identity", "nearest"}
        ``identity``: tracked vertex ``i`` is truth vertex ``i`` (needs ``V == Vt``).
        ``nearest``: the nearest truth vertex at this frame. ``auto``: identity when the vertex
        count and the faces are the truth's (the tracker's reference was the truth), else nearest.

    Returns
    -------
    index : (V,) int64
        ``truth_vertices[index[i]]`` corresponds to ``tracked_vertices[i]``.
    used : str
        ``"identity"`` or ``"nearest"``.
    """
    v, f = _mesh(tracked_vertices, tracked_faces, "tracked")
    vt, ft = _mesh(truth_vertices, truth_faces, "truth")
    if method not in CORRESPONDENCES:
        raise ValueError(f"method: expected one of {CORRESPONDENCES}, got {method!r}")
    same_topology = v.shape[0] == vt.shape[0] and f.shape == ft.shape and np.array_equal(f, ft)
    if method == "identity" or (method == "auto" and same_topology):
        if v.shape[0] != vt.shape[0]:
            raise ValueError(
                f"correspondence 'identity' needs the truth's vertex count: tracked has "
                f"{v.shape[0]} vertices, truth {vt.shape[0]}"
            )
        return np.arange(v.shape[0], dtype=np.int64), "identity"
    _, index = cKDTree(vt).query(v)
    return index.astype(np.int64), "nearest"


def vertex_errors(tracked: np.ndarray, truth: np.ndarray, index: np.ndarray) -> np.ndarray:
    """Distance of every tracked vertex to its truth vertex, per frame.

    Parameters
    ----------
    tracked : (T, V, 3) float64
        Tracked vertices (metres).
    truth : (T, Vt, 3) float64
        Truth vertices of the same frames (metres).
    index : (V,) int64
        From ``vertex_correspondence``.

    Returns
    -------
    (T, V) float64
        ``|tracked[t, i] - truth[t, index[i]]|`` in metres.
    """
    x = check_array(tracked, "tracked", shape=(None, None, 3))
    y = check_array(truth, "truth", shape=(x.shape[0], None, 3))
    idx = check_array(index, "index", shape=(x.shape[1],), dtype=np.int64)
    if idx.size and (idx.min() < 0 or idx.max() >= y.shape[1]):
        raise ValueError(f"index: must lie in [0, {y.shape[1]}), got [{idx.min()}, {idx.max()}]")
    return np.linalg.norm(x - y[:, idx], axis=2)


def sample_surface(vertices: np.ndarray, faces: np.ndarray, n: int, *, rng: np.random.Generator) -> np.ndarray:
    """Points uniformly distributed over a mesh's area.

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int64
    n : int
        Number of points.
    rng : numpy Generator

    Returns
    -------
    (n, 3) float64
        Points on the surface (metres).
    """
    v, f = _mesh(vertices, faces, "mesh")
    tri = v[f]
    area = face_areas(v, f)
    total = area.sum()
    if not total > 0:
        raise ValueError("mesh: zero surface area, cannot sample")
    pick = rng.choice(f.shape[0], size=n, p=area / total)
    r1 = np.sqrt(rng.random(n))
    r2 = rng.random(n)
    t = tri[pick]
    return (1 - r1)[:, None] * t[:, 0] + (r1 * (1 - r2))[:, None] * t[:, 1] + (r1 * r2)[:, None] * t[:, 2]


class _Triangles:
    """Per-triangle quantities of the point-triangle distance, computed once per mesh."""

    def __init__(self, tri: np.ndarray):
        self.a = tri[:, 0]
        self.e0 = tri[:, 1] - self.a
        self.e1 = tri[:, 2] - self.a
        self.e2 = tri[:, 2] - tri[:, 1]
        n = np.cross(self.e0, self.e1)
        nn = np.linalg.norm(n, axis=1)
        self.n = n / np.where(nn > 0, nn, 1.0)[:, None]
        self.d00 = np.einsum("ij,ij->i", self.e0, self.e0)
        self.d01 = np.einsum("ij,ij->i", self.e0, self.e1)
        self.d11 = np.einsum("ij,ij->i", self.e1, self.e1)
        den = self.d00 * self.d11 - self.d01**2
        with np.errstate(divide="ignore"):
            self.inv_den = np.where(den > 0, 1.0 / np.where(den > 0, den, 1.0), np.nan)  # NaN: degenerate
        tiny = np.finfo(float).tiny
        self.inv00 = 1.0 / np.maximum(self.d00, tiny)
        self.inv11 = 1.0 / np.maximum(self.d11, tiny)
        self.inv22 = 1.0 / np.maximum(np.einsum("ij,ij->i", self.e2, self.e2), tiny)

    def distance(self, p: np.ndarray, idx: np.ndarray) -> np.ndarray:
        """(N,) distance of points p (N, 3) to triangles idx (N,), pairwise.

        The closest point is the projection onto the plane when it falls inside the triangle,
        else the closest point of one of the three edges.
        """
        e0, e1 = self.e0[idx], self.e1[idx]
        w = p - self.a[idx]
        dot0 = np.einsum("ij,ij->i", w, e0)
        dot1 = np.einsum("ij,ij->i", w, e1)
        d01, inv = self.d01[idx], self.inv_den[idx]
        beta = (self.d11[idx] * dot0 - d01 * dot1) * inv
        gamma = (self.d00[idx] * dot1 - d01 * dot0) * inv
        inside = (beta >= 0) & (gamma >= 0) & (beta + gamma <= 1)  # False for degenerate (NaN)
        plane = np.abs(np.einsum("ij,ij->i", w, self.n[idx]))
        t = np.clip(dot0 * self.inv00[idx], 0.0, 1.0)
        r = w - t[:, None] * e0
        best = np.einsum("ij,ij->i", r, r)
        t = np.clip(dot1 * self.inv11[idx], 0.0, 1.0)
        r = w - t[:, None] * e1
        best = np.minimum(best, np.einsum("ij,ij->i", r, r))
        e2 = self.e2[idx]
        wb = w - e0
        t = np.clip(np.einsum("ij,ij->i", wb, e2) * self.inv22[idx], 0.0, 1.0)
        r = wb - t[:, None] * e2
        best = np.minimum(best, np.einsum("ij,ij->i", r, r))
        return np.where(inside, plane, np.sqrt(best))


def point_mesh_distance(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Exact distance from points to a triangle mesh's surface.

    Triangles are grouped by size (centroid-to-corner radius within a factor 2 of each other,
    the bulk of a regular mesh in one group). Within a group, the first candidates of a point
    are the ``k = 16`` triangles with the nearest centroids; if the best distance ``b`` found so
    far is not below ``d_k - R`` (``d_k`` the k-th centroid distance, ``R`` the group's largest
    radius), a non-candidate could be closer, and every triangle whose centroid lies within
    ``b + R`` is tested. The result is therefore exact, not a sampling estimate.

    Parameters
    ----------
    points : (N, 3) float64
        Query points (metres).
    vertices : (V, 3) float64
    faces : (F, 3) int64

    Returns
    -------
    (N,) float64
        Unsigned distances in metres.
    """
    p = check_array(points, "points", shape=(None, 3))
    v, f = _mesh(vertices, faces, "mesh")
    tri = v[f]
    centroid = tri.mean(axis=1)
    radius = np.linalg.norm(tri - centroid[:, None], axis=2).max(axis=1)
    r_ref = max(float(np.median(radius)), 1e-12)
    group = np.searchsorted(r_ref * 2.0 ** np.arange(1, 64), radius)
    prepared = _Triangles(tri)
    out = np.full(p.shape[0], np.inf)
    for g in np.unique(group):
        sel = np.nonzero(group == g)[0]
        _group_distance(p, prepared, sel, centroid[sel], float(radius[sel].max()), out)
    return out


def _group_distance(
    p: np.ndarray,
    tris: _Triangles,
    sel: np.ndarray,
    centroid: np.ndarray,
    radius: float,
    out: np.ndarray,
) -> None:
    """Lower ``out`` (N,) to the exact distance of each point to the triangles ``sel`` (G,)."""
    tree = cKDTree(centroid)
    n = sel.size
    k = min(_K0, n)
    unresolved = []
    step = max(1, _BATCH // k)
    for start in range(0, p.shape[0], step):
        idx = np.arange(start, min(start + step, p.shape[0]))
        dk, cand = tree.query(p[idx], k=k)
        dk = dk.reshape(idx.size, -1)
        d = tris.distance(np.repeat(p[idx], k, axis=0), sel[cand.ravel()]).reshape(idx.size, k)
        out[idx] = np.minimum(out[idx], d.min(axis=1))
        if k < n:
            unresolved.append(idx[out[idx] > dk[:, -1] - radius])
    todo = np.concatenate(unresolved) if unresolved else np.zeros(0, dtype=np.int64)
    # a closer triangle has its centroid within (best so far + radius): test exactly those
    for start in range(0, todo.size, 2048):
        idx = todo[start : start + 2048]
        balls = tree.query_ball_point(p[idx], r=out[idx] + radius)
        counts = np.fromiter((len(b) for b in balls), dtype=np.int64, count=len(balls))
        has = counts > 0
        if not has.any():
            continue
        d = tris.distance(np.repeat(p[idx], counts, axis=0), sel[np.concatenate(balls).astype(np.int64)])
        starts = (np.cumsum(counts) - counts)[has]
        out[idx[has]] = np.minimum(out[idx[has]], np.minimum.reduceat(d, starts))


@dataclass(frozen=True)
class SurfaceDistance:
    """Distances between two surfaces, each direction from area-uniform samples.

    Attributes
    ----------
    a_to_b : (N,) float64
        Distance of samples of surface A to surface B (metres).
    b_to_a : (N,) float64
        Distance of samples of surface B to surface A (metres).
    """

    a_to_b: np.ndarray
    b_to_a: np.ndarray

    @property
    def symmetric_mean(self) -> float:
        """Mean of the two directional means (metres)."""
        return 0.5 * (float(self.a_to_b.mean()) + float(self.b_to_a.mean()))

    @property
    def hausdorff(self) -> float:
        """Largest sampled distance in either direction (metres)."""
        return max(float(self.a_to_b.max()), float(self.b_to_a.max()))


def surface_distance(
    vertices_a: np.ndarray,
    faces_a: np.ndarray,
    vertices_b: np.ndarray,
    faces_b: np.ndarray,
    *,
    n_samples: int,
    rng: np.random.Generator,
) -> SurfaceDistance:
    """Symmetric surface distance: samples of each surface to the other surface (exactly).

    Parameters
    ----------
    vertices_a, vertices_b : (Va, 3), (Vb, 3) float64
        The two meshes (metres), e.g. tracked and truth of one frame.
    faces_a, faces_b : (Fa, 3), (Fb, 3) int64
    n_samples : int
        Samples per surface.
    rng : numpy Generator

    Returns
    -------
    SurfaceDistance
    """
    va, fa = _mesh(vertices_a, faces_a, "mesh A")
    vb, fb = _mesh(vertices_b, faces_b, "mesh B")
    sa = sample_surface(va, fa, n_samples, rng=rng)
    sb = sample_surface(vb, fb, n_samples, rng=rng)
    return SurfaceDistance(point_mesh_distance(sa, vb, fb), point_mesh_distance(sb, va, fa))


def acceleration(vertices: np.ndarray) -> np.ndarray:
    """Second differences over frames: ``x[t+1] - 2 x[t] + x[t-1]``.

    Parameters
    ----------
    vertices : (T, V, 3) float64
        A fixed-topology sequence (metres), consecutive frames.

    Returns
    -------
    (T-2, V, 3) float64
        Acceleration in metres per frame squared (multiply by fps² for m/s²), for frames 1..T-2.
    """
    x = check_array(vertices, "vertices", shape=(None, None, 3))
    if x.shape[0] < 3:
        raise ValueError(f"vertices: acceleration needs at least 3 frames, got {x.shape[0]}")
    return x[2:] - 2.0 * x[1:-1] + x[:-2]


@dataclass(frozen=True)
class Jitter:
    """Frame-to-frame acceleration of the tracked vertices compared with the truth's.

    Attributes
    ----------
    tracked : (T-2,) float64
        Mean over vertices of the tracked acceleration magnitude, per inner frame (m/frame²).
    truth : (T-2,) float64
        Same for the truth vertices the tracked ones correspond to.
    excess : (T-2,) float64
        Mean over vertices of ``|a_tracked - a_truth|`` (m/frame²): 0 for a perfect track,
        and what a tracker's jitter adds on top of the true motion.
    """

    tracked: np.ndarray
    truth: np.ndarray
    excess: np.ndarray


def jitter(tracked: np.ndarray, truth: np.ndarray, index: np.ndarray) -> Jitter:
    """Temporal jitter of a tracked sequence against the truth.

    Parameters
    ----------
    tracked : (T, V, 3) float64
        Tracked vertices of consecutive frames (metres), T >= 3.
    truth : (T, Vt, 3) float64
        Truth vertices of the same frames (metres).
    index : (V,) int64
        From ``vertex_correspondence``.

    Returns
    -------
    Jitter
    """
    x = check_array(tracked, "tracked", shape=(None, None, 3))
    y = check_array(truth, "truth", shape=(x.shape[0], None, 3))
    idx = check_array(index, "index", shape=(x.shape[1],), dtype=np.int64)
    ax = acceleration(x)
    ay = acceleration(y[:, idx])
    return Jitter(
        np.linalg.norm(ax, axis=2).mean(axis=1),
        np.linalg.norm(ay, axis=2).mean(axis=1),
        np.linalg.norm(ax - ay, axis=2).mean(axis=1),
    )
