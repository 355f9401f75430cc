"""Temporal smoothing of a tracked sequence's output vertices (offline, both directions).

Each frame's EM settles in its own frame's hull, whose voxels and phantom volume change from
frame to frame: the fitted surface hops by a few millimetres, and the per-frame surface detail
adds its own hop. Summed over a sequence this is jitter (mean |second difference| of the output
vertices) several times the truth's on slow sequences (the dancer: 3.7x with the EM alone).
Offline, both directions are known: a local quadratic fitted to each window of frames by
Gaussian-weighted least squares (a Savitzky-Golay filter) removes the hops without the lag of a
causal filter, and keeps accelerations that a plain weighted mean (or a local line) cuts at
fast turns and at the ends of the sequence. Measured trade (docs/tracking.md, "Temporal
smoothing"): sigma = 2 frames takes the jitter from 3.65x to 1.25x the truth's on the dancer and
from 1.74x to 1.00x on the crane, mean vertex error within 0.01 point of height, while the same
filter moves the true trajectories by 0.3 mm (dancer) and 2.3 mm (crane) on average.
"""

from __future__ import annotations

import numpy as np
from mvtrack.checks import check_array, check_positive
from mvtrack.geometry import vertex_normals

__all__ = ["smooth_along_surface", "smooth_in_time", "smooth_by_speed"]

_TRUNCATE = 3.0  # the window reaches this many sigmas on each side
_ORDER = 2  # the local polynomial: a quadratic keeps accelerations (a line cut the crane's turns)


def smooth_in_time(vertices: np.ndarray, sigma: float, *, valid: np.ndarray | None = None) -> np.ndarray:
    """Every vertex's trajectory smoothed over neighbouring frames: at each frame, the value at
    that frame of the quadratic fitted to the window by Gaussian-weighted least squares
    (a Savitzky-Golay filter with Gaussian weights).

    Parameters
    ----------
    vertices : (T, V, 3) float64
        The output vertices of consecutive frames, in frame order (fixed topology).
    sigma : float
        The Gaussian's standard deviation in frames; 0 returns a copy. The window is cut at
        3 sigma; where it meets the first or last frame it holds the frames that exist (not
        padded). A motion of constant acceleration passes unchanged, at the ends too.
    valid : (T,) bool, optional
        The frames that hold a tracked result (default: all). The others (a held pose) are
        returned as they are and left out of every window. A window with fewer than three
        valid frames fits a line (two) or takes the one frame it has.

    Returns
    -------
    (T, V, 3) float64
    """
    x = check_array(vertices, "vertices", shape=(None, None, 3))
    check_positive(sigma, "sigma", allow_zero=True)
    valid = np.ones(len(x), bool) if valid is None else check_array(valid, "valid", shape=(len(x),), dtype=bool)
    if sigma == 0 or len(x) < 2:
        return x.copy()
    reach = max(1, int(np.ceil(_TRUNCATE * sigma)))
    n = len(x)
    out = x.copy()
    for t in np.nonzero(valid)[0]:
        s = np.arange(max(0, t - reach), min(n, t + reach + 1))
        s = s[valid[s]]
        d = (s - t).astype(np.float64)
        w = np.exp(-0.5 * (d / sigma) ** 2)
        k = min(_ORDER, len(s) - 1) + 1
        basis = d[None, :] ** np.arange(k)[:, None]  # (k, n_s): 1, d, d^2
        normal = (basis * w) @ basis.T
        # the fit's value at d = 0 is a fixed weighting of the window's frames
        weights = np.linalg.solve(normal, np.eye(k)[0]) @ (basis * w)
        out[t] = np.tensordot(weights, x[s], axes=1)
    return out


def smooth_along_surface(vertices: np.ndarray, faces: np.ndarray, sigma: float, *, normal_sigma: float = 0.0,
                         valid: np.ndarray | None = None) -> np.ndarray:
    """``smooth_in_time`` with the change along each frame's surface and the change along its
    normals smoothed apart: ``sigma`` for the first, the smaller ``normal_sigma`` for the second.

    The normal part of a vertex's position is what the silhouettes (through the hull and the
    surface detail) fix frame by frame; the tangential part is what the hulls cannot see
    (sliding), where the frame-to-frame noise wanders freely. Each frame's change (smoothed
    minus own) is split along that frame's vertex normals. Measured (``bench/bench_temporal.py``,
    docs/tracking.md "Temporal smoothing"): on the crane, smoothing all three components with
    sigma 2 takes the jitter from 1.70x to 0.98x the truth's but the median silhouette error from
    2.23% to 3.14%; sigma 2 along the surface and 1 along the normals gives 1.06x and 2.34%.

    Parameters
    ----------
    vertices : (T, V, 3) float64
    faces : (F, 3) int64
        The fixed topology (for the vertex normals).
    sigma : float
        Of the tangential part, in frames (as ``smooth_in_time``).
    normal_sigma : float
        Of the normal part, in frames; 0 keeps every frame's own normal offset.
    valid : (T,) bool, optional
        As ``smooth_in_time``.

    Returns
    -------
    (T, V, 3) float64
    """
    x = check_array(vertices, "vertices", shape=(None, None, 3))
    check_positive(normal_sigma, "normal_sigma", allow_zero=True)
    return _along_and_across(x, _frame_normals(x, faces), sigma, normal_sigma, valid)


def _frame_normals(x: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(T, V, 3) vertex normals of every frame."""
    return np.stack([vertex_normals(v, faces) for v in x])


def _along_and_across(x, normals, sigma: float, normal_sigma: float, valid) -> np.ndarray:
    """The tangential part of the change from ``sigma``, the normal part from ``normal_sigma``."""
    along = smooth_in_time(x, sigma, valid=valid)
    across = smooth_in_time(x, normal_sigma, valid=valid)
    normal_part = np.einsum("tvc,tvc->tv", across - along, normals)
    return along + normal_part[..., None] * normals


_LEVELS = (1.0, 0.75, 0.5, 0.25)  # window sizes solved, in multiples of sigma (between: linear)


def smooth_by_speed(vertices: np.ndarray, faces: np.ndarray, sigma: float, *, speed_scale: float,
                    normal_share: float = 0.5, valid: np.ndarray | None = None) -> np.ndarray:
    """``smooth_along_surface`` with a window that shrinks where a vertex moves fast.

    A window of a given length averages frame-to-frame noise the same whatever the motion, but
    it bends a fast motion more: a galloping horse's legs (up to 30 cm a frame) lost real motion
    and doubled their silhouette error under a fixed 2-frame sigma, while a slow dancer needs
    all of it (bench/bench_temporal.py). So each vertex and frame gets sigma / (1 + speed /
    speed_scale), its speed the central difference of its own trajectory, between the results
    of a few fixed window sizes (linear in sigma; 0: the frame's own result).

    Parameters
    ----------
    vertices : (T, V, 3) float64
    faces : (F, 3) int64
    sigma : float
        The window of a vertex at rest, in frames (as ``smooth_in_time``).
    speed_scale : float
        The speed, in metres per frame, at which the window is halved.
    normal_share : float
        The normal part's sigma in multiples of the tangential one (``smooth_along_surface``).
    valid : (T,) bool, optional
        As ``smooth_in_time``.

    Returns
    -------
    (T, V, 3) float64
    """
    x = check_array(vertices, "vertices", shape=(None, None, 3))
    check_positive(speed_scale, "speed_scale")
    check_positive(sigma, "sigma", allow_zero=True)
    if sigma == 0 or len(x) < 2:
        return x.copy()
    check_positive(normal_share, "normal_share", allow_zero=True)
    sizes = [0.0] + [sigma * f for f in sorted(_LEVELS)]
    normals = _frame_normals(x, faces)  # once for every window size
    results = [x] + [_along_and_across(x, normals, s, normal_share * s, valid) for s in sizes[1:]]
    speed = np.linalg.norm(np.gradient(x, axis=0), axis=2)  # (T, V) metres per frame
    want = sigma / (1.0 + speed / speed_scale)
    k = np.clip(np.searchsorted(sizes, want, side="right") - 1, 0, len(sizes) - 2)
    lo_size, hi_size = np.take(sizes, k), np.take(sizes, k + 1)
    f = np.clip((want - lo_size) / (hi_size - lo_size), 0.0, 1.0)[..., None]
    stack = np.stack(results)  # (L, T, V, 3)
    t, v = np.indices(want.shape)
    out = (1.0 - f) * stack[k, t, v] + f * stack[k + 1, t, v]
    if valid is not None:
        held = ~np.asarray(valid, dtype=bool)
        out[held] = x[held]
    return out
