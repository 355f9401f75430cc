"""Per-frame surface detail: the tracked mesh pulled onto its own frame's visual hull.

The EM (and the silhouette refinement) move patches of the reference rigidly, so the tracked
mesh keeps the reference's shape up to patch motions. A visual hull from a few cameras is not a
rigidly moving shape: its phantom volume depends on where the subject stands relative to the
cameras, and a rubber mask or clothing changes shape. Measured on the 4-camera studio set
(docs/tracking.md): the EM mesh of frame 420 lies 4.4 mm from that frame's hull on average
(0.9 mm in frame 0) and its silhouette error is 5.0% against the hull's 1.8%.

This step offsets each vertex along its normal onto the hull's surface, by least squares over
point-to-plane rows from both sides, within ``max_distance``: each vertex towards the plane of
its nearest hull vertex whose normal agrees, and each hull vertex pulling its nearest compatible
mesh vertex (so hull parts the mesh does not cover yet attract it too). The offsets are
smoothed over the mesh by a graph Laplacian (vertices without a match take their neighbours'
offsets) and the step is repeated ``iterations`` times.

It changes the output mesh only: the next frame starts from the patch motions, so what it adds
cannot accumulate over the sequence, and the faces are the reference's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.spatial import cKDTree

from checks import check_array, check_positive
from track.mesh import edges_of, mean_edge_length, vertex_normals

__all__ = ["DetailConfig", "SurfaceDetail", "surface_detail"]

_NEIGHBOURS = 8  # hull vertices examined per mesh vertex for a compatible normal
_TIE = 1e-6  # keeps (W + lambda L) definite on components without any match (offset 0 there)


@dataclass(frozen=True)
class DetailConfig:
    """Options of the per-frame surface detail (``track.detail``).

    Attributes
    ----------
    enabled : bool
        Apply it to every tracked frame (the default). Measured on the 60-frame dancer (8
        cameras): silhouette error 5.3% -> 2.3%, distance to the true surface 5.6 -> 4.8 mm,
        vertex error unchanged, 0.9 mm more frame-to-frame jitter (docs/tracking.md).
    iterations : int
        Match-and-offset rounds (normals and matches are recomputed each round).
    smoothness : float
        Weight of the Laplacian term against the unit data term per matched vertex: larger keeps
        the offsets smoother (fewer single-vertex spikes), smaller follows the hull closer.
    max_distance : float
        A hull vertex farther than this (multiples of the mesh's mean edge length) is no match;
        also the largest offset per round.
    normal_threshold : float
        A hull vertex and a mesh vertex match when their normals' dot product exceeds this.
    """

    enabled: bool = True
    iterations: int = 2
    smoothness: float = 0.1
    max_distance: float = 1.0
    normal_threshold: float = 0.5

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise ValueError(f"enabled: expected true or false, got {self.enabled!r}")
        if isinstance(self.iterations, bool) or not isinstance(self.iterations, int) or self.iterations < 1:
            raise ValueError(f"iterations: expected an integer >= 1, got {self.iterations!r}")
        check_positive(self.smoothness, "smoothness")
        check_positive(self.max_distance, "max_distance")
        if not 0.0 < self.normal_threshold < 1.0:
            raise ValueError(f"normal_threshold: expected a cosine in (0, 1), got {self.normal_threshold!r}")


def _laplacian(faces: np.ndarray, n: int) -> sp.csr_matrix:
    """(n, n) graph Laplacian (degree minus adjacency) of the mesh's edges."""
    e = edges_of(faces)
    adj = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    adj = (adj + adj.T).tocsr()
    return (sp.diags(np.asarray(adj.sum(axis=1)).ravel()) - adj).tocsr()


class SurfaceDetail:
    """The detail step for one fixed topology, its Laplacian built once (the track stage keeps
    one per sequence).

    Parameters
    ----------
    faces : (F, 3) int64
        The reference's faces.
    n_vertices : int
    mean_edge : float
        Metres; ``max_distance`` is in multiples of it.
    config : DetailConfig, optional
    """

    def __init__(self, faces: np.ndarray, n_vertices: int, mean_edge: float, *,
                 config: DetailConfig | None = None) -> None:
        self.config = config or DetailConfig()
        self.faces = check_array(faces, "faces", shape=(None, 3), dtype=np.int64)
        if self.faces.size and (self.faces.min() < 0 or self.faces.max() >= n_vertices):
            raise ValueError(f"faces: indices must lie in [0, {n_vertices})")
        check_positive(mean_edge, "mean_edge")
        self.n = int(n_vertices)
        self.reach = self.config.max_distance * float(mean_edge)
        self.smooth = (self.config.smoothness * _laplacian(self.faces, self.n)
                       + _TIE * sp.identity(self.n)).tocsr()

    def __call__(self, vertices: np.ndarray, target_vertices: np.ndarray,
                 target_normals: np.ndarray) -> np.ndarray:
        """The displaced (V, 3) float64 vertices (see ``surface_detail``)."""
        v = check_array(vertices, "vertices", shape=(self.n, 3))
        p = check_array(target_vertices, "target_vertices", shape=(None, 3))
        nrm = check_array(target_normals, "target_normals", shape=(p.shape[0], 3))
        if len(p) == 0:
            raise ValueError("target_vertices: the target surface has no vertices")
        return self._run(v, p, nrm)

    def _run(self, v: np.ndarray, p: np.ndarray, nrm: np.ndarray) -> np.ndarray:
        cfg, n = self.config, self.n
        hull_tree = cKDTree(p)
        x = v.copy()
        for _ in range(cfg.iterations):
            normals = vertex_normals(x, self.faces)
            # rows (c, b): the plane of hull point y is reached from vertex i by the offset s
            # along the vertex normal when c s = b, c = n_y . n_i, b = n_y . (y - x_i)
            hit, j = _nearest_compatible(x, normals, hull_tree, nrm, self.reach, cfg.normal_threshold)
            c = np.where(hit, np.einsum("vc,vc->v", nrm[j], normals), 0.0)
            b = np.where(hit, np.einsum("vc,vc->v", p[j] - x, nrm[j]), 0.0)
            diag, rhs = c * c, c * b
            # and from the hull's side: each hull vertex pulls its nearest compatible mesh
            # vertex, so hull parts the mesh does not reach yet still attract it; a mesh vertex
            # takes the mean of its hull rows (there are ~N/V of them) to weigh both sides alike
            hit2, i = _nearest_compatible(p, nrm, cKDTree(x), normals, self.reach, cfg.normal_threshold)
            i, q, qn = i[hit2], p[hit2], nrm[hit2]
            c2 = np.einsum("yc,yc->y", qn, normals[i])
            b2 = np.einsum("yc,yc->y", q - x[i], qn)
            count = np.maximum(np.bincount(i, minlength=n), 1)
            diag = diag + np.bincount(i, c2 * c2, minlength=n) / count
            rhs = rhs + np.bincount(i, c2 * b2, minlength=n) / count
            offset = _solve_spd(sp.diags(diag) + self.smooth, rhs, diag + self.smooth.diagonal())
            x = x + np.clip(offset, -self.reach, self.reach)[:, None] * normals
        return x


def _solve_spd(a: sp.spmatrix, b: np.ndarray, diagonal: np.ndarray) -> np.ndarray:
    """Jacobi-preconditioned conjugate gradients (the matrix is SPD and diagonally dominant
    where matched: ~10x faster than a sparse LU here); LU if CG does not converge."""
    inv = 1.0 / np.maximum(diagonal, _TIE)
    x, info = spla.cg(a, b, rtol=1e-8, atol=0.0, maxiter=500, M=sp.diags(inv))
    return x if info == 0 else spla.spsolve(a.tocsc(), b)


def surface_detail(vertices: np.ndarray, faces: np.ndarray, target_vertices: np.ndarray,
                   target_normals: np.ndarray, *, config: DetailConfig | None = None) -> np.ndarray:
    """Offset a mesh's vertices along their normals onto a target surface.

    Parameters
    ----------
    vertices : (V, 3) float64
        The tracked mesh (metres).
    faces : (F, 3) int64
        Its faces (unchanged by this step).
    target_vertices : (N, 3) float64
        Vertices of the frame's visual hull mesh (dense: the point-to-plane distance is taken to
        the nearest one).
    target_normals : (N, 3) float64
        Their outward unit normals.
    config : DetailConfig, optional

    Returns
    -------
    (V, 3) float64
        The displaced vertices; a vertex moves at most ``max_distance`` mean edges per round.
    """
    v = check_array(vertices, "vertices", shape=(None, 3))
    f = check_array(faces, "faces", shape=(None, 3), dtype=np.int64)
    if f.size and (f.min() < 0 or f.max() >= len(v)):
        raise ValueError(f"faces: indices must lie in [0, {len(v)})")
    return SurfaceDetail(f, len(v), mean_edge_length(v, f), config=config)(v, target_vertices, target_normals)


def _nearest_compatible(x, normals, tree: cKDTree, tree_normals, reach: float, cos_min: float):
    """For each point of ``x`` (with ``normals``), the nearest tree point within ``reach``
    whose normal agrees (dot product above ``cos_min``): (Q,) bool found, (Q,) int index."""
    n = len(x)
    k = min(_NEIGHBOURS, tree.n)
    dist, idx = tree.query(x, k=k, distance_upper_bound=reach)
    dist, idx = dist.reshape(n, k), idx.reshape(n, k)
    found = np.isfinite(dist)
    idx = np.where(found, idx, 0)
    ok = found & (np.einsum("qkc,qc->qk", tree_normals[idx], normals) > cos_min)
    return ok.any(axis=1), idx[np.arange(n), np.argmax(ok, axis=1)]  # query results are sorted
