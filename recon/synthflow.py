"""Appearance targets by analysis by synthesis: flow from a frame-0-textured render to frame t.

Point tracks between consecutive frames (``bench/point_tracks.py``, measured and left out) are
born at the tracked mesh's projection, which has already slid, and keyed tracks exist only where
the same camera saw the vertex in frame 0.
Here the reference's frame-0 pose and frame-0 images define every vertex's material point
once, and each frame's targets are measured against that texture, so they carry no drift:

1. **Texture** (once): per face of the reference at frame 0, the camera that sees it most
   frontally (its centroid on that camera's frame-0 z-buffer, cosine to the ray >=
   ``min_cos``); a surface point's colour is that camera's frame-0 grey value where the
   point projects (checked again per pixel on the z-buffer).
2. **Synthesis** (frame t, camera c): the mesh at the frame's geometry-only fit (the
   tracker's EM mesh of frame t, before the anchors) is rasterised into c
   (``recon.raster.rasterize``: face and perspective-correct barycentrics per pixel); each
   covered pixel's (face, bary) is a material point, placed on the frame-0 mesh and coloured
   from the texture. The synthesized image shows where each material point would appear if
   that fit had not slid, so the flow below is the slide alone, a few pixels, not the frame's
   motion.
3. **Flow**: both images are normalised locally (mean and contrast over a Gaussian window of
   ``sigma`` px, inside their masks: the renders are lit, and shading changes as the surface
   turns against the light), the background blanked, and OpenCV's DIS flow is taken from the
   synthesized image to the real frame t and back. At a visible vertex's projection p (the
   synthesized image shows its material point there), ``p + flow(p)`` is where its material
   point is in the real image: the row's target. A row is kept only where the two images
   agree there (normalised cross-correlation of 9x9 windows >= ``min_ncc``); the
   forward-backward check of the point tracks is optional (``backward``): with the
   agreement test it changes nothing measurable and costs a quarter of the time.

Every vertex that camera c sees at frame t gets a row if its material point was seen by any
camera in frame 0, whether or not c saw it then. ``SynthFlowAnchorSource`` keeps no state
between frames (nothing to save or resume); ``anchor_source`` builds it from a scene.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from pathlib import Path

import cv2
import numpy as np
from mvtrack.checks import check_array, check_positive
from mvtrack.geometry import face_normals, vertex_normals
from mvtrack.recon.camera import Camera
from mvtrack.recon.fileio import read_mask
from mvtrack.recon.flow import (
    VertexFlow,
    _gray,
    _no_rows,
    _sample,
    anchor_rows,
    projection_jacobian,
    visible_vertices,
)
from mvtrack.recon.layout import RunLayout
from mvtrack.recon.raster import rasterize

__all__ = ["FrameTexture", "SynthFlowAnchorSource", "anchor_source", "normalise", "synthflow_rows"]


def _crop(camera: Camera, box: tuple[int, int, int, int]) -> Camera:
    """The camera restricted to the pixel box (u0, v0, u1, v1), end exclusive."""
    u0, v0, u1, v1 = box
    k = camera.K.copy()
    k[0, 2] -= u0
    k[1, 2] -= v0
    return camera.replace(K=k, width=int(u1 - u0), height=int(v1 - v0))


def normalise(gray: np.ndarray, mask: np.ndarray, sigma: float) -> np.ndarray:
    """(H, W) uint8: ``gray`` minus its local mean over its mask, over its local contrast.

    Gaussian windows of ``sigma`` pixels, normalised convolution (only pixels inside ``mask``
    count), so a dark background or an uncovered pixel does not bleed into the statistics; the
    result is 128 + 32 * z clipped to [0, 255], 128 outside the mask.
    """
    g = np.asarray(gray, np.float32)
    m = np.asarray(mask, np.float32)
    k = (0, 0)
    den = np.maximum(cv2.GaussianBlur(m, k, sigma), 1e-3)
    mean = cv2.GaussianBlur(g * m, k, sigma) / den
    d = (g - mean) * m
    var = cv2.GaussianBlur(d * d, k, sigma) / den
    z = d / np.sqrt(var + 4.0)  # 2 grey levels: flat regions stay flat
    out = np.clip(128.0 + 32.0 * z, 0, 255)
    return np.where(mask, out, 128.0).astype(np.uint8)


class FrameTexture:
    """The reference's frame-0 surface, coloured from the frame-0 images.

    Parameters
    ----------
    cameras : sequence of C Camera
    images : sequence of C (H, W, 3) or (H, W) uint8
        The frame-0 colour frames.
    vertices : (V, 3) float64
        The reference mesh at frame 0 (metres).
    faces : (F, 3) int64
    masks : sequence of C (H, W) bool, optional
        Frame 0's silhouettes: texture samples outside them are invalid.
    min_cos : float
        A camera textures a face only if it sees it at a cosine of at least this.
    depth_tolerance : float
        Metres: a point is visible in a frame-0 view when the z-buffer there is at most this
        far in front of it.
    grid : int
        ``cached_colour``'s samples per face edge.
    """

    def __init__(self, cameras: Sequence[Camera], images: Sequence[np.ndarray], vertices: np.ndarray,
                 faces: np.ndarray, *, masks: Sequence[np.ndarray] | None = None, min_cos: float = 0.3,
                 depth_tolerance: float = 0.01, grid: int = 6) -> None:
        self.cameras = list(cameras)
        self.vertices = check_array(vertices, "vertices", shape=(None, 3))
        self.faces = check_array(faces, "faces", shape=(None, 3), dtype=np.int64)
        if len(images) != len(self.cameras):
            raise ValueError(f"images: expected one per camera ({len(self.cameras)}), got {len(images)}")
        self.depth_tolerance = float(depth_tolerance)
        self.grid = int(grid)
        self._grid_values: np.ndarray | None = None
        self._grid_index: np.ndarray | None = None
        self.gray = []
        self.depth = []
        centroid = self.vertices[self.faces].mean(axis=1)
        fn = face_normals(self.vertices, self.faces)
        fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-300)
        score = np.full((len(self.cameras), len(self.faces)), -np.inf)
        for c, cam in enumerate(self.cameras):
            g = _gray(images[c], f"images[{c}]").astype(np.float32)
            if masks is not None:
                g = np.where(np.asarray(masks[c], bool), g, np.nan).astype(np.float32)
            self.gray.append(g)
            frags = rasterize(cam, self.vertices, self.faces)
            self.depth.append(frags.depth.astype(np.float32))
            ray = centroid - cam.center
            ray /= np.maximum(np.linalg.norm(ray, axis=1, keepdims=True), 1e-300)
            cos = -np.sum(fn * ray, axis=1)
            seen = self._visible(c, centroid)
            score[c] = np.where(seen & (cos >= min_cos), cos, -np.inf)
        self.source = np.where(np.isfinite(score.max(axis=0)), score.argmax(axis=0), -1)
        self._textured = np.isfinite(score)  # (C, F): camera c may texture face f

    def _visible(self, c: int, points: np.ndarray) -> np.ndarray:
        cam = self.cameras[c]
        uv, z = cam.project_with_depth(points)
        with np.errstate(invalid="ignore"):
            pix = np.rint(uv)
        ok = (z > 0) & np.all(np.isfinite(pix), axis=1)
        ok &= (pix[:, 0] >= 0) & (pix[:, 0] <= cam.width - 1) & (pix[:, 1] >= 0) & (pix[:, 1] <= cam.height - 1)
        pu = np.where(ok, pix[:, 0], 0).astype(np.int64)
        pv = np.where(ok, pix[:, 1], 0).astype(np.int64)
        return ok & (self.depth[c][pv, pu] >= z - self.depth_tolerance)

    def cached_colour(self, face: np.ndarray, bary: np.ndarray) -> np.ndarray:
        """``colour(face, bary)`` from a per-face grid of samples (taken once: ``grid`` + 1
        points along each edge, (grid + 1)(grid + 2) / 2 per face), interpolated linearly in
        the face: the same surface texture without projecting into the texture's cameras
        every frame. NaN where a corner of the point's grid cell is not textured."""
        n = self.grid
        if self._grid_values is None:
            i, j = (x.ravel() for x in np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij"))
            inside = i + j <= n
            i, j = i[inside], j[inside]
            self._grid_index = np.full((n + 2, n + 2), 0, np.int64)
            self._grid_index[i, j] = np.arange(len(i))
            b = np.stack([n - i - j, i, j], axis=1) / n
            nf = len(self.faces)
            vals = self.colour(np.repeat(np.arange(nf), len(i)), np.tile(b, (nf, 1)))
            self._grid_values = vals.reshape(nf, len(i))
        x = np.clip(bary[:, 1], 0.0, 1.0) * n
        y = np.clip(bary[:, 2], 0.0, 1.0) * n
        i = np.minimum(np.floor(x).astype(np.int64), n - 1)
        j = np.minimum(np.floor(y).astype(np.int64), n - 1)
        fx, fy = x - i, y - j
        upper = (fx + fy > 1.0) & (i + j < n - 1)
        fx = np.where((i + j >= n - 1) & ~upper, np.minimum(fx, 1.0 - fy), fx)  # the edge's last cell
        g, vals = self._grid_index, self._grid_values
        c00 = vals[face, g[i, j]]
        c10 = vals[face, g[np.minimum(i + 1, n), j]]
        c01 = vals[face, g[i, np.minimum(j + 1, n)]]
        c11 = vals[face, g[np.minimum(i + 1, n), np.minimum(j + 1, n)]]
        low = (1.0 - fx - fy) * c00 + fx * c10 + fy * c01
        high = (fx + fy - 1.0) * c11 + (1.0 - fy) * c10 + (1.0 - fx) * c01
        return np.where(upper, high, low)

    def colour(self, face: np.ndarray, bary: np.ndarray, prefer: int | None = None) -> np.ndarray:
        """(n,) float64 grey value of the surface points (face, bary) (NaN: not textured).

        ``prefer``: a camera whose own frame-0 image textures the faces it saw (at a cosine of
        at least ``min_cos``), the most frontal camera the others."""
        x0 = np.einsum("ni,nij->nj", bary, self.vertices[self.faces[face]])
        src = self.source[face]
        if prefer is not None:
            src = np.where(self._textured[prefer, face], prefer, src)
        out = np.full(len(face), np.nan)
        for s in np.unique(src[src >= 0]):
            r = np.flatnonzero(src == s)
            ok = self._visible(int(s), x0[r])
            r = r[ok]
            if len(r) == 0:
                continue
            uv = self.cameras[s].project(x0[r]).astype(np.float32)
            for k in range(0, len(r), 30000):  # cv2.remap: maps shorter than 32767 rows
                q = slice(k, k + 30000)
                out[r[q]] = cv2.remap(self.gray[s], uv[q, 0].reshape(-1, 1), uv[q, 1].reshape(-1, 1),
                                      cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan)[:, 0]
        return out


_PRESETS = {"ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST, "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
            "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM}


def _box(cam: Camera, uv: np.ndarray, margin: int) -> tuple[int, int, int, int] | None:
    uv = uv[np.all(np.isfinite(uv), axis=1)]
    if len(uv) == 0:
        return None
    u0 = max(int(np.floor(uv[:, 0].min())) - margin, 0)
    v0 = max(int(np.floor(uv[:, 1].min())) - margin, 0)
    u1 = min(int(np.ceil(uv[:, 0].max())) + margin + 1, cam.width)
    v1 = min(int(np.ceil(uv[:, 1].max())) + margin + 1, cam.height)
    if u1 - u0 < 8 or v1 - v0 < 8:
        return None
    return u0, v0, u1, v1


def _patch_ncc(a: np.ndarray, b: np.ndarray, pa: np.ndarray, pb: np.ndarray, half: int) -> np.ndarray:
    """(n,) normalised cross-correlation of the (2 half + 1)^2 windows of image ``a`` at the
    points ``pa`` and of image ``b`` at ``pb`` (bilinear; (n, 2) pixel coordinates)."""
    g = np.arange(-half, half + 1, dtype=np.float32)
    du, dv = (x.ravel() for x in np.meshgrid(g, g))
    out = []
    for img, p in ((a, pa), (b, pb)):
        mu = (p[:, 0:1].astype(np.float32) + du).astype(np.float32)
        mv = (p[:, 1:2].astype(np.float32) + dv).astype(np.float32)
        w = cv2.remap(np.asarray(img, np.float32), mu, mv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        out.append(w - w.mean(axis=1, keepdims=True))
    wa, wb = out
    den = np.sqrt(np.sum(wa * wa, axis=1) * np.sum(wb * wb, axis=1))
    return np.sum(wa * wb, axis=1) / np.maximum(den, 1e-6)


def synthflow_rows(texture: FrameTexture, cameras: Sequence[Camera], images: Sequence[np.ndarray],
                   vertices: np.ndarray, *, masks: Sequence[np.ndarray] | None = None,
                   normals: np.ndarray | None = None, edge_px: float = 4.0, sigma: float = 3.0,
                   fb_tolerance: float = 0.5, max_fb_error: float = 2.0, margin: int = 16,
                   preset: str = "medium", same_camera: bool = False, min_ncc: float = 0.5,
                   ncc_half: int = 4, backward: bool = False, only: Sequence[int] | None = None,
                   debug: dict | None = None) -> VertexFlow:
    """Per camera, flow from the synthesized image of ``vertices`` to the real image.

    Parameters
    ----------
    texture : FrameTexture
    cameras : sequence of C Camera
    images : sequence of C (H, W, 3) uint8
        Frame t.
    vertices : (V, 3) float64
        The predicted mesh (same faces as the texture's): the pose the synthesized images show.
    masks : sequence of C (H, W) bool, optional
        Frame t's silhouettes (the real image's background is blanked).
    normals, edge_px : see ``recon.flow.visible_vertices`` (which vertices get rows).
    sigma : float
        The local normalisation's window (pixels).
    fb_tolerance, max_fb_error : float
        As ``recon.flow.vertex_flow``.
    margin : int
        Pixels around the projected mesh's box the flow is computed on.
    preset : {"ultrafast", "fast", "medium"}
        OpenCV DIS preset.
    same_camera : bool
        Texture camera c's synthesized image from c's own frame-0 image where c saw the
        surface then (``FrameTexture.colour``'s ``prefer``), else from the most frontal camera.
    min_ncc, ncc_half : float, int
        The synthesized and the real image must agree where the flow maps one onto the
        other: a row is kept only if the normalised cross-correlation of the (2 ncc_half + 1)^2
        window of the normalised synthesized image at the vertex and of the normalised real
        image at its target is at least ``min_ncc`` (-1 keeps every row). Measured on the
        dancer (docs/tracking.md): the rows below 0.5 are a quarter of them and hold most of the
        tail (p90 1.8 -> 1.0 px from the material points).
    backward : bool
        Also the flow back from the real to the synthesized image, and the rows'
        forward-backward error (confidence exp(-(e_fb / fb_tolerance)^2), dropped above
        ``max_fb_error``). Off: with the NCC test it changes the rows' error by 0.02 px p90
        (docs/tracking.md) and costs a quarter of the time; every row's confidence is 1.
    only : sequence of int, optional
        Measure the rows of these cameras only (indices into ``cameras``, increasing; the
        rows' ``camera`` stays the index into ``cameras``): the rows of a camera do not
        depend on the others', so the rows of two halves, concatenated, are those of all.
    debug : dict, optional
        Filled with the per-camera normalised images (``synth``, ``real``, ``box``).

    Returns
    -------
    VertexFlow
        ``pixel``: the vertex's projection in ``vertices``' pose; ``pixel + flow``: where its
        material point is in the real frame t.
    """
    v = check_array(vertices, "vertices", shape=(len(texture.vertices), 3))
    check_positive(sigma, "sigma")
    if preset not in _PRESETS:
        raise ValueError(f"preset: expected one of {sorted(_PRESETS)}, got {preset!r}")
    faces = texture.faces
    if normals is None:
        normals = vertex_normals(v, faces)
    rows = []
    for c in range(len(cameras)) if only is None else only:
        cam = cameras[c]
        box = _box(cam, cam.project(v), margin)
        if box is None:
            continue
        u0, v0, u1, v1 = box
        crop = _crop(cam, box)
        frags = rasterize(crop, v, faces)
        # the same z-buffer says which vertices get rows (full resolution: one render, not two)
        seen = np.flatnonzero(visible_vertices(crop, v, faces, normals=normals, edge_px=edge_px,
                                               raster_scale=1.0, fragments=frags))
        if len(seen) == 0:
            continue
        cov = frags.face >= 0
        synth = np.zeros(frags.face.shape, np.float32)
        col = (texture.colour(frags.face[cov], frags.bary[cov], prefer=c) if same_camera
               else texture.cached_colour(frags.face[cov], frags.bary[cov]))
        valid = np.zeros_like(cov)
        valid[cov] = np.isfinite(col)
        synth[cov] = np.nan_to_num(col, nan=0.0)
        g = _gray(images[c], f"images[{c}]")[v0:v1, u0:u1]
        m = np.ones(g.shape, bool) if masks is None else np.asarray(masks[c], bool)[v0:v1, u0:u1]
        s8 = normalise(synth, valid, sigma)
        r8 = normalise(g, m, sigma)
        dis = cv2.DISOpticalFlow_create(_PRESETS[preset])
        fwd = dis.calc(s8, r8, None)
        bwd = dis.calc(r8, s8, None) if backward else None
        if debug is not None:
            debug.setdefault("synth", []).append(s8)
            debug.setdefault("real", []).append(r8)
            debug.setdefault("box", []).append(box)
            debug.setdefault("camera", []).append(c)
        p = cam.project(v[seen])
        pc = p - np.array([u0, v0])
        pix = np.clip(np.rint(pc).astype(np.int64), 0, [u1 - u0 - 1, v1 - v0 - 1])
        ok = valid[pix[:, 1], pix[:, 0]]
        d = _sample(fwd, pc)
        fb = np.linalg.norm(d + _sample(bwd, pc + d), axis=1) if backward else np.zeros(len(pc))
        keep = ok & np.all(np.isfinite(d), axis=1)
        if backward:
            keep &= fb <= max_fb_error
        if min_ncc > -1 and np.any(keep):
            ncc = np.full(len(pc), -1.0)
            ncc[keep] = _patch_ncc(s8, r8, pc[keep], pc[keep] + d[keep], ncc_half)
            keep &= ncc >= min_ncc
        s = seen[keep]
        rows.append((s, np.full(len(s), c), p[keep], d[keep], projection_jacobian(cam, v[s]),
                     np.exp(-(fb[keep] / fb_tolerance) ** 2)))
    if not rows:
        return _no_rows()
    cols = [np.concatenate(x) for x in zip(*rows)]
    return VertexFlow(cols[0].astype(np.int64), cols[1].astype(np.int64), *cols[2:])


class SynthFlowAnchorSource:
    """Anchor rows of a sequence by analysis by synthesis: each frame's targets come from the
    flow between the frame's geometry-only fit, textured from the key frame, and the frame's
    real images (``track.SequenceTracker.anchors`` asks for them at that fit).

    Parameters
    ----------
    cameras : sequence of C Camera
    faces : (F, 3) int64
    n_vertices : int
    images : callable
        ``images(t)`` -> the C colour frames of frame t.
    masks : callable, optional
        ``masks(t)`` -> the C silhouettes of frame t.
    key_frame : int
        The reference frame (its images texture the mesh).
    key_vertices : (V, 3) float64
        The reference mesh at ``key_frame``.
    edge_px, sigma, fb_tolerance, max_fb_error, same_camera, min_ncc, backward : see ``synthflow_rows``.
    """

    def __init__(self, cameras: Sequence[Camera], faces: np.ndarray, n_vertices: int, *, images,
                 masks=None, key_frame: int, key_vertices: np.ndarray, edge_px: float = 4.0,
                 sigma: float = 3.0, fb_tolerance: float = 0.5, max_fb_error: float = 2.0,
                 same_camera: bool = False, min_ncc: float = 0.5, backward: bool = False) -> None:
        self.cameras = list(cameras)
        self.faces = check_array(faces, "faces", shape=(None, 3), dtype=np.int64)
        kv = check_array(key_vertices, "key_vertices", shape=(n_vertices, 3))
        self._images, self._masks = images, masks
        self.texture = FrameTexture(self.cameras, list(images(key_frame)), kv, self.faces,
                                    masks=None if masks is None else list(masks(key_frame)))
        self.options = dict(edge_px=float(edge_px), sigma=float(sigma), fb_tolerance=float(fb_tolerance),
                            max_fb_error=float(max_fb_error), same_camera=bool(same_camera),
                            min_ncc=float(min_ncc), backward=bool(backward))
        if not same_camera:  # the texture's per-face samples, before two threads may ask for them
            self.texture.cached_colour(np.zeros(0, np.int64), np.zeros((0, 3)))
        self._lock = threading.Lock()
        self._inputs: tuple[int, list, list | None] | None = None  # the last frame's images, masks

    @property
    def n_cameras(self) -> int:
        """C: ``rows(cameras=)`` takes a range of camera indices."""
        return len(self.cameras)

    def flow(self, images: Sequence[np.ndarray], vertices: np.ndarray,
             masks: Sequence[np.ndarray] | None = None) -> VertexFlow:
        """The rows for frame t's ``images`` (and ``masks``) with the mesh predicted at ``vertices``."""
        return synthflow_rows(self.texture, self.cameras, images, vertices, masks=masks, **self.options)

    def _frame(self, frame: int) -> tuple[list, list | None]:
        # one read of a frame's files when two threads ask for halves of its cameras
        with self._lock:
            if self._inputs is None or self._inputs[0] != frame:
                self._inputs = (frame, list(self._images(frame)),
                                None if self._masks is None else list(self._masks(frame)))
            return self._inputs[1], self._inputs[2]

    def frame_flow(self, frame: int, vertices: np.ndarray, *, cameras: Sequence[int] | None = None) -> VertexFlow:
        """``flow`` of frame ``frame``'s images (and masks) with the mesh at ``vertices``
        (``cameras``: those cameras' rows only)."""
        images, masks = self._frame(frame)
        return synthflow_rows(self.texture, self.cameras, images, vertices, masks=masks, only=cameras, **self.options)

    def rows(self, frame: int, vertices: np.ndarray, origin: np.ndarray, *,
             cameras: Sequence[int] | None = None) -> dict:
        """The anchor rows of ``frame`` (a dict of ``track.Anchors`` fields) with the mesh at
        ``vertices`` (V, 3) (the frame's own geometry-only fit) and ``origin`` (V, 3) (its
        own-patch predictions, ``Anchors.origin``); ``cameras``: of these camera indices only
        (increasing; ``track.SequenceTracker.anchors`` asks for two halves side by side)."""
        fl = self.frame_flow(frame, vertices, cameras=cameras)
        return anchor_rows(fl, self.cameras, origin, len(self.texture.vertices))


def anchor_source(scene, vertices: np.ndarray, faces: np.ndarray, *, key_frame: int,
                  masks: Callable[[int], Sequence[np.ndarray]] | str | Path | RunLayout | None = None
                  ) -> SynthFlowAnchorSource:
    """The appearance anchors' source of a scene, as ``mvtrack track`` builds it.

    Parameters
    ----------
    scene : recon.Scene
        Its cameras and colour frames (``scene.frame``).
    vertices : (V, 3) float64
        The reference mesh at ``key_frame`` (metres, world): the texture's geometry.
    faces : (F, 3) int64
        The reference's faces.
    key_frame : int
        The reference's frame (``track.build_reference``'s ``meta["frame"]``).
    masks : callable or run directory, optional
        ``masks(t)`` -> frame t's C silhouettes (H, W) bool, one per camera of ``scene.cameras``,
        or a run directory (path or ``RunLayout``): its ``silhouettes/``, as ``mvtrack track``
        uses. The background is blanked before the flow; None: not blanked.

    Returns
    -------
    SynthFlowAnchorSource
        For ``track.SequenceTracker.anchors``.
    """
    cams = list(scene.cameras)
    if isinstance(masks, (str, Path, RunLayout)):
        layout = masks if isinstance(masks, RunLayout) else RunLayout(masks)
        masks = lambda t: [read_mask(layout.silhouette(c.name, t), shape=(c.height, c.width))  # noqa: E731
                           for c in cams]
    return SynthFlowAnchorSource(cams, faces, len(vertices), key_frame=key_frame, key_vertices=vertices,
                                 images=lambda t: [scene.frame(c.name, t) for c in cams], masks=masks)
