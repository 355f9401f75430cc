"""Flow rows for the appearance anchors: visibility, projection Jacobians, linearised targets.

A row is one (visible vertex, camera): the vertex's pixel, the measured displacement of its
material point in the image (``recon.synthflow``: flow from the reference's texture rendered at
the frame's fit to the real frame), the projection's Jacobian at the vertex and a confidence.
The tracker (``track.anchors``) turns these rows into a robust reprojection term of its M-step:
the vertex must move so that its projection moves by the measured flow, through the
projection's Jacobian at the vertex, handed over as an array (``track/`` knows no camera).

Visibility comes from the rasteriser's z-buffer (``recon.raster.rasterize``): a vertex is seen
when the nearest surface at its pixel is at its depth. Samples near the mesh's silhouette in
that view (where the flow mixes the body and the background), on faces seen at grazing angles,
or outside the image are left out.

(Point tracks between consecutive frames, the other source measured, were weaker on every
bench and live in ``bench/point_tracks.py``; docs/tracking.md, "Appearance anchors".)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from mvtrack.checks import check_array, check_positive
from mvtrack.geometry import sample_bilinear
from mvtrack.recon.camera import Camera
from mvtrack.recon.raster import Fragments, rasterize

__all__ = ["VertexFlow", "anchor_arrays", "anchor_rows", "projection_jacobian", "visible_vertices"]


@dataclass(frozen=True)
class VertexFlow:
    """Flow rows: one per (visible vertex, camera).

    Attributes
    ----------
    vertex, camera : (n,) int64
        The vertex index and the camera index of each row.
    pixel : (n, 2) float64
        Projection (u, v) of the vertex in the first frame, pixels.
    flow : (n, 2) float64
        Its measured displacement to the second frame, pixels.
    jacobian : (n, 2, 3) float64
        d(u, v) / d(x_world) of the camera's projection at the vertex, pixels per metre.
    confidence : (n,) float64
        In (0, 1]: ``exp(-(e_fb / fb_tolerance)^2)`` of the forward-backward error e_fb (pixels).
    """

    vertex: np.ndarray
    camera: np.ndarray
    pixel: np.ndarray
    flow: np.ndarray
    jacobian: np.ndarray
    confidence: np.ndarray

    def __len__(self) -> int:
        return len(self.vertex)


def _gray(image: np.ndarray, name: str) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] == 3:
        img = cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_RGB2GRAY)
    if img.ndim != 2 or img.dtype != np.uint8:
        raise ValueError(f"{name}: expected an (H, W, 3) or (H, W) uint8 image, got "
                         f"{img.shape} {img.dtype}")
    return img


def _sample(field: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Bilinear samples of an (H, W, 2) flow field at (n, 2) pixels (integer = pixel centre)."""
    return np.stack([sample_bilinear(field[:, :, k], uv) for k in range(2)], axis=1)


def projection_jacobian(camera: Camera, points_in_world: np.ndarray, *, step: float = 1e-4
                        ) -> np.ndarray:
    """(N, 2, 3) float64 Jacobian d(u, v) / d(x, y, z) of ``camera.project`` in pixels per metre.

    Central differences through the full camera model (distortion included); ``step`` in metres
    (the projection is smooth at the millimetre scale, so the error is far below a pixel/metre).
    """
    x = check_array(points_in_world, "points_in_world", shape=(None, 3))
    n = len(x)
    offs = np.concatenate([np.eye(3) * step, -np.eye(3) * step])  # (6, 3)
    uv = camera.project((x[:, None, :] + offs[None]).reshape(-1, 3)).reshape(n, 6, 2)
    return ((uv[:, :3] - uv[:, 3:]) / (2 * step)).transpose(0, 2, 1)


def _scaled(camera: Camera, scale: float) -> Camera:
    """The camera with its image resampled by ``scale`` (pixel centres stay pixel centres)."""
    if scale == 1.0:
        return camera
    k = camera.K.copy()
    k[:2, :2] *= scale
    k[:2, 2] = (camera.K[:2, 2] + 0.5) * scale - 0.5
    return camera.replace(K=k, width=max(1, int(round(camera.width * scale))),
                          height=max(1, int(round(camera.height * scale))))


def visible_vertices(camera: Camera, vertices: np.ndarray, faces: np.ndarray, *,
                     normals: np.ndarray | None = None, depth_tolerance: float = 0.01,
                     border_px: float = 2.0, occlusion_px: float = 4.0, edge_px: float = 0.0,
                     min_cos: float = 0.2, raster_scale: float = 0.5,
                     fragments: Fragments | None = None) -> np.ndarray:
    """Which vertices ``camera`` sees, from the rasteriser's z-buffer.

    Parameters
    ----------
    camera : Camera
    vertices : (V, 3) float64
        World frame, metres.
    faces : (F, 3) int64
    normals : (V, 3) float64, optional
        Outward unit vertex normals; with them, vertices seen at a grazing angle
        (cosine to the viewing ray below ``min_cos``) are left out.
    depth_tolerance : float
        A vertex is seen when the z-buffer at its pixel is at most this far in front of it, metres.
    border_px : float
        Vertices within about this many pixels of the mesh's silhouette in this view are left
        out (the flow there mixes the surface's and the background's motion).
    occlusion_px : float
        Vertices with a nearer surface (an occluder) within about this many pixels are left out.
    edge_px : float
        Vertices with a farther surface (or none) within about this many pixels are left out:
        on the near side of an outline, over the body or the background, a flow window mixes
        the two surfaces' motions (0: only ``border_px``'s test of the mesh's outline).
    min_cos : float
        See ``normals``.
    raster_scale : float
        The z-buffer is rendered at this fraction of the image size (0.5: 2 px cells, a
        quarter of the full-size cost; a vertex's depth test does not need finer cells).
    fragments : Fragments, optional
        The z-buffer of this mesh through ``camera`` at ``raster_scale`` already rendered
        (``recon.synthflow`` renders it anyway); it is then not rendered again.

    Returns
    -------
    (V,) bool
    """
    v = check_array(vertices, "vertices", shape=(None, 3))
    check_positive(depth_tolerance, "depth_tolerance")
    if not 0.0 < raster_scale <= 1.0:
        raise ValueError(f"raster_scale: expected a value in (0, 1], got {raster_scale!r}")
    low = _scaled(camera, raster_scale)
    frags = rasterize(low, v, faces) if fragments is None else fragments
    if frags.face.shape != (low.height, low.width):
        raise ValueError(f"fragments: expected a {low.width}x{low.height} z-buffer, got "
                         f"{frags.face.shape[1]}x{frags.face.shape[0]}")
    uv, z = low.project_with_depth(v)
    h, w = low.height, low.width
    with np.errstate(invalid="ignore"):
        pix = np.rint(uv)
    ok = (z > 0) & np.all(np.isfinite(pix), axis=1)
    ok &= (pix[:, 0] >= 0) & (pix[:, 0] <= w - 1) & (pix[:, 1] >= 0) & (pix[:, 1] <= h - 1)
    pu = np.where(ok, pix[:, 0], 0).astype(np.int64)
    pv = np.where(ok, pix[:, 1], 0).astype(np.int64)
    inner = frags.mask
    r = int(np.ceil(border_px * raster_scale))
    if r > 0:
        inner = cv2.erode(inner.astype(np.uint8), np.ones((2 * r + 1, 2 * r + 1), np.uint8),
                          borderValue=0).astype(bool)
    ok &= inner[pv, pu]
    ok &= frags.depth[pv, pu] >= z - depth_tolerance
    ro = int(np.ceil(occlusion_px * raster_scale))
    if ro > 0:
        # No other surface in front within ``occlusion_px``: where the mesh is a little off,
        # an occluding limb's outline in the image may cover the vertex (its flow is the limb's).
        # The tolerance grows with the window's size in metres so a surface sloping away from
        # the camera (up to about 60 degrees) does not hide itself.
        near = cv2.erode(np.where(np.isfinite(frags.depth), frags.depth, 1e9).astype(np.float32),
                         np.ones((2 * ro + 1, 2 * ro + 1), np.uint8))
        reach = 2.0 * ro * z / low.K[0, 0]
        ok &= near[pv, pu] >= z - depth_tolerance - reach
    re = int(np.ceil(edge_px * raster_scale))
    if re > 0:
        far = cv2.dilate(np.where(np.isfinite(frags.depth), frags.depth, 1e9).astype(np.float32),
                         np.ones((2 * re + 1, 2 * re + 1), np.uint8))
        ok &= far[pv, pu] <= z + depth_tolerance + 2.0 * re * z / low.K[0, 0]
    if normals is not None:
        n = check_array(normals, "normals", shape=(len(v), 3))
        ray = v - camera.center
        ray /= np.maximum(np.linalg.norm(ray, axis=1, keepdims=True), 1e-12)
        ok &= -np.sum(n * ray, axis=1) >= min_cos
    return ok


def _no_rows() -> VertexFlow:
    return VertexFlow(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 2)),
                      np.zeros((0, 2)), np.zeros((0, 2, 3)), np.zeros(0))


def anchor_arrays(flow: VertexFlow, cameras: Sequence[Camera], origin: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The rows as linearised reprojection constraints of points ``origin`` (``track.Anchors``).

    Parameters
    ----------
    flow : VertexFlow
    cameras : sequence of C Camera
    origin : (n, 3) float64
        Per row, the world point (metres) the tracker moves to make the row's camera see it at
        ``pixel + flow`` (the vertex's own-patch prediction at frame t-1).

    Returns
    -------
    jacobian : (n, 2, 3) float64
        Of each row's projection at ``origin``, pixels per metre.
    target : (n, 2) float64
        ``pixel + flow - project(origin)``, pixels: the displacement its projection must make.
    """
    o = check_array(origin, "origin", shape=(len(flow), 3))
    jac = np.zeros((len(flow), 2, 3))
    target = np.zeros((len(flow), 2))
    for c in np.unique(flow.camera):
        rows = flow.camera == c
        jac[rows] = projection_jacobian(cameras[c], o[rows])
        target[rows] = flow.pixel[rows] + flow.flow[rows] - cameras[c].project(o[rows])
    return jac, target


def anchor_rows(flow: VertexFlow, cameras: Sequence[Camera], origin: np.ndarray, n_vertices: int) -> dict:
    """A frame's anchor rows as ``track.Anchors`` fields (an anchor source's ``rows``).

    Parameters
    ----------
    flow : VertexFlow
    cameras : sequence of C Camera
    origin : (V, 3) float64
        The tracker's own-patch predictions where the flow was measured, for every vertex.
    n_vertices : int
        V, the tracked mesh's vertex count (``origin`` is checked against it).
    """
    o = check_array(origin, "origin", shape=(n_vertices, 3))[flow.vertex]
    jac, target = anchor_arrays(flow, cameras, o)
    return {"vertex": flow.vertex, "origin": o, "jacobian": jac, "target": target, "weight": flow.confidence}
