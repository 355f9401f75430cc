"""Image primitives: the signed distance to a silhouette's boundary, bilinear sampling."""

from __future__ import annotations

import cv2
import numpy as np
from mvtrack.checks import check_array

__all__ = ["mask_signed_distance", "sample_bilinear"]

_FAR = 1e6  # pixels: "no boundary anywhere" (empty or full mask)


def mask_signed_distance(mask: np.ndarray, *, margin: int | None = None) -> np.ndarray:
    """Signed Euclidean distance to a silhouette's boundary, in pixels: positive inside.

    The zero level lies on the pixel edges between foreground and background: foreground pixels
    next to the background read +0.5, their background neighbours -0.5 (pixel centres at integer
    coordinates). Positive inside like an occupancy, so ``> 0`` is the silhouette; a caller that
    wants the level-set convention (negative inside) negates it. The image border is no boundary.

    Parameters
    ----------
    mask : (H, W) bool
    margin : int, optional
        Only distances up to ``margin`` pixels are needed: the transform runs on the
        silhouette's bounding box grown by ``margin + 1`` (exact there, as the nearest pixel of
        the other class always lies inside it) and farther pixels get ``-(margin + 0.5)``.

    Returns
    -------
    (H, W) float32
        ``-1e6`` everywhere for an empty mask, ``+1e6`` for a full one (no boundary).
    """
    m = check_array(mask, "mask", shape=(None, None), dtype=bool)
    H, W = m.shape
    rows = np.flatnonzero(m.any(axis=1))
    if rows.size == 0:
        return np.full(m.shape, -_FAR, dtype=np.float32)
    if m.all():
        return np.full(m.shape, _FAR, dtype=np.float32)
    if margin is None:
        return _signed_distance(m)
    cols = np.flatnonzero(m.any(axis=0))
    g = int(margin) + 1
    r0, r1 = max(rows[0] - g, 0), min(rows[-1] + g + 1, H)
    c0, c1 = max(cols[0] - g, 0), min(cols[-1] + g + 1, W)
    out = np.full(m.shape, -(margin + 0.5), dtype=np.float32)
    out[r0:r1, c0:c1] = _signed_distance(m[r0:r1, c0:c1])
    return out


def _signed_distance(m: np.ndarray) -> np.ndarray:
    u8 = m.astype(np.uint8)
    if u8.all():  # a crop inside the silhouette: no boundary within reach
        return np.full(m.shape, _FAR, dtype=np.float32)
    d_in = cv2.distanceTransform(u8, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    d_out = cv2.distanceTransform(1 - u8, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return np.where(m, d_in - 0.5, 0.5 - d_out).astype(np.float32)


def sample_bilinear(image: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Bilinear samples of a one-channel image at sub-pixel positions.

    Weights and sums in float64 (a float32 image is read exactly; OpenCV's ``remap``, which the
    refinement used, works in float32: ~3e-5 of the value range apart, and 2x faster). Positions
    beyond the image read the nearest edge value (the border replicated).

    Parameters
    ----------
    image : (H, W) float
    uv : (..., 2) float64
        Pixel positions (column, row), integer coordinates at pixel centres.

    Returns
    -------
    (...) float64
        NaN where a position is NaN.
    """
    img = np.asarray(image)
    if img.ndim != 2 or img.shape[0] < 1 or img.shape[1] < 1:
        raise ValueError(f"image: expected shape (H, W) with H, W >= 1, got {img.shape}")
    uv = np.asarray(uv, dtype=np.float64)
    if uv.shape[-1:] != (2,):
        raise ValueError(f"uv: expected shape (..., 2), got {uv.shape}")
    H, W = img.shape
    u, v = uv[..., 0], uv[..., 1]
    bad = np.isnan(u) | np.isnan(v)
    if bad.any():
        u, v = np.where(bad, 0.0, u), np.where(bad, 0.0, v)
    u = np.clip(u, 0, W - 1)
    v = np.clip(v, 0, H - 1)
    u0 = np.minimum(np.floor(u).astype(np.int64), max(W - 2, 0))
    v0 = np.minimum(np.floor(v).astype(np.int64), max(H - 2, 0))
    du, dv = u - u0, v - v0
    # one-pixel-wide images: the "next" pixel is the same one (its weight is 0 anyway)
    step_u, step_v = (1 if W > 1 else 0), (W if H > 1 else 0)
    flat = img.ravel()
    i = v0 * W + u0
    top = flat[i] * (1 - du) + flat[i + step_u] * du
    bot = flat[i + step_v] * (1 - du) + flat[i + step_v + step_u] * du
    out = top * (1 - dv) + bot * dv
    if bad.any():
        out = np.where(bad, np.nan, out)
    return out
