"""Point tracks between consecutive frames: the appearance anchors' first source, measured and left out.

Kept for ``bench/bench_appearance.py``, which compares it with the product's source
(``mvtrack.recon.synthflow``: flow from the reference's texture rendered at each frame's fit).
Point tracks are born at the tracked mesh's projection, which has already slid, so their targets
carry the drift they should correct; on every bench the synthesized rows did better
(docs/tracking.md, "Appearance anchors" and "Rows at the frame's own fit"). Moved out of
``mvtrack.recon.flow`` with the ``[track] appearance_source`` option (issue 17, session 13).

Between two consecutive colour frames of a camera, optical flow (pyramidal Lucas-Kanade, or
OpenCV's dense DIS, both ways) is measured at the pixel of each vertex the camera sees; a
forward-backward check (the backward flow at the flowed pixel must bring it back) gives each
sample a confidence (``vertex_flow``). ``PointTracks`` carries each vertex's point from frame to
frame against a template, optionally keyed to the reference frame.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
from mvtrack.checks import check_array, check_positive
from mvtrack.recon.camera import Camera
from mvtrack.recon.flow import VertexFlow, _gray, _no_rows, _sample, projection_jacobian, visible_vertices

__all__ = ["PointTracks", "dense_flow", "vertex_flow"]


def _flow_pair(g0: np.ndarray, g1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Forward and backward DIS flow (medium preset) of two grey images."""
    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    return dis.calc(g0, g1, None), dis.calc(g1, g0, None)


def dense_flow(image0: np.ndarray, image1: np.ndarray) -> np.ndarray:
    """Dense optical flow from ``image0`` to ``image1`` (OpenCV DIS, medium preset).

    Parameters
    ----------
    image0, image1 : (H, W, 3) or (H, W) uint8
        Two frames of one camera (RGB or grey).

    Returns
    -------
    (H, W, 2) float32
        Per pixel centre (u, v) of ``image0``, its displacement (du, dv) in pixels: the pixel
        moved to (u + du, v + dv) in ``image1``.
    """
    g0, g1 = _gray(image0, "image0"), _gray(image1, "image1")
    if g0.shape != g1.shape:
        raise ValueError(f"image1: expected the shape of image0 {g0.shape}, got {g1.shape}")
    return cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM).calc(g0, g1, None)


_LK_WINDOW = 7  # pixels: the least biased window on the dancer (docs/tracking.md, appearance)
_LK_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.01)


def _sparse_pair(g0: np.ndarray, g1: np.ndarray, uv: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pyramidal Lucas-Kanade at (n, 2) pixels: displacement, forward-backward error, found."""
    p0 = uv.astype(np.float32)[:, None]
    kw = dict(winSize=(_LK_WINDOW, _LK_WINDOW), maxLevel=3, criteria=_LK_CRITERIA)
    p1, st1, _ = cv2.calcOpticalFlowPyrLK(g0, g1, p0, None, **kw)
    pb, st2, _ = cv2.calcOpticalFlowPyrLK(g1, g0, p1, None, **kw)
    d = (p1[:, 0] - p0[:, 0]).astype(np.float64)
    fb = np.linalg.norm((pb[:, 0] - p0[:, 0]).astype(np.float64), axis=1)
    return d, fb, (st1[:, 0] == 1) & (st2[:, 0] == 1)


def _dense_pair(g0: np.ndarray, g1: np.ndarray, uv: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """DIS flow both ways sampled at (n, 2) pixels: displacement, forward-backward error, found."""
    fwd, bwd = _flow_pair(g0, g1)
    d = _sample(fwd, uv)
    fb = np.linalg.norm(d + _sample(bwd, uv + d), axis=1)
    return d, fb, np.ones(len(uv), bool)


def _grey_blanked(image: np.ndarray, mask: np.ndarray | None, cam: Camera, which: str, c: int
                  ) -> np.ndarray:
    """A camera's frame in grey, the background blanked to the subject's median grey."""
    g = _gray(image, f"images{which}[{c}] ({cam.name})")
    if g.shape != (cam.height, cam.width):
        raise ValueError(f"camera {cam.name!r}: expected {cam.width}x{cam.height} images, got "
                         f"{g.shape[1]}x{g.shape[0]}")
    if mask is None:
        return g
    m = _mask(mask, cam, f"masks{which}")
    return np.ascontiguousarray(_blank(g, m, int(np.median(g[m])) if m.any() else 128))


def _lk_from(template: np.ndarray, image: np.ndarray, origin: np.ndarray, guess: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pyramidal Lucas-Kanade of (n, 2) points ``origin`` of ``template`` into ``image``,
    started at ``guess``: the points found, the forward-backward error (pixels), found."""
    p0 = origin.astype(np.float32)[:, None]
    kw = dict(winSize=(_LK_WINDOW, _LK_WINDOW), maxLevel=3, criteria=_LK_CRITERIA,
              flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
    p1 = np.ascontiguousarray(guess, dtype=np.float32)[:, None].copy()
    p1, st1, _ = cv2.calcOpticalFlowPyrLK(template, image, p0, p1, **kw)
    pb, st2, _ = cv2.calcOpticalFlowPyrLK(image, template, p1, p0.copy(), **kw)
    fb = np.linalg.norm((pb[:, 0] - p0[:, 0]).astype(np.float64), axis=1)
    return p1[:, 0].astype(np.float64), fb, (st1[:, 0] == 1) & (st2[:, 0] == 1)


def _blank(gray: np.ndarray, mask: np.ndarray | None, fill: int) -> np.ndarray:
    return gray if mask is None else np.where(mask, gray, np.uint8(fill))


def vertex_flow(cameras: Sequence[Camera], images0: Sequence[np.ndarray],
                images1: Sequence[np.ndarray], vertices: np.ndarray, faces: np.ndarray, *,
                normals: np.ndarray | None = None, masks0: Sequence[np.ndarray] | None = None,
                masks1: Sequence[np.ndarray] | None = None, method: str = "lk",
                start: np.ndarray | None = None, fb_tolerance: float = 0.5,
                max_fb_error: float = 2.0, margin: int = 24, edge_px: float = 0.0) -> VertexFlow:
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
    masks0, masks1 : sequences of C (H, W) bool, optional
        The silhouettes of the two frames; with them the background is blanked before the flow,
        so the static background cannot pull the flow of thin limbs towards zero.
    method : {"lk", "dis"}
        ``lk``: pyramidal Lucas-Kanade (7x7 window) at the samples; ``dis``: OpenCV's dense
        DIS flow (medium preset) sampled there. On the dancer both under-estimate the motion
        (LK by 7%, DIS by 17-27%), mostly on the near side of outlines, where the window or
        DIS's smoothing mixes a limb with the slower surface behind it (``edge_px``; measured,
        docs/tracking.md).
    start : (C, V, 2) float64, optional
        Where to measure the flow of each visible vertex in each camera (pixels; NaN: at the
        vertex's projection, the default for every vertex): the points of ``PointTracks``.
    fb_tolerance : float
        Forward-backward error (pixels) at which the confidence is 1/e.
    max_fb_error : float
        Rows with a larger forward-backward error (pixels) are dropped (occlusions, flow failures).
    margin : int
        The flow is computed on the box around the visible vertices' pixels grown by this
        (pixels): motions larger than it are not measured.
    edge_px : float
        See ``visible_vertices``.

    Returns
    -------
    VertexFlow
        Rows sorted by camera, then vertex.
    """
    n_cam = len(cameras)
    if not (n_cam == len(images0) == len(images1)):
        raise ValueError(f"images0, images1: expected one image per camera ({n_cam}), "
                         f"got {len(images0)} and {len(images1)}")
    if (masks0 is None) != (masks1 is None) or (masks0 is not None and not
                                                 n_cam == len(masks0) == len(masks1)):
        raise ValueError(f"masks0, masks1: expected both or neither, one mask per camera ({n_cam})")
    if method not in ("lk", "dis"):
        raise ValueError(f"method: expected 'lk' or 'dis', got {method!r}")
    check_positive(fb_tolerance, "fb_tolerance")
    check_positive(max_fb_error, "max_fb_error")
    v = check_array(vertices, "vertices", shape=(None, 3))
    f = check_array(faces, "faces", shape=(None, 3), dtype=np.int64)
    if start is not None:
        start = check_array(start, "start", shape=(n_cam, len(v), 2), finite=False)
    rows = []
    for c, (cam, im0, im1) in enumerate(zip(cameras, images0, images1)):
        g0, g1 = _gray(im0, f"images0[{c}] ({cam.name})"), _gray(im1, f"images1[{c}] ({cam.name})")
        if g0.shape != (cam.height, cam.width) or g1.shape != g0.shape:
            raise ValueError(f"camera {cam.name!r}: expected {cam.width}x{cam.height} images, got "
                             f"{g0.shape[1]}x{g0.shape[0]} and {g1.shape[1]}x{g1.shape[0]}")
        seen = np.flatnonzero(visible_vertices(cam, v, f, normals=normals, edge_px=edge_px))
        if len(seen) == 0:
            continue
        uv = cam.project(v[seen])
        if start is not None:
            given = start[c, seen]
            ok = np.all(np.isfinite(given), axis=1)
            uv[ok] = given[ok]
        # Flow on the box around the samples only (the subject is a fraction of the image),
        # grown by ``margin`` px so motions up to that size stay inside the crop.
        uv = np.clip(uv, 0, (cam.width - 1, cam.height - 1))
        lo = np.maximum(np.floor(uv.min(axis=0)) - margin, 0).astype(int)
        hi = np.minimum(np.ceil(uv.max(axis=0)) + margin + 1, (cam.width, cam.height)).astype(int)
        crop = np.s_[lo[1]:hi[1], lo[0]:hi[0]]
        g0, g1 = g0[crop], g1[crop]
        if masks0 is not None:
            m0 = _mask(masks0[c], cam, "masks0")[crop]
            m1 = _mask(masks1[c], cam, "masks1")[crop]
            fill = int(np.median(g0[m0])) if m0.any() else 128
            g0, g1 = _blank(g0, m0, fill), _blank(g1, m1, fill)
        g0, g1 = np.ascontiguousarray(g0), np.ascontiguousarray(g1)
        d, fb, found = (_sparse_pair if method == "lk" else _dense_pair)(g0, g1, uv - lo)
        keep = found & (fb <= max_fb_error)
        seen, uv, d, fb = seen[keep], uv[keep], d[keep], fb[keep]
        rows.append((seen, np.full(len(seen), c), uv, d, projection_jacobian(cam, v[seen]),
                     np.exp(-(fb / fb_tolerance) ** 2)))
    if not rows:
        return _no_rows()
    cols = [np.concatenate(x) for x in zip(*rows)]
    return VertexFlow(cols[0].astype(np.int64), cols[1].astype(np.int64), *cols[2:])


def _mask(mask: np.ndarray, cam: Camera, name: str) -> np.ndarray:
    m = np.asarray(mask)
    if m.shape != (cam.height, cam.width) or m.dtype != bool:
        raise ValueError(f"{name}: camera {cam.name!r}: expected a ({cam.height}, {cam.width}) bool "
                         f"mask, got {m.shape} {m.dtype}")
    return m


class PointTracks:
    """2D tracks of the vertices' material points, one per (camera, vertex), carried by the flow.

    Re-measuring the flow each frame at the projection of the latest mesh makes every anchor
    relative: whatever the tracker got wrong at frame t-1 stays, and errors add up. A track
    instead starts where a vertex is first seen and then follows the image content, so its
    point is where that material point is now, whatever the mesh did: an absolute target
    (measured on the dancer: with exact targets, relative anchors end at 1.05% of height after
    30 frames, absolute ones at 0.73%, geometry alone 1.21%).

    Each track is matched against its *template*, the frame where it started, not frame by
    frame: chaining per-frame flows adds up each step's error (every flow under-estimates the
    motion a little, and a per-step bias grows into a lag), whereas the point found in frame t
    from the template carries one match's error, whatever the track's age. After
    ``max_age`` frames a track's template moves to its latest frame (appearance changes as
    the surface turns). A track ends when its vertex is no longer seen, when the
    forward-backward check drops it, or when it is more than ``max_offset`` pixels from its
    vertex's projection (it slid onto something else); the vertex gets a new track at its
    projection when next seen.

    With *keys* (``set_keys``: the reference frame's images and the reference mesh's
    projections in them, where a vertex's material point is right by definition) a track is
    tied to its vertex's material point across losses: each frame every seen vertex with a key
    in that camera is matched from its key into the new frame (started at its live track's
    point, else at its projection) and, where the match passes the forward-backward check and
    lies within ``key_radius`` pixels of that start, the track takes it and restarts its
    template there. Where the key match fails (the surface turned, the patch changed) a track
    that descends from a key match goes on from its template; new tracks are only born by a key
    match (re-identification), never at the drifted projection, so what the tracker got wrong
    does not become a target. Vertices without a key in a camera (not seen there in the
    reference frame) get no rows from it.

    Parameters
    ----------
    n_cameras, n_vertices : int
    max_offset : float
        Pixels; see above.
    max_age : int
        Frames a template is used for (1: frame-to-frame flow).
    key_radius : float
        Pixels a key match may be from where it started (the live track's point, or the
        vertex's projection at t-1): the mesh's drift it can undo in one frame plus the
        frame's motion.

    Attributes
    ----------
    points : (C, V, 2) float64
        Each track's point in the last frame (pixels), NaN where there is no track.
    age : (C, V) int64
        Frames each track has been followed (0: no track).
    origin : (C, V, 2) float64
        Each track's point in its template frame (pixels), NaN where there is no track.
    template_age : (C, V) int64
        Frames since each track's template (1: the previous frame).
    keyed : (C, V) bool
        Whether each live track descends from a key match.
    key_points : (C, V, 2) float64 or None
        With keys: each vertex's projection in the reference frame, NaN where that camera did
        not see it.
    """

    def __init__(self, n_cameras: int, n_vertices: int, *, max_offset: float = 4.0,
                 max_age: int = 8, key_radius: float = 8.0) -> None:
        check_positive(max_offset, "max_offset")
        check_positive(key_radius, "key_radius")
        if isinstance(max_age, bool) or not isinstance(max_age, (int, np.integer)) or max_age < 1:
            raise ValueError(f"max_age: expected an integer >= 1, got {max_age!r}")
        self.points = np.full((n_cameras, n_vertices, 2), np.nan)
        self.age = np.zeros((n_cameras, n_vertices), np.int64)
        self.origin = np.full((n_cameras, n_vertices, 2), np.nan)
        self.template_age = np.zeros((n_cameras, n_vertices), np.int64)
        self.keyed = np.zeros((n_cameras, n_vertices), bool)
        self.max_offset = float(max_offset)
        self.max_age = int(max_age)
        self.key_radius = float(key_radius)
        self.key_points: np.ndarray | None = None
        self._keys: list[np.ndarray] | None = None  # the reference frame's grey images
        # the grey frames the live tracks' templates are in: _frames[k][c], k = frames ago - 1
        self._frames: list[list[np.ndarray]] = []

    def reset(self) -> None:
        """End every track (the keys stay)."""
        self.points[:] = np.nan
        self.origin[:] = np.nan
        self.age[:] = 0
        self.template_age[:] = 0
        self.keyed[:] = False
        self._frames = []

    def set_keys(self, cameras: Sequence[Camera], images: Sequence[np.ndarray], vertices: np.ndarray,
                 faces: np.ndarray, *, normals: np.ndarray | None = None,
                 masks: Sequence[np.ndarray] | None = None, edge_px: float = 0.0) -> None:
        """Key each vertex to the reference frame: ``images`` (C frames, ``masks`` their
        silhouettes) and ``vertices`` (V, 3) the reference mesh there (metres); the visibility
        test is ``visible_vertices``' with ``normals`` and ``edge_px``."""
        v = check_array(vertices, "vertices", shape=(self.points.shape[1], 3))
        f = check_array(faces, "faces", shape=(None, 3), dtype=np.int64)
        if len(cameras) != self.points.shape[0] or len(images) != len(cameras) or (
                masks is not None and len(masks) != len(cameras)):
            raise ValueError(f"images, masks: expected one per camera ({self.points.shape[0]}), got "
                             f"{len(images)} and {None if masks is None else len(masks)}")
        keys = np.full_like(self.points, np.nan)
        for c, cam in enumerate(cameras):
            seen = visible_vertices(cam, v, f, normals=normals, edge_px=edge_px)
            keys[c, seen] = cam.project(v[seen])
        self._keys = [_grey_blanked(images[c], None if masks is None else masks[c], cam, "", c)
                      for c, cam in enumerate(cameras)]
        self.key_points = keys

    def missing_frames(self) -> int:
        """How many template frames (before the previous frame's) the live tracks need and
        this object does not hold (after ``load_arrays``-style restores)."""
        return max(int(self.template_age.max(initial=0)) - len(self._frames), 0)

    def add_frames(self, cameras: Sequence[Camera], images: Sequence[Sequence[np.ndarray]],
                   masks: Sequence[Sequence[np.ndarray]] | None = None) -> None:
        """Append older template frames: ``images[j]`` (and ``masks[j]``), the C frames of the
        frame ``len(held) + j + 1`` frames before the previous one, in tracking order."""
        for j, ims in enumerate(images):
            self._frames.append([_grey_blanked(ims[c], None if masks is None else masks[j][c], cam, "", c)
                                 for c, cam in enumerate(cameras)])

    def step(self, cameras: Sequence[Camera], images0: Sequence[np.ndarray],
             images1: Sequence[np.ndarray], vertices: np.ndarray, faces: np.ndarray, *,
             normals: np.ndarray | None = None, masks0: Sequence[np.ndarray] | None = None,
             masks1: Sequence[np.ndarray] | None = None, fb_tolerance: float = 0.5,
             max_fb_error: float = 2.0, edge_px: float = 0.0) -> VertexFlow:
        """Carry the tracks from frame t-1 to frame t; the rows of the tracks that survive.

        ``vertices`` is the mesh at frame t-1 (where tracks start and end); the other
        arguments are ``vertex_flow``'s. The returned rows' ``pixel`` is each track's point at
        t-1, ``pixel + flow`` its point at t, ``confidence`` from the forward-backward check
        against the template.
        """
        n_cam = len(cameras)
        v = check_array(vertices, "vertices", shape=(self.points.shape[1], 3))
        f = check_array(faces, "faces", shape=(None, 3), dtype=np.int64)
        if n_cam != self.points.shape[0] or not (n_cam == len(images0) == len(images1)):
            raise ValueError(f"images0, images1: expected one image per camera ({self.points.shape[0]}), "
                             f"got {len(images0)} and {len(images1)}")
        if (masks0 is None) != (masks1 is None) or (masks0 is not None and not
                                                     n_cam == len(masks0) == len(masks1)):
            raise ValueError(f"masks0, masks1: expected both or neither, one mask per camera ({n_cam})")
        check_positive(fb_tolerance, "fb_tolerance")
        check_positive(max_fb_error, "max_fb_error")
        if len(self._frames) < int(self.template_age.max(initial=0)):
            # resumed without the template frames: continue each track from its last point
            self.origin[:] = self.points
            self.template_age[self.age > 0] = 1
        g0s, g1s = [], []
        for c, cam in enumerate(cameras):
            g0s.append(_grey_blanked(images0[c], None if masks0 is None else masks0[c], cam, "0", c))
            g1s.append(_grey_blanked(images1[c], None if masks1 is None else masks1[c], cam, "1", c))
        self._frames = [g0s] + self._frames  # _frames[k]: the frame k + 1 frames before t
        rows = []
        new_points = np.full_like(self.points, np.nan)
        new_origin = np.full_like(self.origin, np.nan)
        new_age = np.zeros_like(self.age)
        new_tage = np.zeros_like(self.template_age)
        new_keyed = np.zeros_like(self.keyed)
        keys = self._keys is not None
        for c, cam in enumerate(cameras):
            seen = np.flatnonzero(visible_vertices(cam, v, f, normals=normals, edge_px=edge_px))
            if len(seen) == 0:
                continue
            proj = cam.project(v[seen])
            last = self.points[c, seen]
            live = np.all(np.isfinite(last), axis=1) & (np.linalg.norm(last - proj, axis=1) <= self.max_offset)
            start = np.where(live[:, None], last, proj)  # the point at t-1
            p1 = np.full((len(seen), 2), np.nan)
            fb = np.full(len(seen), np.inf)
            by_key = np.zeros(len(seen), bool)
            if keys:
                r = np.flatnonzero(np.all(np.isfinite(self.key_points[c, seen]), axis=1))
                d1, e, found = _lk_from(self._keys[c], g1s[c], self.key_points[c, seen[r]], start[r])
                ok = found & (e <= max_fb_error) & (np.linalg.norm(d1 - start[r], axis=1) <= self.key_radius)
                r = r[ok]
                p1[r], fb[r], by_key[r] = d1[ok], e[ok], True
                live &= self.keyed[c, seen]  # only key descendants go on from their template
            follow = live & ~by_key
            tage = np.where(follow, self.template_age[c, seen], 0)
            renew = follow & (tage >= self.max_age)
            org = np.where(live[:, None], self.origin[c, seen], proj)
            org[renew] = last[renew]
            tage = np.where(follow & ~renew, tage, 0) + 1  # frames from the template to t
            if not keys:
                follow = np.ones(len(seen), bool)  # and new tracks start at the projection
            for k in np.unique(tage[follow]):
                r = np.flatnonzero(follow & (tage == k))
                d1, e, found = _lk_from(self._frames[k - 1][c], g1s[c], org[r], start[r])
                p1[r] = np.where(found[:, None], d1, np.nan)
                fb[r] = np.where(found, e, np.inf)
            org[by_key], tage[by_key] = p1[by_key], 0  # a key match restarts the template at t
            keep = fb <= max_fb_error
            s = seen[keep]
            rows.append((s, np.full(len(s), c), start[keep], p1[keep] - start[keep],
                         projection_jacobian(cam, v[s]), np.exp(-(fb[keep] / fb_tolerance) ** 2)))
            new_points[c, s] = p1[keep]
            new_origin[c, s] = org[keep]
            new_age[c, s] = np.where(live[keep], self.age[c, s], 0) + 1
            new_tage[c, s] = tage[keep]
            new_keyed[c, s] = keys
        self.points, self.origin, self.age, self.template_age = new_points, new_origin, new_age, new_tage
        self.keyed = new_keyed
        self._frames = self._frames[:max(int(self.template_age.max(initial=0)), 1)]
        if not rows:
            return _no_rows()
        cols = [np.concatenate(x) for x in zip(*rows)]
        return VertexFlow(cols[0].astype(np.int64), cols[1].astype(np.int64), *cols[2:])
