"""Per-vertex colour of a mesh from calibrated colour images: visibility-weighted medians.

For one frame, each camera contributes a sample per vertex (the image bilinearly sampled at the
vertex's projection) when the vertex is visible there:

- in front of the z-buffer of the mesh itself (``recon.raster.rasterize``): no surface nearer
  than ``depth_tolerance`` plus two pixel footprints along the vertex's ray (the z-buffer is
  sampled at the nearest pixel centre, so a slanted surface differs from the vertex depth by
  about a footprint);
- inside the covered region shrunk by one pixel (and inside the input silhouette when given),
  so the bilinear sample never mixes in background pixels at the rim;
- facing the camera: ``cos`` of the angle between the vertex normal and the direction to the
  camera at least ``min_cos``.

The sample's weight is that cosine (a surface seen face on covers more pixels and is less
blurred). The frame's colour is the weighted median per channel over cameras, which ignores a
minority of cameras that disagree (a specular highlight, an occluder the mesh does not contain,
a mis-segmented rim); the static colour of a sequence ("albedo") is the weighted median over
frames of the per-frame colours, weighted by each frame's total sample weight. Lighting is not
removed: the static colour is the surface as the cameras saw it on average.

Colours are sRGB in [0, 1] (float64) in the functions, as the images are; files store uint8.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from mvtrack.checks import check_array
from mvtrack.geometry import mesh_edges, sample_bilinear, vertex_normals
from mvtrack.recon.camera import Camera
from mvtrack.recon.raster import rasterize

__all__ = ["ViewSamples", "FrameColour", "view_samples", "frame_colour", "weighted_median", "static_colour",
           "fill_unseen", "srgb_to_linear", "SequenceColour", "sequence_colour", "to_uint8"]

MIN_COS = 0.2  # views more grazing than ~78 degrees sample a smeared, rim-contaminated colour
DEPTH_TOLERANCE = 0.01  # metres beyond the z-buffer still counted as the same surface


@dataclass(frozen=True)
class ViewSamples:
    """What one camera sees of each vertex.

    Attributes
    ----------
    colour : (V, 3) float64
        sRGB in [0, 1] sampled at the vertex's projection (0 where ``weight`` is 0).
    weight : (V,) float64
        ``cos`` of the viewing angle where visible, else 0.
    """

    colour: np.ndarray
    weight: np.ndarray


@dataclass(frozen=True)
class FrameColour:
    """The colour of each vertex in one frame.

    Attributes
    ----------
    colour : (V, 3) float64
        Weighted median over cameras, sRGB in [0, 1]; NaN where no camera sees the vertex.
    weight : (V,) float64
        Summed sample weight (0 where unseen).
    views : (V,) int64
        Number of cameras that see the vertex.
    """

    colour: np.ndarray
    weight: np.ndarray
    views: np.ndarray

    @property
    def seen(self) -> np.ndarray:
        """(V,) bool: some camera sees the vertex."""
        return self.views > 0


def _check_mesh(vertices, faces):
    v = check_array(vertices, "vertices", shape=(None, 3))
    f = check_array(faces, "faces", shape=(None, 3), dtype=np.int64)
    if f.size and (f.min() < 0 or f.max() >= v.shape[0]):
        raise ValueError(f"faces: indices must lie in [0, {v.shape[0]}), got [{f.min()}, {f.max()}]")
    return v, f


def _as_unit_rgb(image: np.ndarray, camera: Camera) -> np.ndarray:
    img = check_array(image, f"image of camera {camera.name!r}", shape=(camera.height, camera.width, 3), dtype=None)
    if img.dtype != np.uint8:
        raise ValueError(f"image of camera {camera.name!r}: expected uint8 RGB, got {img.dtype}")
    return img.astype(np.float64) / 255.0


def view_samples(camera: Camera, image: np.ndarray, vertices: np.ndarray, faces: np.ndarray, *,
                 normals: np.ndarray | None = None, mask: np.ndarray | None = None,
                 min_cos: float = MIN_COS, depth_tolerance: float = DEPTH_TOLERANCE) -> ViewSamples:
    """Colour samples and visibility weights of the vertices in one camera.

    Parameters
    ----------
    camera : Camera
    image : (H, W, 3) uint8
        The camera's RGB frame.
    vertices : (V, 3) float64
        World positions, metres.
    faces : (F, 3) int64
        Counter-clockwise seen from outside.
    normals : (V, 3) float64, optional
        Unit outward vertex normals (default: area-weighted from the faces).
    mask : (H, W) bool, optional
        The input silhouette: samples are taken only inside it (shrunk by one pixel).
    min_cos : float
        Smallest cosine of the viewing angle that counts.
    depth_tolerance : float
        Metres behind the z-buffer's surface still counted as visible (plus two pixel footprints).

    Returns
    -------
    ViewSamples
    """
    v, f = _check_mesh(vertices, faces)
    n = vertex_normals(v, f) if normals is None else check_array(normals, "normals", shape=v.shape)
    rgb = _as_unit_rgb(image, camera)
    covered = rasterize(camera, v, f)
    inside = covered.mask
    if mask is not None:
        inside = inside & check_array(mask, f"mask of camera {camera.name!r}",
                                      shape=(camera.height, camera.width), dtype=bool)
    inside = cv2.erode(inside.astype(np.uint8), np.ones((3, 3), np.uint8), borderValue=0).astype(bool)

    uv, z = camera.project_with_depth(v)
    weight = np.zeros(len(v))
    colour = np.zeros((len(v), 3))
    pix = np.rint(uv)
    ok = (z > 0) & np.all(np.isfinite(uv), axis=1)
    ok &= (pix[:, 0] >= 0) & (pix[:, 0] < camera.width) & (pix[:, 1] >= 0) & (pix[:, 1] < camera.height)
    idx = np.nonzero(ok)[0]
    pu, pv = pix[idx, 0].astype(np.int64), pix[idx, 1].astype(np.int64)
    footprint = z[idx] / min(camera.K[0, 0], camera.K[1, 1])  # metres per pixel at the vertex
    visible = inside[pv, pu] & (z[idx] <= covered.depth[pv, pu] + depth_tolerance + 2.0 * footprint)
    to_cam = camera.center - v[idx]
    cos = np.einsum("ij,ij->i", n[idx], to_cam) / np.linalg.norm(to_cam, axis=1)
    visible &= cos >= min_cos
    idx, cos = idx[visible], cos[visible]
    if idx.size:
        for ch in range(3):
            colour[idx, ch] = sample_bilinear(rgb[:, :, ch], uv[idx])
        weight[idx] = cos
    return ViewSamples(colour, weight)


def weighted_median(values: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Per-channel weighted median along axis 1.

    Parameters
    ----------
    values : (N, S, K) float
        S samples of K channels for each of N items.
    weights : (N, S) float
        Non-negative sample weights; an item whose weights sum to 0 gets NaN.

    Returns
    -------
    (N, K) float64
        The smallest sample value at which the cumulative weight reaches half the total
        (the lower weighted median).
    """
    x = check_array(values, "values", shape=(None, None, None))
    w = check_array(weights, "weights", shape=x.shape[:2])
    if np.any(w < 0):
        raise ValueError("weights: must be non-negative")
    total = w.sum(axis=1)
    out = np.full((x.shape[0], x.shape[2]), np.nan)
    has = total > 0
    if not has.any():
        return out
    x, w, total = x[has], w[has], total[has]
    order = np.argsort(x, axis=1, kind="stable")  # (N, S, K)
    sw = np.take_along_axis(np.broadcast_to(w[:, :, None], x.shape), order, axis=1)
    cum = np.cumsum(sw, axis=1)
    # first sample whose cumulative weight reaches half (a tiny slack for float sums)
    pick = np.argmax(cum >= 0.5 * total[:, None, None] * (1 - 1e-12), axis=1)  # (N, K)
    sx = np.take_along_axis(x, order, axis=1)
    out[has] = np.take_along_axis(sx, pick[:, None, :], axis=1)[:, 0, :]
    return out


def frame_colour(cameras: list[Camera], images: list[np.ndarray], vertices: np.ndarray, faces: np.ndarray, *,
                 masks: list[np.ndarray] | None = None, min_cos: float = MIN_COS,
                 depth_tolerance: float = DEPTH_TOLERANCE) -> FrameColour:
    """Colour of every vertex in one frame: the weighted median over the cameras that see it.

    Parameters
    ----------
    cameras : list of C Camera
    images : list of C (H, W, 3) uint8
        The frame's RGB image per camera, in the order of ``cameras``.
    vertices : (V, 3) float64
        World positions of the mesh in this frame, metres.
    faces : (F, 3) int64
    masks : list of C (H, W) bool, optional
        Input silhouettes (see ``view_samples``).
    min_cos, depth_tolerance : float
        See ``view_samples``.

    Returns
    -------
    FrameColour
    """
    if len(images) != len(cameras):
        raise ValueError(f"images: expected {len(cameras)} (one per camera), got {len(images)}")
    if masks is not None and len(masks) != len(cameras):
        raise ValueError(f"masks: expected {len(cameras)} (one per camera), got {len(masks)}")
    v, f = _check_mesh(vertices, faces)
    n = vertex_normals(v, f)
    samples = [view_samples(cam, img, v, f, normals=n, mask=None if masks is None else masks[i],
                            min_cos=min_cos, depth_tolerance=depth_tolerance)
               for i, (cam, img) in enumerate(zip(cameras, images))]
    colours = np.stack([s.colour for s in samples], axis=1)  # (V, C, 3)
    weights = np.stack([s.weight for s in samples], axis=1)  # (V, C)
    return FrameColour(weighted_median(colours, weights), weights.sum(axis=1),
                       (weights > 0).sum(axis=1).astype(np.int64))


def static_colour(colours: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """One colour per vertex over a sequence: the weighted median over frames.

    Parameters
    ----------
    colours : (T, V, 3) float
        Per-frame colours (NaN where unseen, as ``FrameColour.colour``).
    weights : (T, V) float
        Per-frame summed sample weights (``FrameColour.weight``; 0 where unseen).

    Returns
    -------
    (V, 3) float64
        NaN where no frame sees the vertex.
    """
    c = check_array(colours, "colours", shape=(None, None, 3), finite=False)
    w = check_array(weights, "weights", shape=c.shape[:2])
    unseen = ~np.all(np.isfinite(c), axis=2)
    if np.any(w[unseen] > 0):
        raise ValueError("colours: NaN where weights are positive")
    c = np.where(unseen[..., None], 0.0, c)
    return weighted_median(np.swapaxes(c, 0, 1), w.T)


def fill_unseen(colours: np.ndarray, faces: np.ndarray, *, default: float = 0.5) -> np.ndarray:
    """Give unseen vertices (NaN rows) the mean colour of their seen mesh neighbours, repeatedly.

    Vertices no camera saw (under the arms, between the feet) get a plausible colour from the
    surrounding surface instead of a hole; a component no camera saw at all gets ``default`` grey.

    Parameters
    ----------
    colours : (V, 3) float64
        NaN rows are unseen.
    faces : (F, 3) int64

    Returns
    -------
    (V, 3) float64
        No NaN left.
    """
    c = check_array(colours, "colours", shape=(None, 3), finite=False, copy=True)
    f = check_array(faces, "faces", shape=(None, 3), dtype=np.int64)
    e = mesh_edges(f)
    e = np.concatenate([e, e[:, ::-1]])  # both directions
    known = np.all(np.isfinite(c), axis=1)
    while not known.all():
        src = known[e[:, 0]] & ~known[e[:, 1]]
        if not src.any():
            break
        dst = e[src, 1]
        total = np.zeros_like(c)
        np.add.at(total, dst, c[e[src, 0]])
        count = np.bincount(dst, minlength=len(c))
        new = count > 0
        c[new] = total[new] / count[new, None]
        known |= new
    c[~known] = default
    return c


def srgb_to_linear(colours: np.ndarray) -> np.ndarray:
    """sRGB-encoded values in [0, 1] to linear light (IEC 61966-2-1), for glTF and USD colours."""
    c = np.clip(np.asarray(colours, dtype=np.float64), 0.0, 1.0)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


@dataclass(frozen=True)
class SequenceColour:
    """Per-vertex colours of a tracked sequence.

    Attributes
    ----------
    colours : (T, V, 3) float64
        Per-frame colours, sRGB in [0, 1]; a vertex unseen in a frame takes its static colour.
    albedo : (V, 3) float64
        The static colour (weighted median over frames); vertices never seen take their
        neighbours' colour (``fill_unseen``).
    seen : (T, V) bool
        Some camera saw the vertex in that frame.
    """

    colours: np.ndarray
    albedo: np.ndarray
    seen: np.ndarray


def sequence_colour(frames: list[FrameColour], faces: np.ndarray) -> SequenceColour:
    """Combine the ``frame_colour`` results of a sequence (same vertices every frame).

    Parameters
    ----------
    frames : list of T FrameColour
    faces : (F, 3) int64
        The fixed faces (for filling vertices that no camera saw).

    Returns
    -------
    SequenceColour
    """
    if not frames:
        raise ValueError("frames: empty sequence")
    V = frames[0].colour.shape[0]
    if any(fc.colour.shape != (V, 3) for fc in frames):
        raise ValueError(f"frames: every frame must colour the same {V} vertices")
    colours = np.stack([fc.colour for fc in frames])
    weights = np.stack([fc.weight for fc in frames])
    albedo = fill_unseen(static_colour(colours, weights), faces)
    seen = np.stack([fc.seen for fc in frames])
    filled = np.where(seen[..., None], colours, albedo[None])
    return SequenceColour(filled, albedo, seen)


def to_uint8(colours: np.ndarray) -> np.ndarray:
    """[0, 1] colours to uint8 (rounded, clipped)."""
    return np.clip(np.rint(np.asarray(colours, dtype=np.float64) * 255.0), 0, 255).astype(np.uint8)
