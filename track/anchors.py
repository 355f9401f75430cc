"""Appearance anchors: a robust reprojection term of the M-step that pins material points.

Visual hulls constrain where the surface is, not where on it a vertex sits; the cameras' texture
does. An anchor row says: vertex v, seen by some camera, must move from ``origin`` so that its
projection moves by ``target`` pixels (the optical flow measured there: from the key frame's
texture rendered at this frame's geometry-only fit, ``recon.synthflow``).
The projection is linearised at the origin through its Jacobian J (2x3, pixels per metre),
handed over as an array: ``track`` knows no camera model. The residual of
row i, in pixels, is

    r_i = J_i (x_k(v_i) - origin_i) - target_i,

on patch k's own prediction of the vertex (k = the vertex's patch, as the data term), so each
row adds to its patch's 6x6 block only. Rows are weighted by their confidence, by a Huber
weight (iteratively reweighted: full weight up to ``HUBER_PX`` pixels, then 1/|r|) and by the
squared metres per pixel at the vertex (2 / trace(J J^T)), so the term is in square metres like
the data and rigidity terms, and one ``appearance_weight`` serves any image size or distance.
The E-step is unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from mvtrack.checks import check_array
from mvtrack.geometry import skew

__all__ = ["HUBER_PX", "Anchors", "AnchorTerm", "anchor_term"]

HUBER_PX = 1.0  # pixels: flow errors below this are the flow's noise (median 0.2 px measured)


@dataclass(frozen=True)
class Anchors:
    """Linearised reprojection constraints, one row per (vertex, camera).

    Attributes
    ----------
    vertex : (n,) int64
        The anchored vertex of each row.
    origin : (n, 3) float64
        Where the vertex's own-patch prediction was when the flow was measured (at the frame's
        geometry-only fit), world frame, metres; the
        projection is linearised there.
    jacobian : (n, 2, 3) float64
        d(u, v) / d(x) of the camera's projection at ``origin``, pixels per metre.
    target : (n, 2) float64
        The measured displacement of the vertex's projection, pixels.
    weight : (n,) float64
        Confidence of each row, >= 0.
    """

    vertex: np.ndarray
    origin: np.ndarray
    jacobian: np.ndarray
    target: np.ndarray
    weight: np.ndarray

    def __post_init__(self) -> None:
        v = check_array(self.vertex, "anchors.vertex", shape=(None,), dtype=np.int64)
        n = len(v)
        object.__setattr__(self, "vertex", v)
        object.__setattr__(self, "origin", check_array(self.origin, "anchors.origin", shape=(n, 3)))
        object.__setattr__(self, "jacobian",
                           check_array(self.jacobian, "anchors.jacobian", shape=(n, 2, 3)))
        object.__setattr__(self, "target", check_array(self.target, "anchors.target", shape=(n, 2)))
        w = check_array(self.weight, "anchors.weight", shape=(n,))
        if np.any(w < 0):
            raise ValueError(f"anchors.weight: expected values >= 0, got min {w.min()}")
        object.__setattr__(self, "weight", w)
        if n and v.min() < 0:
            raise ValueError(f"anchors.vertex: expected indices >= 0, got {v.min()}")
        if np.any(self.px2_per_m2 <= 0):
            raise ValueError("anchors.jacobian: a row has a zero Jacobian")

    def __len__(self) -> int:
        return len(self.vertex)

    @property
    def px2_per_m2(self) -> np.ndarray:
        """(n,) float64 squared pixels per square metre at each row: trace(J J^T) / 2."""
        return 0.5 * np.einsum("nij,nij->n", self.jacobian, self.jacobian)

    def check_vertices(self, n_vertices: int) -> None:
        """Raise ``ValueError`` if a row names a vertex outside [0, n_vertices)."""
        if len(self) and self.vertex.max() >= n_vertices:
            raise ValueError(f"anchors.vertex: expected indices < {n_vertices} (the reference's "
                             f"vertex count), got {self.vertex.max()}")

    def subset(self, keep: np.ndarray) -> Anchors:
        """The rows where the (n,) bool ``keep`` is true."""
        return Anchors(self.vertex[keep], self.origin[keep], self.jacobian[keep], self.target[keep],
                       self.weight[keep])

    def residuals(self, positions: np.ndarray) -> np.ndarray:
        """(n, 2) float64 residuals r_i in pixels for (V, 3) vertex positions (metres)."""
        dx = positions[self.vertex] - self.origin
        return np.einsum("nij,nj->ni", self.jacobian, dx) - self.target


@dataclass(frozen=True)
class AnchorTerm:
    """The anchor term's contribution to one Gauss-Newton step.

    Attributes
    ----------
    blocks : (P, 6, 6) float64
        sum over the patch's rows of J_k^T W J_k in the step's unknowns [w_k; t_k].
    grad : (P, 6) float64
        sum of J_k^T W r.
    energy : float
        sum of the weighted robust costs, square metres, before the step.
    inlier_fraction : float
        Weighted share of rows within ``HUBER_PX`` of their target.
    """

    blocks: np.ndarray
    grad: np.ndarray
    energy: float
    inlier_fraction: float


def anchor_term(anchors: Anchors, positions: np.ndarray, offsets: np.ndarray,
                labels: np.ndarray, n_patches: int, *, weight: float) -> AnchorTerm:
    """Gauss-Newton blocks and gradient of the anchor term at the current motions.

    Parameters
    ----------
    anchors : Anchors
    positions : (V, 3) float64
        Each vertex's own-patch prediction x_k(v), world frame, metres.
    offsets : (V, 3) float64
        q = R_k (x0(v) - c0_k), its rotated offset from the moved patch centre.
    labels : (V,) int64
        The vertex's patch k.
    n_patches : int
    weight : float
        ``appearance_weight``: the term's weight against the unit rigidity term.

    Returns
    -------
    AnchorTerm
    """
    p = n_patches
    if len(anchors) == 0 or weight == 0:
        return AnchorTerm(np.zeros((p, 6, 6)), np.zeros((p, 6)), 0.0, 1.0)
    r = anchors.residuals(positions)  # (n, 2) px
    norm = np.linalg.norm(r, axis=1)
    huber = np.where(norm <= HUBER_PX, 1.0, HUBER_PX / np.maximum(norm, 1e-300))
    cost = np.where(norm <= HUBER_PX, norm**2, 2 * HUBER_PX * norm - HUBER_PX**2)
    conf = anchors.weight
    w = weight * conf / anchors.px2_per_m2  # px^2 -> m^2 at the surface
    energy = float(np.sum(w * cost))
    inlier = float(np.sum(conf * (norm <= HUBER_PX)) / max(conf.sum(), 1e-300))
    w_irls = w * huber
    v = anchors.vertex
    # d r / d[w; t] = J [-[q]x, I]: (n, 2, 6)
    g = np.concatenate([-skew(offsets[v]), np.broadcast_to(np.eye(3), (len(v), 3, 3))], axis=2)
    a = anchors.jacobian @ g
    blk = np.einsum("n,nai,naj->nij", w_irls, a, a)
    grd = np.einsum("n,nai,na->ni", w_irls, a, r)
    k = labels[v]
    blocks = np.zeros((p, 36))
    grad = np.zeros((p, 6))
    for j in range(36):
        blocks[:, j] = np.bincount(k, weights=blk.reshape(-1, 36)[:, j], minlength=p)
    for j in range(6):
        grad[:, j] = np.bincount(k, weights=grd[:, j], minlength=p)
    return AnchorTerm(blocks.reshape(p, 6, 6), grad, energy, inlier)
