"""Per-frame surface detail: the tracked mesh pulled onto its own frame's visual hull.

The EM (and the silhouette refinement) move patches of the reference rigidly, so the tracked
mesh keeps the reference's shape up to patch motions. A visual hull from a few cameras is not a
rigidly moving shape: its phantom volume depends on where the subject stands relative to the
cameras, and a rubber mask or clothing changes shape. Measured on the 4-camera studio set
(docs/tracking.md): the EM mesh of frame 420 lies 4.4 mm from that frame's hull on average
(0.9 mm in frame 0) and its silhouette error is 5.0% against the hull's 1.8%.

This step displaces each output vertex by a 3-vector d_i, least squares over point-to-plane rows
from both sides, within ``max_distance``:

- each mesh vertex towards the plane of its nearest hull vertex whose normal agrees;
- each hull vertex pulling its nearest compatible mesh vertex towards its own plane (a mesh
  vertex takes the mean of its rows), so hull parts the mesh does not cover yet attract it; the
  hull normals differ from the vertex normal there, so features that turned (a head, a snout)
  are moved along the surface too, not only along the normal;
- a graph-Laplacian term on the displacements (``smoothness``).

A temporal term (the previous frame's displacement carried by the patch rotation) and a term
against displacement along the surface were measured and left off (docs/tracking.md: the
carried displacements drift along the surface; the tangential term costs silhouette fit).

Matches, normals and rows are recomputed ``iterations`` times. The step changes the output mesh
only: the next frame's EM starts from the patch motions, so nothing it adds enters the
tracking, and the faces are the reference's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from mvtrack.checks import check_array, check_int, check_positive
from mvtrack.geometry import graph_laplacian, vertex_normals
from mvtrack.track._kdtree import KDTree
from mvtrack.track.mesh import mean_edge_length

__all__ = ["DetailConfig", "SurfaceDetail", "surface_detail"]

_NEIGHBOURS = 8  # candidates examined per query for a compatible normal
# ... per hull vertex (the hull has several times the mesh's vertices: 4 cost 0.01 point of
# silhouette error on the studio's frame 420 and a third of the query time)
_HULL_NEIGHBOURS = 4
_TIE = 1e-3  # keeps the system definite (and CG quick) where nothing matches: far from any
# match a displacement fades over ~sqrt(smoothness / _TIE) = 10 edges


@dataclass(frozen=True)
class DetailConfig:
    """Options of the per-frame surface detail (``track.detail``).

    Attributes
    ----------
    enabled : bool
        Apply it to every tracked frame (the default): the output meshes fit the hulls (and so
        the silhouettes) several times better than the EM meshes, at some jitter; measured
        numbers and their controls in docs/benchmarks.md (bench_pipeline, bench_realmotion).
    iterations : int
        Match-and-displace rounds (normals and matches are recomputed each round).
    smoothness : float
        Weight of the Laplacian term against the unit data term per matched vertex: larger keeps
        the displacements smoother, smaller follows the hull closer.
    max_distance : float
        A hull vertex farther than this (multiples of the mesh's mean edge length) is no match;
        also the largest displacement per round.
    normal_threshold : float
        A hull vertex and a mesh vertex match when their normals' dot product exceeds this.
    """

    enabled: bool = True
    iterations: int = 4
    smoothness: float = 0.1
    max_distance: float = 2.0
    normal_threshold: float = 0.5

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise ValueError(f"enabled: expected true or false, got {self.enabled!r}")
        check_int(self.iterations, "iterations", minimum=1)
        check_positive(self.smoothness, "smoothness")
        check_positive(self.max_distance, "max_distance")
        if not 0.0 < self.normal_threshold < 1.0:
            raise ValueError(f"normal_threshold: expected a cosine in (0, 1), got {self.normal_threshold!r}")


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
        fixed = _TIE
        lap = graph_laplacian(self.faces, self.n)
        base = (self.config.smoothness * sp.kron(lap, sp.identity(3)) + fixed * sp.identity(3 * self.n)).tocsr()
        base.sort_indices()
        self.base_blocks = (self.config.smoothness * lap.diagonal() + fixed)[:, None, None] * np.eye(3)
        # The system's fixed pattern: base plus every vertex's full 3x3 diagonal block, in
        # canonical (sorted) order; each solve writes base + blocks into its data in place
        # (what ``bsr + base`` then ``tocsr`` computed, without building two matrices per round).
        full = sp.bsr_matrix((np.ones((self.n, 3, 3)), np.arange(self.n), np.arange(self.n + 1)),
                             shape=(3 * self.n, 3 * self.n)).tocsr()
        self._system = (full + base).tocsr()
        self._system.sort_indices()
        self._system.data[:] = 0.0
        block = np.arange(3 * self.n)[:, None] // 3 * 3 + np.arange(3)[None, :]  # (3n, 3) columns
        self._block_columns, self._block_rows = block.ravel(), np.arange(0, 9 * self.n + 1, 3)
        blocks = sp.csr_matrix((np.ones(9 * self.n), self._block_columns, self._block_rows), shape=self._system.shape)
        self._base_at, self._block_at = _positions(self._system, base), _positions(self._system, blocks)
        self._base_data = base.data.copy()

    def __call__(self, vertices: np.ndarray, target_vertices: np.ndarray, target_normals: np.ndarray
                 ) -> np.ndarray:
        """The displaced vertices.

        Parameters
        ----------
        vertices : (V, 3) float64
        target_vertices : (N, 3) float64
            The frame's hull mesh vertices (dense: rows use the nearest one's plane).
        target_normals : (N, 3) float64
            Their outward unit normals.

        Returns
        -------
        (V, 3) float64
        """
        v = check_array(vertices, "vertices", shape=(self.n, 3))
        p = check_array(target_vertices, "target_vertices", shape=(None, 3))
        nrm = check_array(target_normals, "target_normals", shape=(p.shape[0], 3))
        if len(p) == 0:
            raise ValueError("target_vertices: the target surface has no vertices")
        return self._run(v, p, nrm)

    def _run(self, v: np.ndarray, p: np.ndarray, nrm: np.ndarray) -> np.ndarray:
        cfg, n = self.config, self.n
        hull_tree = KDTree(p)
        x = v.copy()
        for _ in range(cfg.iterations):
            normals = vertex_normals(x, self.faces)
            # a row (i, m, b, w): w (m . d_i - b)^2, the plane (point y, normal m) reached from x_i
            hit, j = _nearest_compatible(x, normals, hull_tree, nrm, self.reach, cfg.normal_threshold)
            i1, m1 = np.nonzero(hit)[0], nrm[j[hit]]
            b1 = np.einsum("vc,vc->v", p[j[hit]] - x[hit], m1)
            hit2, i = _nearest_compatible(p, nrm, KDTree(x), normals, self.reach, cfg.normal_threshold,
                                          k=_HULL_NEIGHBOURS, workers=-1)
            i2, m2 = i[hit2], nrm[hit2]
            b2 = np.einsum("yc,yc->y", p[hit2] - x[i2], m2)
            w2 = 1.0 / np.bincount(i2, minlength=n)[i2]  # a vertex's hull rows weigh one in all
            rows = np.concatenate([i1, i2])
            m = np.concatenate([m1, m2])
            w = np.concatenate([np.ones(len(i1)), w2])
            b = np.concatenate([b1, b2])
            wm = w[:, None] * m
            blocks = np.zeros((n, 3, 3))
            rhs = np.zeros((n, 3))
            for r in range(3):
                rhs[:, r] = np.bincount(rows, wm[:, r] * b, minlength=n)
                for c in range(3):
                    blocks[:, r, c] = np.bincount(rows, wm[:, r] * m[:, c], minlength=n)
            d = self._solve(blocks, rhs)
            length = np.linalg.norm(d, axis=1, keepdims=True)
            x = x + d * np.minimum(1.0, self.reach / np.maximum(length, 1e-12))
        return x

    def _solve(self, blocks: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        """(V, 3) solution of (blockdiag(blocks) + base) d = rhs by block-Jacobi-preconditioned
        conjugate gradients (SPD; several times faster than a sparse LU here); the LU if CG
        does not converge."""
        n = self.n
        a = self._system
        a.data[:] = 0.0
        a.data[self._block_at] = blocks.reshape(3 * n, 3).ravel()
        a.data[self._base_at] += self._base_data
        # block-Jacobi: the inverse of each vertex's 3x3 diagonal block (rows couple x, y, z),
        # as a CSR matrix whose rows are the blocks' rows in order (its data is inv, raveled)
        inv = np.linalg.inv(blocks + self.base_blocks)
        pre = sp.csr_matrix((inv.ravel(), self._block_columns, self._block_rows), shape=a.shape)
        d, info = _cg(a, rhs.ravel(), pre, rtol=1e-4, maxiter=500)
        if info != 0:  # the pattern without its explicit zeros: the matrix the sum used to build
            exact = a.copy()
            exact.eliminate_zeros()
            d = spla.spsolve(exact.tocsc(), rhs.ravel())
        return d.reshape(n, 3)


def _positions(system: sp.csr_matrix, m: sp.csr_matrix) -> np.ndarray:
    """Index into ``system.data`` of each stored entry of ``m`` (both canonical CSR, ``m``'s
    pattern within the system's)."""

    def keys(x):
        return np.repeat(np.arange(x.shape[0], dtype=np.int64), np.diff(x.indptr)) * x.shape[1] + x.indices

    sys_key, key = keys(system), keys(m)
    at = np.searchsorted(sys_key, key)
    if not np.array_equal(sys_key[at], key):
        raise RuntimeError("SurfaceDetail: an entry outside the system's pattern")
    return at


def _cg(a: sp.csr_matrix, b: np.ndarray, pre: sp.csr_matrix, *, rtol: float, maxiter: int
        ) -> tuple[np.ndarray, int]:
    """Preconditioned conjugate gradients from x = 0, preconditioner ``pre`` (applied as a
    product): the iteration of ``scipy.sparse.linalg.cg`` (scipy 1.12+: same updates, same
    stopping test ``|r| < rtol |b|``, so the same result to the bit) without its
    LinearOperator wrappers, which cost more than the products on these 15k-unknown systems.
    Returns (x, 0) when converged, else (x, maxiter)."""
    bnrm2 = np.linalg.norm(b)
    if bnrm2 == 0:
        return b, 0
    atol = rtol * bnrm2
    x = np.zeros_like(b)
    r = b.copy()
    rho_prev, p = None, None
    for iteration in range(maxiter):
        if np.linalg.norm(r) < atol:
            return x, 0
        z = pre @ r
        rho_cur = np.dot(r, z)
        if iteration > 0:
            p *= rho_cur / rho_prev
            p += z
        else:
            p = z.copy()
        q = a @ p
        alpha = rho_cur / np.dot(p, q)
        x += alpha * p
        r -= alpha * q
        rho_prev = rho_cur
    return x, maxiter


def surface_detail(vertices: np.ndarray, faces: np.ndarray, target_vertices: np.ndarray,
                   target_normals: np.ndarray, *, config: DetailConfig | None = None) -> np.ndarray:
    """Displace a mesh's vertices onto a target surface (one frame; see the module doc).

    Parameters
    ----------
    vertices : (V, 3) float64
        The tracked mesh (metres).
    faces : (F, 3) int64
        Its faces (unchanged by this step).
    target_vertices : (N, 3) float64
        Vertices of the frame's visual hull mesh.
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
    step = SurfaceDetail(f, len(v), mean_edge_length(v, f), config=config)
    return step(v, target_vertices, target_normals)


def _nearest_compatible(x, normals, tree: KDTree, tree_normals, reach: float, cos_min: float, *,
                        k: int = _NEIGHBOURS, workers: int = 1):
    """For each point of ``x`` (with ``normals``), the nearest of its ``k`` nearest tree points
    within ``reach`` whose normal agrees (dot product above ``cos_min``): (Q,) bool found,
    (Q,) int index."""
    n = len(x)
    k = min(k, tree.n)
    dist, idx = tree.query(x, k=k, distance_upper_bound=reach, workers=workers)
    dist, idx = dist.reshape(n, k), idx.reshape(n, k)
    found = np.isfinite(dist)
    idx = np.where(found, idx, 0)
    # the normals' dot products one coordinate at a time ((Q, k) gathers, no (Q, k, 3) temporary)
    dot = tree_normals[:, 0].take(idx) * normals[:, 0:1]
    dot += tree_normals[:, 1].take(idx) * normals[:, 1:2]
    dot += tree_normals[:, 2].take(idx) * normals[:, 2:3]
    ok = found & (dot > cos_min)
    return ok.any(axis=1), idx[np.arange(n), np.argmax(ok, axis=1)]  # query results are sorted
