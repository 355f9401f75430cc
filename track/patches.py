"""Patches: the coarse control structure in which the reference mesh is embedded.

Patches are grown over the mesh edge graph: seeds are placed one after another on the first
uncovered vertex just outside the covered region (S + 1 hops from every seed, a roughly
hexagonal packing), each seed covering every vertex within S hops; when a connected component
is covered, seeding restarts in the next one. Every vertex then joins its nearest seed (fewest
hops, ties broken by edge length), so patches are connected, have radius <= S hops and never
span two components.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from mvtrack.checks import check_array
from mvtrack.geometry import mesh_edges
from scipy.sparse import csgraph

__all__ = ["Patches", "grow_patches"]


@dataclass(frozen=True)
class Patches:
    """A partition of the reference vertices into patches.

    Attributes
    ----------
    labels : (V,) int64
        Patch of each vertex, in [0, P).
    seeds : (P,) int64
        The vertex each patch was grown from.
    centres : (P, 3) float64
        c0_k, mean of the patch's reference vertices, metres.
    neighbours : (N, 2) int64
        Unordered neighbour pairs (k < l): patches joined by a mesh edge.
    members_ptr, members : (P + 1,) int64, (V,) int64
        CSR lists of each patch's vertices: patch k holds ``members[members_ptr[k]:members_ptr[k+1]]``.
    adj_ptr, adj : (P + 1,) int64, (2N,) int64
        CSR lists of each patch's neighbours.
    """

    labels: np.ndarray
    seeds: np.ndarray
    centres: np.ndarray
    neighbours: np.ndarray
    members_ptr: np.ndarray
    members: np.ndarray
    adj_ptr: np.ndarray
    adj: np.ndarray

    @property
    def n_patches(self) -> int:
        """P, the number of patches."""
        return len(self.seeds)

    @property
    def sizes(self) -> np.ndarray:
        """(P,) int64 vertex count of each patch."""
        return np.diff(self.members_ptr)

    @property
    def degrees(self) -> np.ndarray:
        """(P,) int64 neighbour count of each patch."""
        return np.diff(self.adj_ptr)


def _graph(n_vertices: int, edges: np.ndarray, weights: np.ndarray) -> sp.csr_matrix:
    i, j = edges[:, 0], edges[:, 1]
    return sp.csr_matrix(
        (np.concatenate([weights, weights]), (np.concatenate([i, j]), np.concatenate([j, i]))),
        shape=(n_vertices, n_vertices),
    )


def _csr_lists(keys: np.ndarray, values: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    order = np.argsort(keys, kind="stable")
    ptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(keys, minlength=n), out=ptr[1:])
    return ptr, values[order].astype(np.int64)


def grow_patches(vertices: np.ndarray, faces: np.ndarray, *, size: int = 4) -> Patches:
    """Split a mesh into patches of maximal radius ``size`` edge hops.

    Parameters
    ----------
    vertices : (V, 3) float64
        Reference vertices, metres.
    faces : (F, 3) int64
    size : int
        S, the maximal patch radius in edge hops.

    Returns
    -------
    Patches
        Vertices referenced by no face form their own one-vertex patches.
    """
    vertices = check_array(vertices, "vertices", shape=(None, 3))
    faces = check_array(faces, "faces", shape=(None, 3), dtype=np.int64)
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 1:
        raise ValueError(f"size: expected an int >= 1, got {size!r}")
    n = len(vertices)
    edges = mesh_edges(faces)
    hops = _graph(n, edges, np.ones(len(edges)))

    # Seeding: one bounded BFS per patch (a loop over patches, not vertices).
    dist = np.full(n, np.inf)
    seeds: list[int] = []
    uncovered_from = 0  # lowest-index vertex that may still be uncovered
    while True:
        frontier = np.flatnonzero(dist == size + 1)
        if len(frontier):
            seed = int(frontier[0])
        else:
            while uncovered_from < n and dist[uncovered_from] <= size:
                uncovered_from += 1
            if uncovered_from == n:
                break
            seed = uncovered_from  # first vertex of a component not reached yet
        seeds.append(seed)
        d = csgraph.dijkstra(hops, indices=seed, limit=size + 1.5)
        np.minimum(dist, d, out=dist)

    # Nearest seed by hop count, ties broken by length: weight 1 + eps * length / longest, with
    # eps small enough that a path's length term never outweighs one hop.
    lengths = np.linalg.norm(vertices[edges[:, 0]] - vertices[edges[:, 1]], axis=1)
    eps = 1.0 / (4.0 * (size + 1))
    w = 1.0 + eps * lengths / max(lengths.max(initial=0.0), 1e-300)
    seeds_arr = np.asarray(seeds, dtype=np.int64)
    _, _, sources = csgraph.dijkstra(
        _graph(n, edges, w), indices=seeds_arr, min_only=True, return_predecessors=True
    )
    patch_of_seed = np.full(n, -1, dtype=np.int64)
    patch_of_seed[seeds_arr] = np.arange(len(seeds_arr))
    labels = patch_of_seed[sources]
    if np.any(labels < 0):  # cannot happen: every vertex is within S hops of a seed
        raise RuntimeError("grow_patches: a vertex was left without a patch")

    p = len(seeds_arr)
    members_ptr, members = _csr_lists(labels, np.arange(n), p)
    counts = np.diff(members_ptr)
    centres = np.stack(
        [np.bincount(labels, weights=vertices[:, a], minlength=p) for a in range(3)], axis=1
    ) / counts[:, None]

    pl = np.sort(labels[edges], axis=1)
    pl = pl[pl[:, 0] != pl[:, 1]]
    pairs = np.unique(pl, axis=0) if len(pl) else np.zeros((0, 2), dtype=np.int64)
    adj_ptr, adj = _csr_lists(
        np.concatenate([pairs[:, 0], pairs[:, 1]]), np.concatenate([pairs[:, 1], pairs[:, 0]]), p
    )
    return Patches(
        labels=labels,
        seeds=seeds_arr,
        centres=centres,
        neighbours=pairs.astype(np.int64),
        members_ptr=members_ptr,
        members=members,
        adj_ptr=adj_ptr,
        adj=adj,
    )
