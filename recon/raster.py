"""Exact mesh rasterisation through a `Camera`: silhouettes and a z-buffer.

A pixel is covered by a triangle when its centre (integer coordinates, docs/conventions.md)
lies inside the triangle projected through the full camera model (distortion included, applied
at the vertices). The silhouette is the union over triangles; the z-buffer keeps, per pixel,
the nearest triangle with perspective-correct depth and barycentrics.

Vectorised: every (triangle, pixel-in-bounding-box) pair is generated with ``np.repeat`` and
tested with edge functions, in chunks that bound memory.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from mvtrack.checks import check_array
from mvtrack.recon.camera import Camera

__all__ = ["Fragments", "rasterize", "silhouette", "NEAR"]

NEAR = 1e-3  # metres; triangles with a vertex closer than this to the camera plane are dropped
_CHUNK = 4_000_000  # fragment candidates per chunk (about 200 MB of temporaries)


@dataclass(frozen=True)
class Fragments:
    """The z-buffer of one view.

    Attributes
    ----------
    face : (H, W) int64
        Index of the nearest covering face, -1 where no face covers the pixel centre.
    depth : (H, W) float64
        Camera-frame z of the nearest surface (metres), ``inf`` where uncovered.
    bary : (H, W, 3) float64
        Perspective-correct barycentric coordinates in ``face`` (0 where uncovered).
    """

    face: np.ndarray
    depth: np.ndarray
    bary: np.ndarray

    @property
    def mask(self) -> np.ndarray:
        """(H, W) bool silhouette."""
        return self.face >= 0


def _candidates(camera: Camera, vertices: np.ndarray, faces: np.ndarray):
    """Yield per chunk: face index, pixel (u, v), 2D barycentrics, for covered pixel centres."""
    uv, z = camera.project_with_depth(vertices)
    tri_ok = np.all(z[faces] > NEAR, axis=1)
    fidx = np.nonzero(tri_ok)[0]
    tri = uv[faces[fidx]]  # (F', 3, 2)
    lo = np.ceil(tri.min(axis=1)).astype(np.int64)
    hi = np.floor(tri.max(axis=1)).astype(np.int64)
    lo = np.maximum(lo, 0)
    hi[:, 0] = np.minimum(hi[:, 0], camera.width - 1)
    hi[:, 1] = np.minimum(hi[:, 1], camera.height - 1)
    nx = np.maximum(hi[:, 0] - lo[:, 0] + 1, 0)
    ny = np.maximum(hi[:, 1] - lo[:, 1] + 1, 0)
    # signed doubled area; degenerate triangles cover nothing
    e1 = tri[:, 1] - tri[:, 0]
    e2 = tri[:, 2] - tri[:, 0]
    area = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    count = np.where(np.abs(area) > 1e-12, nx * ny, 0)
    keep = count > 0
    fidx, tri, lo, nx, count, area = fidx[keep], tri[keep], lo[keep], nx[keep], count[keep], area[keep]
    if fidx.size == 0:
        return
    ends = np.cumsum(count)
    start = 0
    while start < fidx.size:
        base = ends[start - 1] if start else 0
        stop = int(np.searchsorted(ends, base + _CHUNK, side="right"))
        stop = max(stop, start + 1)
        sl = slice(start, stop)
        c = count[sl]
        owner = np.repeat(np.arange(start, stop), c)
        offs = np.arange(c.sum()) - np.repeat(np.cumsum(c) - c, c)
        u = lo[owner, 0] + offs % nx[owner]
        v = lo[owner, 1] + offs // nx[owner]
        t = tri[owner]
        pu = u.astype(np.float64)
        pv = v.astype(np.float64)
        # barycentric weight of vertex i = edge function of the opposite edge / area
        w0 = (t[:, 1, 0] - pu) * (t[:, 2, 1] - pv) - (t[:, 1, 1] - pv) * (t[:, 2, 0] - pu)
        w1 = (t[:, 2, 0] - pu) * (t[:, 0, 1] - pv) - (t[:, 2, 1] - pv) * (t[:, 0, 0] - pu)
        a = area[owner]
        b0 = w0 / a
        b1 = w1 / a
        b2 = 1.0 - b0 - b1
        inside = (b0 >= 0) & (b1 >= 0) & (b2 >= 0)
        yield (fidx[owner[inside]], u[inside], v[inside],
               np.stack([b0[inside], b1[inside], b2[inside]], axis=1), z)
        start = stop


def _check(camera: Camera, vertices, faces):
    if not isinstance(camera, Camera):
        raise TypeError(f"camera: expected a recon.camera.Camera, got {type(camera).__name__}")
    v = check_array(vertices, "vertices", shape=(None, 3))
    f = check_array(faces, "faces", shape=(None, 3), dtype=np.int64)
    if f.size and (f.min() < 0 or f.max() >= v.shape[0]):
        raise ValueError(f"faces: indices must lie in [0, {v.shape[0]}), got [{f.min()}, {f.max()}]")
    return v, f


def silhouette(camera: Camera, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Exact silhouette of a mesh: the union of its projected triangles.

    Parameters
    ----------
    camera : Camera
    vertices : (V, 3) float64
        World positions in metres.
    faces : (F, 3) int64

    Returns
    -------
    (H, W) bool
        True where a pixel centre lies inside some projected triangle.
    """
    v, f = _check(camera, vertices, faces)
    mask = np.zeros((camera.height, camera.width), dtype=bool)
    for _, u, vv, _, _ in _candidates(camera, v, f):
        mask[vv, u] = True
    return mask


def rasterize(camera: Camera, vertices: np.ndarray, faces: np.ndarray) -> Fragments:
    """Z-buffered rasterisation of a mesh (nearest surface per pixel).

    Parameters
    ----------
    camera : Camera
    vertices : (V, 3) float64
        World positions in metres.
    faces : (F, 3) int64

    Returns
    -------
    Fragments
        Face index, depth and perspective-correct barycentrics per pixel.
    """
    v, f = _check(camera, vertices, faces)
    H, W = camera.height, camera.width
    best_depth = np.full(H * W, np.inf)
    best_face = np.full(H * W, -1, dtype=np.int64)
    best_bary = np.zeros((H * W, 3))
    for face, u, vv, bary, z in _candidates(camera, v, f):
        # perspective-correct interpolation: 1/z is affine in screen space
        inv_z = bary / z[f[face]]
        depth = 1.0 / inv_z.sum(axis=1)
        bary_3d = inv_z * depth[:, None]
        pix = vv * W + u
        order = np.lexsort((depth, pix))
        pix_sorted = pix[order]
        first = np.ones(order.size, dtype=bool)
        first[1:] = pix_sorted[1:] != pix_sorted[:-1]
        sel = order[first]
        p = pix[sel]
        better = depth[sel] < best_depth[p]
        p, sel = p[better], sel[better]
        best_depth[p] = depth[sel]
        best_face[p] = face[sel]
        best_bary[p] = bary_3d[sel]
    return Fragments(best_face.reshape(H, W), best_depth.reshape(H, W), best_bary.reshape(H, W, 3))
