"""The patch deformation model: per-patch rigid motions, predictions (Eq. 1), blending (Eq. 2)
and the rigidity energy (Eq. 4).

A motion of patch k is (R_k, c_k): the patch's reference vertices x0(v) move to
x_k(v) = R_k (x0(v) - c0_k) + c_k. Every vertex is predicted by its own patch and that patch's
neighbours; the deformed mesh blends these predictions with normalised Gaussian weights.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from mvtrack.checks import check_array
from mvtrack.track.patches import Patches

__all__ = [
    "Blending",
    "Motions",
    "blend_normals",
    "blend_vertices",
    "blending_weights",
    "predict",
    "rigidity_energy",
    "rigidity_terms",
]


@dataclass(frozen=True)
class Motions:
    """Rigid motions of the P patches.

    Attributes
    ----------
    rotations : (P, 3, 3) float64
        R_k, rotation of patch k from the reference pose (world frame).
    centres : (P, 3) float64
        c_k, the moved patch centre, world frame, metres.
    """

    rotations: np.ndarray
    centres: np.ndarray

    def __post_init__(self) -> None:
        r = check_array(self.rotations, "motions.rotations", shape=(None, 3, 3))
        c = check_array(self.centres, "motions.centres", shape=(len(r), 3))
        object.__setattr__(self, "rotations", r)
        object.__setattr__(self, "centres", c)

    @classmethod
    def identity(cls, centres0: np.ndarray) -> Motions:
        """The rest pose: R_k = I, c_k = c0_k for the (P, 3) reference centres."""
        c = np.array(centres0, dtype=np.float64)
        return cls(np.repeat(np.eye(3)[None], len(c), axis=0), c)


@dataclass(frozen=True)
class Blending:
    """Sparse blending weights alpha_k(v) (Eq. 2), one row per (vertex, predicting patch).

    The support of vertex v is its own patch and that patch's neighbours. Entries are sorted by
    vertex; the same (vertex, patch) list is the E-step's candidate list.

    Attributes
    ----------
    vertex, patch : (n,) int64
        Entry e says patch ``patch[e]`` predicts vertex ``vertex[e]``.
    weight : (n,) float64
        alpha; the weights of each vertex sum to 1.
    own : (n,) bool
        True where ``patch[e]`` is the vertex's own patch.
    """

    vertex: np.ndarray
    patch: np.ndarray
    weight: np.ndarray
    own: np.ndarray


def blending_weights(
    vertices0: np.ndarray, patches: Patches, *, width: float
) -> Blending:
    """Gaussian blending weights over each vertex's own and neighbouring patches (Eq. 2).

    Parameters
    ----------
    vertices0 : (V, 3) float64
        Reference vertices x0, metres.
    patches : Patches
    width : float
        Gaussian width in metres: alpha_k(v) ~ exp(-|x0(v) - c0_k|^2 / width^2).

    Returns
    -------
    Blending
    """
    labels = patches.labels
    deg = patches.degrees
    n_sup = 1 + deg[labels]  # support size per vertex
    vertex = np.repeat(np.arange(len(labels)), n_sup)
    start = np.cumsum(n_sup) - n_sup
    rank = np.arange(len(vertex)) - np.repeat(start, n_sup)  # 0 = own patch, then neighbours
    own_patch = labels[vertex]
    nb_index = patches.adj_ptr[own_patch] + np.maximum(rank - 1, 0)
    nb_index = np.minimum(nb_index, max(len(patches.adj) - 1, 0))
    patch = np.where(rank == 0, own_patch, patches.adj[nb_index] if len(patches.adj) else 0)
    d2 = np.sum((vertices0[vertex] - patches.centres[patch]) ** 2, axis=1)
    # Subtract the vertex's smallest d2 before exp so far-from-all-centres vertices cannot
    # underflow to an all-zero row.
    d2_min = np.full(len(labels), np.inf)
    np.minimum.at(d2_min, vertex, d2)
    g = np.exp(-(d2 - d2_min[vertex]) / width**2)
    weight = g / np.bincount(vertex, weights=g, minlength=len(labels))[vertex]
    return Blending(
        vertex=vertex.astype(np.int64), patch=patch.astype(np.int64), weight=weight,
        own=rank == 0,
    )


def predict(
    vertices0: np.ndarray, centres0: np.ndarray, motions: Motions,
    vertex: np.ndarray, patch: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Predictions x_k(v) = R_k (x0(v) - c0_k) + c_k (Eq. 1) for a list of (v, k) pairs.

    Parameters
    ----------
    vertices0 : (V, 3) float64
    centres0 : (P, 3) float64
    motions : Motions
    vertex, patch : (n,) int64

    Returns
    -------
    positions : (n, 3) float64
        x_k(v), world frame, metres.
    offsets : (n, 3) float64
        R_k (x0(v) - c0_k), the rotated offset from the moved centre (the Jacobian needs it).
    """
    offsets = np.einsum("nij,nj->ni", motions.rotations[patch],
                        vertices0[vertex] - centres0[patch])
    return offsets + motions.centres[patch], offsets


def blend_vertices(
    vertices0: np.ndarray, centres0: np.ndarray, motions: Motions, blending: Blending
) -> np.ndarray:
    """The deformed mesh x(v) = sum_k alpha_k(v) x_k(v) (Eq. 2), as a (V, 3) float64 array."""
    pos, _ = predict(vertices0, centres0, motions, blending.vertex, blending.patch)
    return _sum_by_vertex(pos * blending.weight[:, None], blending.vertex, len(vertices0))


def blend_normals(normals0: np.ndarray, motions: Motions, blending: Blending) -> np.ndarray:
    """Blended rotated reference normals sum_k alpha_k(v) R_k n0(v), normalised, (V, 3)."""
    n = np.einsum("nij,nj->ni", motions.rotations[blending.patch], normals0[blending.vertex])
    out = _sum_by_vertex(n * blending.weight[:, None], blending.vertex, len(normals0))
    return out / np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-300)


def _sum_by_vertex(values: np.ndarray, vertex: np.ndarray, n: int) -> np.ndarray:
    return np.stack([np.bincount(vertex, weights=values[:, a], minlength=n) for a in range(3)],
                    axis=1)


@dataclass(frozen=True)
class RigidityTerms:
    """The terms of Eq. 4, one per (neighbour pair, vertex of the pair's union).

    Attributes
    ----------
    vertex, patch_k, patch_l, pair : (n,) int64
        Term t compares the predictions of ``vertex[t]`` by ``patch_k[t]`` and ``patch_l[t]``
        (k < l), which form neighbour pair ``pair[t]``.
    weight : (n,) float64
        alpha_k(v) + alpha_l(v).
    """

    vertex: np.ndarray
    patch_k: np.ndarray
    patch_l: np.ndarray
    pair: np.ndarray
    weight: np.ndarray


def rigidity_terms(patches: Patches, blending: Blending) -> RigidityTerms:
    """List the terms of Eq. 4 once per sequence (unordered pairs: the 1/2 of Eq. 4 cancels the
    double sum over ordered pairs)."""
    pairs = patches.neighbours
    sizes = patches.sizes
    ptr = patches.members_ptr
    side = []
    for col in (0, 1):  # vertices of P_k, then of P_l
        owner = pairs[:, col]
        cnt = sizes[owner]
        pair = np.repeat(np.arange(len(pairs)), cnt)
        start = np.cumsum(cnt) - cnt
        idx = ptr[owner][pair] + np.arange(cnt.sum()) - np.repeat(start, cnt)
        side.append((pair, patches.members[idx]))
    pair = np.concatenate([side[0][0], side[1][0]])
    vertex = np.concatenate([side[0][1], side[1][1]])
    k, l = pairs[pair, 0], pairs[pair, 1]
    # alpha lookup by (vertex, patch) key; both are in the vertex's support by construction.
    n_p = patches.n_patches
    keys = blending.vertex * n_p + blending.patch
    order = np.argsort(keys)
    sorted_keys = keys[order]

    def alpha(v: np.ndarray, p: np.ndarray) -> np.ndarray:
        q = v * n_p + p
        pos = np.searchsorted(sorted_keys, q)
        if np.any(sorted_keys[np.minimum(pos, len(keys) - 1)] != q):
            raise RuntimeError("rigidity_terms: a blending weight is missing")
        return blending.weight[order[pos]]

    weight = alpha(vertex, k) + alpha(vertex, l)
    return RigidityTerms(vertex=vertex, patch_k=k, patch_l=l, pair=pair, weight=weight)


def rigidity_energy(
    vertices0: np.ndarray, centres0: np.ndarray, motions: Motions, terms: RigidityTerms
) -> float:
    """E_r (Eq. 4) in square metres: sum of (alpha_k + alpha_l) |x_k(v) - x_l(v)|^2."""
    xk, _ = predict(vertices0, centres0, motions, terms.vertex, terms.patch_k)
    xl, _ = predict(vertices0, centres0, motions, terms.vertex, terms.patch_l)
    return float(np.sum(terms.weight * np.sum((xk - xl) ** 2, axis=1)))
