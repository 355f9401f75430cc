"""M-step (Eq. 15): one damped Gauss-Newton step on data + rigidity over all patch motions.

Unknowns: per patch an axis-angle increment w_k about the moved centre and a translation t_k
(6P in all): R_k <- exp([w_k]x) R_k, c_k <- c_k + t_k. A prediction linearises as
x_k(v) + J [w_k; t_k] with J = [-[q]x, I], q = R_k d, d = x0(v) - c0_k.

Every term is a squared 3-vector residual linear in the rotated offsets q, so each 6x6 block of
the normal equations, the gradient and the energy are closed forms in weighted moments of d
(sum w, sum w d, sum w d d^T, ...) rotated by the current R_k. The rigidity moments (Eq. 4) are
constant per neighbour pair and computed once per sequence, so the rigidity term costs O(pairs)
per iteration; the data moments are summed per patch from the posteriors. The blocks fill a
sparse matrix whose pattern (own patch + neighbour pairs) is fixed per sequence.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from mvtrack.geometry import rigid_damping, rotations_from_axis_angle, skew
from mvtrack.track.deform import Motions, RigidityTerms
from mvtrack.track.patches import Patches
from scipy.sparse.linalg import splu

__all__ = ["GaussNewton", "StepResult"]


@dataclass(frozen=True)
class StepResult:
    """Outcome of one M-step.

    Attributes
    ----------
    motions : Motions
        The updated patch motions.
    max_move : float
        Largest patch-centre displacement of the step, metres.
    energy_data : float
        sum_i,k P(z_i = k) |x_k(v_ik) - y_i|^2 before the step, square metres.
    energy_rigidity : float
        E_r (Eq. 4) before the step, square metres.
    """

    motions: Motions
    max_move: float
    energy_data: float
    energy_rigidity: float


def _cross_of(n: np.ndarray) -> np.ndarray:
    """sum w a x b from N = sum w a b^T, for (n, 3, 3) N."""
    return np.stack([n[:, 1, 2] - n[:, 2, 1], n[:, 2, 0] - n[:, 0, 2], n[:, 0, 1] - n[:, 1, 0]],
                    axis=1)


def _squared_norms(x: np.ndarray, out: np.ndarray) -> None:
    """|x|^2 per row of (n, 3) ``x`` into ``out``: the sums of ``np.sum(x**2, axis=1)`` (x + y +
    z in that order, the same bits) at a quarter of its time."""
    sq = x * x
    np.add(sq[:, 0], sq[:, 1], out=out)
    out += sq[:, 2]


def _data_columns(vertex_moments: np.ndarray, offsets0: np.ndarray, vertex: np.ndarray,
                  points: np.ndarray, cols: np.ndarray) -> None:
    """The data moments' columns per pair into (n, 26) ``cols``: [1, d, d d^T] of its vertex
    (``vertex_moments``), y, d y^T, |y|^2."""
    cols[:, :13] = vertex_moments.take(vertex, axis=0)
    cols[:, 13:16] = points
    d = offsets0.take(vertex, axis=0)
    for j in range(3):  # d y^T by three columns at a time: 25% less than one broadcast product
        np.multiply(d[:, j:j + 1], points, out=cols[:, 16 + 3 * j:19 + 3 * j])
    _squared_norms(points, cols[:, 25])


def _blocks(w: np.ndarray, a: np.ndarray, b: np.ndarray, m: np.ndarray) -> np.ndarray:
    """6x6 blocks sum w J_a^T J_b, J_x = [-[x]x, I], from sum w (n,), sum w a, sum w b (n, 3)
    and M = sum w a b^T (n, 3, 3)."""
    out = np.zeros((len(w), 6, 6))
    eye = np.eye(3)
    out[:, :3, :3] = np.trace(m, axis1=1, axis2=2)[:, None, None] * eye - m.transpose(0, 2, 1)
    out[:, :3, 3:] = skew(a)
    out[:, 3:, :3] = -skew(b)
    out[:, 3:, 3:] = w[:, None, None] * eye
    return out


def _rot(r: np.ndarray, m: np.ndarray, r2: np.ndarray) -> np.ndarray:
    """R m R2^T for stacks of 3x3 matrices."""
    return r @ m @ r2.transpose(0, 2, 1)


class GaussNewton:
    """Precomputed structure of the normal equations for one reference mesh.

    Parameters
    ----------
    vertices0 : (V, 3) float64
        Reference vertices, metres.
    patches : Patches
    terms : RigidityTerms
    damping : float
        Levenberg damping per patch vertex: adds damping * sum_v in P_k |motion of v|^2 (to first
        order) so patches without data or rigidity stay put.
    """

    def __init__(self, vertices0: np.ndarray, patches: Patches, terms: RigidityTerms,
                 *, damping: float) -> None:
        p = patches.n_patches
        pairs = patches.neighbours
        n_pairs = len(pairs)
        self.n_patches, self.pairs = p, pairs
        self.offsets0 = d0 = vertices0 - patches.centres[patches.labels]  # d of each vertex, own patch
        self._vertex_moments = np.concatenate(
            [np.ones((len(d0), 1)), d0, (d0[:, :, None] * d0[:, None, :]).reshape(-1, 9)], axis=1)
        # Constant rigidity moments per pair.
        c0 = patches.centres
        dk = vertices0[terms.vertex] - c0[terms.patch_k]
        dl = vertices0[terms.vertex] - c0[terms.patch_l]
        w = terms.weight

        def per_pair(x: np.ndarray) -> np.ndarray:
            flat = x.reshape(len(x), -1)
            return np.stack([np.bincount(terms.pair, weights=flat[:, j], minlength=n_pairs)
                             for j in range(flat.shape[1])], axis=1).reshape((n_pairs,) + x.shape[1:])

        self._rw = per_pair(w[:, None])[:, 0]
        self._rsk = per_pair(w[:, None] * dk)
        self._rsl = per_pair(w[:, None] * dl)
        outer = lambda a, b: w[:, None, None] * a[:, :, None] * b[:, None, :]  # noqa: E731
        self._rmkk = per_pair(outer(dk, dk))
        self._rmll = per_pair(outer(dl, dl))
        self._rmkl = per_pair(outer(dk, dl))
        self._rek = np.trace(self._rmkk, axis1=1, axis2=2)
        self._rel = np.trace(self._rmll, axis1=1, axis2=2)
        # Sums of pair contributions onto patches: [k side; l side] -> patch.
        self._to_patch = sp.csr_matrix(
            (np.ones(2 * n_pairs), (np.concatenate([pairs[:, 0], pairs[:, 1]]),
                                    np.arange(2 * n_pairs))), shape=(p, 2 * n_pairs))
        # Damping diagonal (P, 6): n_k * [rms_k^2 (rotation), 1 (translation)].
        self._damp = rigid_damping(self.offsets0, patches.labels, p, scale=damping)
        # Sparse pattern: diag blocks, upper (k, l) blocks, lower (l, k) blocks, each 6x6.
        bi, bj = np.meshgrid(np.arange(6), np.arange(6), indexing="ij")
        bi, bj = bi.ravel(), bj.ravel()
        br = np.concatenate([np.arange(p), pairs[:, 0], pairs[:, 1]])
        bc = np.concatenate([np.arange(p), pairs[:, 1], pairs[:, 0]])
        r = (6 * br[:, None] + bi[None]).ravel()
        c = (6 * bc[:, None] + bj[None]).ravel()
        # The fill-reducing ordering depends on the pattern only: computed once here on a
        # diagonally dominant matrix of that pattern, then every step factorises in that order.
        n = 6 * p
        probe = sp.csc_matrix((np.where(r == c, float(n), 1.0), (r, c)), shape=(n, n))
        self._new_from_old = splu(probe, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                                  options={"SymmetricMode": True}).perm_c
        self._old_from_new = np.argsort(self._new_from_old)
        pattern = sp.csc_matrix(
            (np.arange(1, len(r) + 1, dtype=np.float64),
             (self._new_from_old[r], self._new_from_old[c])), shape=(n, n))
        self._perm = pattern.data.astype(np.int64) - 1
        self._cols = np.empty((0, 26))  # the data moments' columns, reused by every step
        self._indices, self._indptr = pattern.indices, pattern.indptr

    def step(
        self,
        motions: Motions,
        points: np.ndarray,
        data_patch: np.ndarray,
        data_vertex: np.ndarray,
        data_weight: np.ndarray,
        *,
        data_scale: float,
        rigidity_scale: float,
        extra_blocks: np.ndarray | None = None,
        extra_grad: np.ndarray | None = None,
    ) -> StepResult:
        """One damped Gauss-Newton step.

        Parameters
        ----------
        motions : Motions
            Current motions (the linearisation point).
        points : (n, 3) float64
            y_i of each data pair, metres.
        data_patch, data_vertex : (n,) int64
            Patch k and matched vertex v_ik (a vertex of P_k) of each data pair.
        data_weight : (n,) float64
            Posterior of each pair.
        data_scale, rigidity_scale : float
            Weights of the data and rigidity terms.
        extra_blocks, extra_grad : (P, 6, 6) float64, (P, 6) float64, optional
            A further term's per-patch Gauss-Newton blocks J^T W J and gradient J^T W r in the
            step's unknowns [w_k; t_k], added as given (``track.refine``'s silhouette term).
        """
        p = self.n_patches
        rot, cen = motions.rotations, motions.centres
        # Rigidity, per pair (k, l): residual x_k(v) - x_l(v) = q_k - q_l + (c_k - c_l).
        k, l = self.pairs[:, 0], self.pairs[:, 1]
        rk, rl = rot[k], rot[l]
        ak = np.einsum("nij,nj->ni", rk, self._rsk)
        al = np.einsum("nij,nj->ni", rl, self._rsl)
        qkk, qll, qkl = _rot(rk, self._rmkk, rk), _rot(rl, self._rmll, rl), _rot(rk, self._rmkl, rl)
        dc = cen[k] - cen[l]
        rsum = ak - al + self._rw[:, None] * dc
        e_rig = float(np.sum(self._rek + self._rel - 2 * np.trace(qkl, axis1=1, axis2=2)
                             + 2 * np.sum(dc * (ak - al), axis=1) + self._rw * np.sum(dc**2, axis=1)))
        s = rigidity_scale
        diag_mom = self._to_patch @ np.concatenate([
            np.concatenate([self._rw[:, None], ak, qkk.reshape(-1, 9)], axis=1),
            np.concatenate([self._rw[:, None], al, qll.reshape(-1, 9)], axis=1)]) * s
        grad_k = np.concatenate([-_cross_of(qkl) + np.cross(ak, dc), rsum], axis=1)
        grad_l = -np.concatenate([-_cross_of(qkl) + np.cross(al, dc), rsum], axis=1)
        grad = self._to_patch @ np.concatenate([grad_k, grad_l]) * s
        upper = -s * _blocks(self._rw, ak, al, qkl)

        # Data, per pair (i, k): residual x_k(v_ik) - y_i = q + c_k - y_i.
        # Weighted moments per patch in one sparse product: rows = patches, weights = posteriors;
        # the columns [1, d, d d^T] depend on the vertex only and are precomputed.
        # Filled in place: a concatenate of gathered and broadcast temporaries cost 40% of the step.
        n_data = len(data_weight)
        if len(self._cols) < n_data:  # kept between steps: a fresh (n, 26) array page-faulted each step
            self._cols = np.empty((int(1.25 * n_data), 26))
        cols = self._cols[:n_data]
        _data_columns(self._vertex_moments, self.offsets0, data_vertex, points, cols)
        mom = sp.csr_matrix((data_weight, data_patch, np.arange(n_data + 1)),
                            shape=(n_data, p)).T @ cols
        dw, ds, dmdd = mom[:, 0], mom[:, 1:4], mom[:, 4:13].reshape(-1, 3, 3)
        dy, dmdy, dyy = mom[:, 13:16], mom[:, 16:25].reshape(-1, 3, 3), mom[:, 25]
        a = np.einsum("nij,nj->ni", rot, ds)
        q = _rot(rot, dmdd, rot)
        n_qy = rot @ dmdy
        e_data = float(np.sum(np.trace(q, axis1=1, axis2=2) + dw * np.sum(cen**2, axis=1) + dyy
                              + 2 * np.sum(cen * a, axis=1) - 2 * np.trace(n_qy, axis1=1, axis2=2)
                              - 2 * np.sum(cen * dy, axis=1)))
        sd = data_scale
        grad += sd * np.concatenate([np.cross(a, cen) - _cross_of(n_qy),
                                     a + dw[:, None] * cen - dy], axis=1)
        diag_w = diag_mom[:, 0] + sd * dw
        diag_a = diag_mom[:, 1:4] + sd * a
        diag_m = diag_mom[:, 4:13].reshape(-1, 3, 3) + sd * q
        diag = _blocks(diag_w, diag_a, diag_a, diag_m)
        diag[:, np.arange(6), np.arange(6)] += self._damp
        if extra_blocks is not None:
            diag += extra_blocks
        if extra_grad is not None:
            grad = grad + extra_grad

        flat = np.concatenate([diag.ravel(), upper.ravel(), upper.transpose(0, 2, 1).ravel()])
        h = sp.csc_matrix((flat[self._perm], self._indices, self._indptr), shape=(6 * p, 6 * p))
        lu = splu(h, permc_spec="NATURAL", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
        delta = lu.solve(-grad.ravel()[self._old_from_new])[self._new_from_old].reshape(p, 6)
        new_rot = rotations_from_axis_angle(delta[:, :3]) @ rot
        new_cen = cen + delta[:, 3:]
        return StepResult(
            motions=Motions(new_rot, new_cen),
            max_move=float(np.max(np.linalg.norm(delta[:, 3:], axis=1))),
            energy_data=e_data,
            energy_rigidity=e_rig,
        )
