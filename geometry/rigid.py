"""Rotations and rigid-motion increments: the cross-product matrix, axis-angle (Rodrigues), the
nearest rotation of a drifted matrix, and the Levenberg-Marquardt damping of rigid groups."""

from __future__ import annotations

import numpy as np

__all__ = ["skew", "rotations_from_axis_angle", "axis_angle_from_rotations", "nearest_rotation", "rigid_fits",
           "rigid_damping"]


def skew(w: np.ndarray) -> np.ndarray:
    """Cross-product matrices ``[w]x`` (``[w]x @ a == cross(w, a)``).

    Parameters
    ----------
    w : (..., 3) float64

    Returns
    -------
    (..., 3, 3) float64
    """
    w = np.asarray(w, dtype=np.float64)
    k = np.zeros(w.shape[:-1] + (3, 3))
    k[..., 0, 1], k[..., 0, 2], k[..., 1, 2] = -w[..., 2], w[..., 1], -w[..., 0]
    k[..., 1, 0], k[..., 2, 0], k[..., 2, 1] = w[..., 2], -w[..., 1], w[..., 0]
    return k


def rotations_from_axis_angle(w: np.ndarray) -> np.ndarray:
    """Rodrigues' formula: exp([w]x) for axis-angle vectors.

    Parameters
    ----------
    w : (P, 3) float64
        Axis times angle (radians).

    Returns
    -------
    (P, 3, 3) float64
    """
    w = np.asarray(w, dtype=np.float64)
    theta = np.linalg.norm(w, axis=1)
    small = theta < 1e-8
    safe = np.where(small, 1.0, theta)
    # sin(t)/t and (1-cos t)/t^2 with their Taylor limits near 0
    a = np.where(small, 1.0 - theta**2 / 6.0, np.sin(theta) / safe)
    b = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(theta)) / safe**2)
    k = skew(w)
    return np.eye(3)[None] + a[:, None, None] * k + b[:, None, None] * (k @ k)


def axis_angle_from_rotations(r: np.ndarray) -> np.ndarray:
    """The inverse of ``rotations_from_axis_angle`` for rotations of less than pi.

    Parameters
    ----------
    r : (P, 3, 3) float64
        Proper rotations (angles below pi: the axis of a half turn is not recovered).

    Returns
    -------
    (P, 3) float64
        Axis times angle (radians).
    """
    r = np.asarray(r, dtype=np.float64)
    cos = np.clip((np.trace(r, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    theta = np.arccos(cos)
    v = np.stack([r[:, 2, 1] - r[:, 1, 2], r[:, 0, 2] - r[:, 2, 0], r[:, 1, 0] - r[:, 0, 1]], axis=1)
    s = np.sin(theta)
    scale = np.where(s > 1e-8, theta / (2.0 * np.maximum(s, 1e-300)), 0.5)  # 0.5: the small-angle limit
    return v * scale[:, None]


def nearest_rotation(r: np.ndarray) -> np.ndarray:
    """The nearest proper rotation (Frobenius norm, det = +1) of each 3x3 matrix.

    Used to remove the rounding drift of rotations updated over many steps. A matrix whose
    nearest orthogonal matrix is a reflection gets the nearest rotation instead (the last
    singular direction flipped), so a result is always in SO(3).

    Parameters
    ----------
    r : (..., 3, 3) float64

    Returns
    -------
    (..., 3, 3) float64
    """
    u, _, vt = np.linalg.svd(np.asarray(r, dtype=np.float64))
    fix = np.linalg.det(u @ vt) < 0
    if np.any(fix):
        u = u.copy()
        u[fix, :, -1] *= -1
    return u @ vt


def rigid_fits(labels: np.ndarray, n_groups: int, x_from: np.ndarray,
               x_to: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per group, the rigid motion (Kabsch) that best takes its points ``x_from`` to ``x_to``.

    Point v of group k maps to ``R_k (x_from[v] - m_from[k]) + m_to[k]``: least squares over the
    group's points, R_k the proper rotation nearest to their cross-covariance.

    Parameters
    ----------
    labels : (V,) int64
        Group of each point, in [0, n_groups); every group needs a point.
    n_groups : int
        G, the number of groups.
    x_from, x_to : (V, 3) float64
        The points before and after.

    Returns
    -------
    rotations : (G, 3, 3) float64
    m_from, m_to : (G, 3) float64
        Each group's mean before and after.
    """
    n = np.bincount(labels, minlength=n_groups).astype(np.float64)[:, None]

    def mean(x):
        return np.stack([np.bincount(labels, weights=x[:, a], minlength=n_groups) for a in range(3)], axis=1) / n

    mf, mt = mean(x_from), mean(x_to)
    a, b = x_from - mf[labels], x_to - mt[labels]
    h = np.stack([np.bincount(labels, weights=b[:, i] * a[:, j], minlength=n_groups)
                  for i in range(3) for j in range(3)], axis=1).reshape(n_groups, 3, 3)
    return nearest_rotation(h), mf, mt


def rigid_damping(offsets: np.ndarray, labels: np.ndarray, n_groups: int, *, scale: float = 1.0) -> np.ndarray:
    """Levenberg-Marquardt damping diagonal of rigid groups moved by (axis-angle, translation).

    A group k of n_k points at ``offsets`` from its centre, moved by a small rotation w about
    the centre and a translation c, moves its points by about ``sum_v |w x d_v + c|^2``; its
    diagonal ``n_k * [rms_k^2 (x3, rotation), 1 (x3, translation)]`` penalises both in
    square metres, so a group without data stays put and damping means the same for every group.

    Parameters
    ----------
    offsets : (V, 3) float64
        Each point minus its group's centre, metres.
    labels : (V,) int64
        Group of each point, in [0, n_groups).
    n_groups : int
        P, the number of groups.
    scale : float
        The damping weight multiplying the diagonal.

    Returns
    -------
    (P, 6) float64
    """
    sizes = np.bincount(labels, minlength=n_groups).astype(np.float64)
    rms2 = np.bincount(labels, weights=np.sum(offsets**2, axis=1), minlength=n_groups) / np.maximum(sizes, 1.0)
    return scale * sizes[:, None] * np.concatenate(
        [np.repeat(np.maximum(rms2, 1e-12)[:, None], 3, axis=1), np.ones((n_groups, 3))], axis=1)
