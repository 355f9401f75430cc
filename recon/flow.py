"""2D motion evidence for the tracker: optical flow at the projections of a mesh's visible vertices.

Between two consecutive colour frames of a camera, dense optical flow (OpenCV's DIS, computed
both ways) is sampled at the pixel of each vertex the camera sees; a forward-backward check
(the backward flow at the flowed pixel must bring it back) gives each sample a confidence. The
tracker (``track.anchors``) turns these rows into a robust reprojection term of its M-step:
the vertex must move so that its projection moves by the measured flow, through the
projection's Jacobian at the vertex, handed over as an array (``track/`` knows no camera).

Visibility comes from the rasteriser's z-buffer (``recon.raster.rasterize``): a vertex is seen
when the nearest surface at its pixel is at its depth. Samples near the mesh's silhouette in
that view (where the flow mixes the body and the background), on faces seen at grazing angles,
or outside the image are left out.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from mvtrack.checks import check_array, check_positive
from mvtrack.recon.camera import Camera
from mvtrack.recon.raster import rasterize

__all__ = ["VertexFlow", "dense_flow", "projection_jacobian", "vertex_flow", "visible_vertices"]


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


_PRESETS = {"ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST,
            "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
            "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM}


def _flow_pair(g0: np.ndarray, g1: np.ndarray, preset: str) -> tuple[np.ndarray, np.ndarray]:
    """Forward and backward DIS flow of two grey images."""
    dis = cv2.DISOpticalFlow_create(_PRESETS[preset])
    return dis.calc(g0, g1, None), dis.calc(g1, g0, None)


def dense_flow(image0: np.ndarray, image1: np.ndarray, *, preset: str = "medium") -> np.ndarray:
    """Dense optical flow from ``image0`` to ``image1`` (OpenCV DIS).

    Parameters
    ----------
    image0, image1 : (H, W, 3) or (H, W) uint8
        Two frames of one camera (RGB or grey).
    preset : {"ultrafast", "fast", "medium"}
        OpenCV's DIS preset (speed against accuracy).

    Returns
    -------
    (H, W, 2) float32
        Per pixel centre (u, v) of ``image0``, its displacement (du, dv) in pixels: the pixel
        moved to (u + du, v + dv) in ``image1``.
    """
    g0, g1 = _gray(image0, "image0"), _gray(image1, "image1")
    if g0.shape != g1.shape:
        raise ValueError(f"image1: expected the shape of image0 {g0.shape}, got {g1.shape}")
    _check_preset(preset)
    return cv2.DISOpticalFlow_create(_PRESETS[preset]).calc(g0, g1, None)


def _check_preset(preset: str) -> None:
    if preset not in _PRESETS:
        raise ValueError(f"preset: expected one of {sorted(_PRESETS)}, got {preset!r}")


def _sample(field: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Bilinear samples of an (H, W, 2) field at (n, 2) pixels (integer = pixel centre)."""
    m = uv.astype(np.float32)
    out = cv2.remap(field, m[:, None, 0].copy(), m[:, None, 1].copy(), cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_REPLICATE)
    return out[:, 0].astype(np.float64)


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
                     border_px: float = 2.0, min_cos: float = 0.2, raster_scale: float = 0.5
                     ) -> np.ndarray:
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
    min_cos : float
        See ``normals``.
    raster_scale : float
        The z-buffer is rendered at this fraction of the image size (0.5: 2 px cells, a
        quarter of the full-size cost; a vertex's depth test does not need finer cells).

    Returns
    -------
    (V,) bool
    """
    v = check_array(vertices, "vertices", shape=(None, 3))
    check_positive(depth_tolerance, "depth_tolerance")
    if not 0.0 < raster_scale <= 1.0:
        raise ValueError(f"raster_scale: expected a value in (0, 1], got {raster_scale!r}")
    low = _scaled(camera, raster_scale)
    frags = rasterize(low, v, faces)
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
    if normals is not None:
        n = check_array(normals, "normals", shape=(len(v), 3))
        ray = v - camera.center
        ray /= np.maximum(np.linalg.norm(ray, axis=1, keepdims=True), 1e-12)
        ok &= -np.sum(n * ray, axis=1) >= min_cos
    return ok


def vertex_flow(cameras: Sequence[Camera], images0: Sequence[np.ndarray],
                images1: Sequence[np.ndarray], vertices: np.ndarray, faces: np.ndarray, *,
                normals: np.ndarray | None = None, fb_tolerance: float = 0.5,
                max_fb_error: float = 2.0, margin: int = 24, preset: str = "medium"
                ) -> VertexFlow:
    """Optical flow at the projections of the visible vertices, in every camera.

    Parameters
    ----------
    cameras : sequence of C Camera
    images0, images1 : sequences of C (H, W, 3) uint8
        Each camera's frame t-1 and frame t.
    vertices : (V, 3) float64
        The mesh at frame t-1 (world frame, metres): where the samples are taken.
    faces : (F, 3) int64
    normals : (V, 3) float64, optional
        Its outward vertex normals (see ``visible_vertices``).
    fb_tolerance : float
        Forward-backward error (pixels) at which the confidence is 1/e.
    max_fb_error : float
        Rows with a larger forward-backward error (pixels) are dropped (occlusions, flow failures).
    margin : int
        The flow is computed on the box around the visible vertices' pixels grown by this
        (pixels): motions larger than it are not measured.
    preset : {"ultrafast", "fast", "medium"}
        OpenCV's DIS preset.

    Returns
    -------
    VertexFlow
        Rows sorted by camera, then vertex.
    """
    if not (len(cameras) == len(images0) == len(images1)):
        raise ValueError(f"images0, images1: expected one image per camera ({len(cameras)}), "
                         f"got {len(images0)} and {len(images1)}")
    check_positive(fb_tolerance, "fb_tolerance")
    check_positive(max_fb_error, "max_fb_error")
    _check_preset(preset)
    v = check_array(vertices, "vertices", shape=(None, 3))
    f = check_array(faces, "faces", shape=(None, 3), dtype=np.int64)
    rows = []
    for c, (cam, im0, im1) in enumerate(zip(cameras, images0, images1)):
        g0, g1 = _gray(im0, f"images0[{c}] ({cam.name})"), _gray(im1, f"images1[{c}] ({cam.name})")
        if g0.shape != (cam.height, cam.width) or g1.shape != g0.shape:
            raise ValueError(f"camera {cam.name!r}: expected {cam.width}x{cam.height} images, got "
                             f"{g0.shape[1]}x{g0.shape[0]} and {g1.shape[1]}x{g1.shape[0]}")
        seen = np.flatnonzero(visible_vertices(cam, v, f, normals=normals))
        if len(seen) == 0:
            continue
        uv = cam.project(v[seen])
        # Flow on the box around the samples only (the subject is a fraction of the image),
        # grown by ``margin`` px so motions up to that size stay inside the crop.
        lo = np.maximum(np.floor(uv.min(axis=0)) - margin, 0).astype(int)
        hi = np.minimum(np.ceil(uv.max(axis=0)) + margin + 1, (cam.width, cam.height)).astype(int)
        crop = np.s_[lo[1]:hi[1], lo[0]:hi[0]]
        fwd, bwd = _flow_pair(np.ascontiguousarray(g0[crop]), np.ascontiguousarray(g1[crop]), preset)
        local = uv - lo
        d = _sample(fwd, local)
        back = _sample(bwd, local + d)
        fb = np.linalg.norm(d + back, axis=1)
        keep = fb <= max_fb_error
        seen, uv, d, fb = seen[keep], uv[keep], d[keep], fb[keep]
        rows.append((seen, np.full(len(seen), c), uv, d, projection_jacobian(cam, v[seen]),
                     np.exp(-(fb / fb_tolerance) ** 2)))
    if not rows:
        return VertexFlow(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 2)),
                          np.zeros((0, 2)), np.zeros((0, 2, 3)), np.zeros(0))
    cols = [np.concatenate(x) for x in zip(*rows)]
    return VertexFlow(cols[0].astype(np.int64), cols[1].astype(np.int64), *cols[2:])
