"""M-step (Eq. 15): one damped Gauss-Newton step on data + rigidity over all patch motions.

Unknowns: per patch an axis-angle increment w_k about the moved centre and a translation t_k
(6P in all): R_k <- exp([w_k]x) R_k, c_k <- c_k + t_k. A prediction linearises as
x_k(v) + J [w_k; t_k] with J = [-[q]x, I], q = R_k (x0(v) - c0_k). Every term is a squared
3-vector residual, so each 6x6 block of the normal equations is a closed form in a few weighted
moments of q (sum w, sum w a, sum w b, sum w a b^T), summed with precomputed sparse matrices;
the blocks fill a sparse matrix whose pattern (own patch + neighbour pairs) is fixed per sequence.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import spsolve

from track.deform import Motions, RigidityTerms, rotations_from_axis_angle
from track.patches import Patches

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


def _skew(a: np.ndarray) -> np.ndarray:
    k = np.zeros(a.shape[:-1] + (3, 3))
    k[..., 0, 1], k[..., 0, 2], k[..., 1, 2] = -a[..., 2], a[..., 1], -a[..., 0]
    k[..., 1, 0], k[..., 2, 0], k[..., 2, 1] = a[..., 2], -a[..., 1], a[..., 0]
    return k


def _blocks(mom: np.ndarray) -> np.ndarray:
    """6x6 blocks sum w J_a^T J_b from moments [sum w, sum w a, sum w b, sum w a b^T] (n, 16)."""
    w, a, b, m = mom[:, 0], mom[:, 1:4], mom[:, 4:7], mom[:, 7:16].reshape(-1, 3, 3)
    out = np.zeros((len(mom), 6, 6))
    eye = np.eye(3)
    out[:, :3, :3] = np.trace(m, axis1=1, axis2=2)[:, None, None] * eye - m.transpose(0, 2, 1)
    out[:, :3, 3:] = _skew(a)
    out[:, 3:, :3] = -_skew(b)
    out[:, 3:, 3:] = w[:, None, None] * eye
    return out


def _moments(w: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.concatenate(
        [w[:, None], w[:, None] * a, w[:, None] * b,
         (w[:, None, None] * a[:, :, None] * b[:, None, :]).reshape(-1, 9)], axis=1)


def _grad(w: np.ndarray, a: np.ndarray, r: np.ndarray) -> np.ndarray:
    wr = w[:, None] * r
    return np.concatenate([np.cross(a, wr), wr], axis=1)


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
        self.x0 = vertices0
        self.c0 = patches.centres
        self.terms = terms
        p = patches.n_patches
        pairs = patches.neighbours
        n_pairs = len(pairs)
        self.n_patches, self.n_pairs = p, n_pairs
        n = len(terms.vertex)
        # Rigidity contributions: diag k (+), diag l (+), off-diagonal pair (k, l) (-).
        rows = np.concatenate([terms.patch_k, terms.patch_l, p + terms.pair])
        signs = np.concatenate([np.ones(2 * n), -np.ones(n)])
        self._sum_blocks = sp.csr_matrix((signs, (rows, np.arange(3 * n))), shape=(p + n_pairs, 3 * n))
        self._sum_grad = sp.csr_matrix(
            (np.concatenate([np.ones(n), -np.ones(n)]),
             (np.concatenate([terms.patch_k, terms.patch_l]), np.arange(2 * n))), shape=(p, 2 * n))
        # Damping diagonal (P, 6): n_k * [rms_k^2 (rotation), 1 (translation)].
        sizes = patches.sizes.astype(np.float64)
        d2 = np.sum((vertices0 - self.c0[patches.labels]) ** 2, axis=1)
        rms2 = np.bincount(patches.labels, weights=d2, minlength=p) / sizes
        self._damp = damping * sizes[:, None] * np.concatenate(
            [np.repeat(np.maximum(rms2, 1e-12)[:, None], 3, axis=1), np.ones((p, 3))], axis=1)
        # Sparse pattern: diag blocks, upper (k, l) blocks, lower (l, k) blocks, each 6x6.
        bi, bj = np.meshgrid(np.arange(6), np.arange(6), indexing="ij")
        bi, bj = bi.ravel(), bj.ravel()
        br = np.concatenate([np.arange(p), pairs[:, 0], pairs[:, 1]])
        bc = np.concatenate([np.arange(p), pairs[:, 1], pairs[:, 0]])
        r = (6 * br[:, None] + bi[None]).ravel()
        c = (6 * bc[:, None] + bj[None]).ravel()
        pattern = sp.csc_matrix((np.arange(1, len(r) + 1, dtype=np.float64), (r, c)),
                                shape=(6 * p, 6 * p))
        self._perm = pattern.data.astype(np.int64) - 1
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
    ) -> StepResult:
        """One damped Gauss-Newton step.

        Parameters
        ----------
        motions : Motions
            Current motions (the linearisation point).
        points : (n, 3) float64
            y_i of each data pair, metres.
        data_patch, data_vertex : (n,) int64
            Patch k and matched vertex v_ik of each data pair.
        data_weight : (n,) float64
            Posterior of each pair.
        data_scale, rigidity_scale : float
            Weights of the data and rigidity terms.
        """
        p, t = self.n_patches, self.terms
        rot, cen = motions.rotations, motions.centres
        # Rigidity residuals r = x_k(v) - x_l(v).
        qk = np.einsum("nij,nj->ni", rot[t.patch_k], self.x0[t.vertex] - self.c0[t.patch_k])
        ql = np.einsum("nij,nj->ni", rot[t.patch_l], self.x0[t.vertex] - self.c0[t.patch_l])
        r = qk + cen[t.patch_k] - ql - cen[t.patch_l]
        w = rigidity_scale * t.weight
        mom = self._sum_blocks @ np.concatenate(
            [_moments(w, qk, qk), _moments(w, ql, ql), _moments(w, qk, ql)])
        grad = self._sum_grad @ np.concatenate([_grad(w, qk, r), _grad(w, ql, r)])
        e_rig = float(np.sum(t.weight * np.sum(r * r, axis=1)))
        # Data residuals r = x_k(v_ik) - y_i (patch k's own prediction).
        q = np.einsum("nij,nj->ni", rot[data_patch], self.x0[data_vertex] - self.c0[data_patch])
        rd = q + cen[data_patch] - points
        e_data = float(np.sum(data_weight * np.sum(rd * rd, axis=1)))
        wd = data_scale * data_weight
        dm = _moments(wd, q, q)
        dg = _grad(wd, q, rd)
        mom[:p] += np.stack([np.bincount(data_patch, weights=dm[:, j], minlength=p)
                             for j in range(16)], axis=1)
        grad += np.stack([np.bincount(data_patch, weights=dg[:, j], minlength=p)
                          for j in range(6)], axis=1)
        blocks = _blocks(mom)
        diag = blocks[:p]
        diag[:, np.arange(6), np.arange(6)] += self._damp
        upper = blocks[p:]
        flat = np.concatenate([diag.ravel(), upper.ravel(), upper.transpose(0, 2, 1).ravel()])
        h = sp.csc_matrix((flat[self._perm], self._indices, self._indptr), shape=(6 * p, 6 * p))
        delta = spsolve(h, -grad.ravel()).reshape(p, 6)
        new_rot = rotations_from_axis_angle(delta[:, :3]) @ rot
        new_cen = cen + delta[:, 3:]
        return StepResult(
            motions=Motions(new_rot, new_cen),
            max_move=float(np.max(np.linalg.norm(delta[:, 3:], axis=1))),
            energy_data=e_data,
            energy_rigidity=e_rig,
        )
