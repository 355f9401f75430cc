"""Silhouette refinement: the paper's "additional optimization" after EM.

The EM fit is pulled onto the input silhouettes of every camera under the same patch rigidity
term (Eq. 4), by damped Gauss-Newton (Levenberg-Marquardt) on the patch motions, 6 unknowns
per patch as in the M-step (axis-angle about the moved centre, translation). Per camera and
iteration the current mesh is rasterised (a ``rasterize`` callable returning per-pixel face
indices: ``track`` knows no camera model or rasteriser, the caller hands them in), and two
kinds of scalar pixel residuals are formed from signed distance fields of the silhouettes
(``geometry.mask_signed_distance`` negated: negative inside):

- rim: vertices on the contour generator (normal near-perpendicular to the viewing ray) that
  project onto the rendered silhouette's boundary, where the surface seen just inside belongs
  to their own or a neighbouring patch (not to a part in front of them). Along the vertex's
  projected normal m, the rendered boundary crossing s_r and the input boundary crossing s_i
  (the nearest one within ``search_range`` whose orientation agrees with m) are found; the
  residual s_r - s_i is how far the rendered contour must move along m. Measuring both
  boundaries the same way (same smoothing, same distance transform) makes the mesh that renders
  exactly the input silhouette a fixed point, whatever the pixel grid.
- outside: any other vertex inside the rendered silhouette but more than ``outside_margin``
  outside the input one (every surface point lies inside every silhouette), pulled in along the
  input distance field's gradient.

Residuals are converted to metres through the projection's Jacobian (so the silhouette term and
the rigidity term are both square metres), weighted by a Huber or Tukey function of the pixel
residual, and by a per-camera weight that shrinks a camera whose mean residual or silhouette
error is far above the other cameras' median (one bad mask cannot drag the mesh). An anchor term
(the M-step's data term with the EM mesh as observations) keeps the vertices the silhouettes do
not see near their EM positions. A step is kept only if it does not increase the
camera-weighted silhouette error; otherwise the damping grows and the step is retried from the
same motions.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import cv2
import numpy as np
import scipy.sparse as sp
from mvtrack.checks import EmptyResultError, check_array, check_positive
from mvtrack.geometry import mask_signed_distance, nearest_rotation, rigid_damping, sample_bilinear, vertex_normals
from mvtrack.track.deform import Motions
from mvtrack.track.em import Tracker

__all__ = ["RefineConfig", "RefineResult", "SilhouetteCamera", "refine_silhouettes"]

_NEAR = 1e-3  # metres: vertices closer than this to the camera plane are ignored
_ROBUST = ("huber", "tukey")


@runtime_checkable
class SilhouetteCamera(Protocol):
    """What refinement needs of a camera (``recon.camera.Camera`` satisfies it).

    Attributes
    ----------
    width, height : int
        Image size W, H in pixels.
    center : (3,) float64
        Camera centre, world frame, metres.
    """

    width: int
    height: int

    @property
    def center(self) -> np.ndarray: ...

    def project_with_depth(self, points_in_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3) world points -> pixels (N, 2) (u = column, v = row, integer = pixel centre)
        and camera-frame depth (N,) in metres."""
        ...


# rasterize(camera, vertices (V, 3), faces (F, 3)) -> (H, W) int64 index of the nearest face
# covering each pixel centre, -1 where none (``recon.raster.rasterize(...).face``)
Rasterize = Callable[[SilhouetteCamera, np.ndarray, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class RefineConfig:
    """Options of the silhouette refinement (DESIGN.md section 4, track, last item).

    Attributes
    ----------
    enabled : bool
        Run refinement after each frame's EM (the pipeline's switch; off by default).
    iterations : int
        Maximal Gauss-Newton iterations per frame (each renders every camera once).
    search_range : float
        Pixels searched along the projected normal for the input contour (both ways); also
        the largest outside distance pulled in.
    search_step : float
        Sampling step of that search, pixels (crossings are interpolated between samples).
    rim_cosine : float
        A vertex is a rim candidate when |cos(normal, viewing ray)| is below this.
    rim_band : float
        ... and it projects within this many pixels of the rendered silhouette's boundary.
    edge_agreement : float
        An input crossing is accepted when the input distance field grows along the projected
        normal at least this fast (the cosine between the normal and the contour's normal).
    outside_margin : float
        Vertices more than this many pixels outside an input silhouette are pulled in (the
        residual is the excess over the margin).
    mask_smoothing : float
        Standard deviation (pixels) of a Gaussian applied to each input silhouette before its
        distance transforms, re-thresholded at one half: flipped pixels along a noisy boundary
        then no longer create contours of their own. 0 uses the masks as given.
    noise_scale : float
        Boundary noise (pixels) at which a camera's silhouette term is halved: each mask's noise
        is estimated as the pixels where it differs from its smoothed self per boundary pixel of
        the latter (about 0.01 for a clean mask, 0.5 when a quarter of the pixels within 2 px of
        the contour are flipped), and its rows weighted by 1 / (1 + (noise / noise_scale)^2), as
        in weighted least squares. 0 disables it.
    robust : {"huber", "tukey"}
        Weight function of the pixel residuals.
    robust_scale : float
        Its scale in pixels (Huber's k, Tukey's c).
    camera_outlier_ratio : float
        A camera whose mean absolute residual exceeds this many times the median over cameras
        (floored at 0.5 px) is down-weighted by (ratio * median / mean)^4 (likewise for its silhouette error).
    silhouette_weight : float
        Weight of the silhouette term (residuals in metres) ...
    rigidity_weight : float
        ... against the rigidity term (Eq. 4).
    anchor_weight : float
        Weight of a term keeping every vertex's own-patch prediction near its EM position (the
        M-step's data term with the EM mesh as observations). Silhouettes constrain the rim
        only: without it the rest of the mesh relaxes toward the rigidity term's optimum (the
        reference's shape) and away from the EM fit. 0 disables it.
    damping : float
        Initial Levenberg-Marquardt damping per patch vertex (as the M-step's); multiplied by
        4 after a rejected step, halved after an accepted one (not below a hundredth of this).
    convergence : float
        Stop when an accepted step moves no patch centre more than this (meanEdge).
    seed_next_frame : bool
        The refined motions start the next frame's EM (else the EM result does).
    """

    enabled: bool = False
    iterations: int = 20
    search_range: float = 20.0
    search_step: float = 0.5
    rim_cosine: float = 0.35
    rim_band: float = 1.5
    edge_agreement: float = 0.3
    outside_margin: float = 1.0
    mask_smoothing: float = 1.0
    noise_scale: float = 0.25
    robust: str = "huber"
    robust_scale: float = 1.0
    camera_outlier_ratio: float = 3.0
    silhouette_weight: float = 50.0
    rigidity_weight: float = 1.0
    anchor_weight: float = 1.0
    damping: float = 1.0
    convergence: float = 0.005
    seed_next_frame: bool = True

    def __post_init__(self) -> None:
        for name in ("enabled", "seed_next_frame"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"RefineConfig.{name}: expected a bool, got {getattr(self, name)!r}")
        if isinstance(self.iterations, bool) or not isinstance(self.iterations, int) \
                or self.iterations < 1:
            raise ValueError(f"RefineConfig.iterations: expected an int >= 1, got {self.iterations!r}")
        for name in ("search_range", "search_step", "rim_band", "robust_scale",
                     "camera_outlier_ratio", "silhouette_weight", "rigidity_weight", "damping",
                     "convergence"):
            check_positive(getattr(self, name), f"RefineConfig.{name}")
        check_positive(self.outside_margin, "RefineConfig.outside_margin", allow_zero=True)
        check_positive(self.mask_smoothing, "RefineConfig.mask_smoothing", allow_zero=True)
        check_positive(self.anchor_weight, "RefineConfig.anchor_weight", allow_zero=True)
        check_positive(self.noise_scale, "RefineConfig.noise_scale", allow_zero=True)
        if self.search_step > self.search_range:
            raise ValueError(f"RefineConfig.search_step: must be <= search_range "
                             f"({self.search_range}), got {self.search_step}")
        if not 0.0 < self.rim_cosine < 1.0:
            raise ValueError(f"RefineConfig.rim_cosine: expected a value in (0, 1), got {self.rim_cosine!r}")
        if not 0.0 <= self.edge_agreement < 1.0:
            raise ValueError(f"RefineConfig.edge_agreement: expected a value in [0, 1), got "
                             f"{self.edge_agreement!r}")
        if self.camera_outlier_ratio < 1.0:
            raise ValueError(f"RefineConfig.camera_outlier_ratio: expected >= 1, got "
                             f"{self.camera_outlier_ratio!r}")
        if self.robust not in _ROBUST:
            raise ValueError(f"RefineConfig.robust: expected one of {_ROBUST}, got {self.robust!r}")


@dataclass(frozen=True)
class RefineResult:
    """The refined mesh of one frame.

    Attributes
    ----------
    motions : Motions
        Refined patch motions (the best iterate).
    vertices : (V, 3) float64
        Blended vertices (Eq. 2), world frame, metres.
    normals : (V, 3) float64
        Their unit vertex normals.
    error_before, error_after : (C,) float64
        Per camera |rendered XOR input| / |input| of the EM result and of the refined mesh,
        as rendered by the given ``rasterize`` (NaN for a camera with an empty input mask).
    camera_weights : (C,) float64
        The per-camera robust weights of the last iteration, in [0, 1].
    mask_noise : (C,) float64
        Estimated boundary noise of each input mask, pixels (see ``noise_scale``).
    iterations : int
        Iterations run (accepted and rejected steps).
    accepted : int
        Steps kept.
    """

    motions: Motions
    vertices: np.ndarray
    normals: np.ndarray
    error_before: np.ndarray
    error_after: np.ndarray
    camera_weights: np.ndarray
    mask_noise: np.ndarray
    iterations: int
    accepted: int


def _smooth(mask: np.ndarray, sigma: float) -> np.ndarray:
    """The mask blurred by a Gaussian of ``sigma`` pixels and thresholded at 1/2."""
    if sigma == 0:
        return mask
    blurred = cv2.GaussianBlur(mask.astype(np.float32), (0, 0), sigma)
    return blurred > 0.5


def _boundary_noise(mask: np.ndarray, smoothed: np.ndarray) -> float:
    """Pixels where ``mask`` differs from its smoothed version, per boundary pixel of the
    latter: roughly the mask's boundary noise in pixels (0 for an empty mask)."""
    s8 = smoothed.astype(np.uint8)
    boundary = np.count_nonzero(s8 - cv2.erode(s8, np.ones((3, 3), np.uint8)))
    return float(np.count_nonzero(mask ^ smoothed)) / boundary if boundary else 0.0


def _crossings(phi: np.ndarray, s: np.ndarray, centre: np.ndarray, slope_min: float) -> np.ndarray:
    """Per row, the upward zero crossing of ``phi`` (n, S) sampled at ``s`` (S,) nearest to
    ``centre`` (n,) with slope >= ``slope_min``, linearly interpolated; NaN if none."""
    a, b = phi[:, :-1], phi[:, 1:]
    ds = s[1] - s[0]
    up = (a <= 0.0) & (b > 0.0) & ((b - a) >= slope_min * ds)
    with np.errstate(divide="ignore", invalid="ignore"):
        pos = s[None, :-1] + ds * (-a / (b - a))
    dist = np.where(up, np.abs(pos - centre[:, None]), np.inf)
    j = np.argmin(dist, axis=1)
    rows = np.arange(len(phi))
    return np.where(np.isfinite(dist[rows, j]), pos[rows, j], np.nan)


def _projection_jacobian(camera: SilhouetteCamera, x: np.ndarray, h: float) -> np.ndarray:
    """(n, 2, 3) d(pixel)/d(world point) by central differences of step ``h`` metres."""
    n = len(x)
    pts = np.concatenate([x + h * e for e in np.eye(3)] + [x - h * e for e in np.eye(3)])
    uv, _ = camera.project_with_depth(pts)
    uv = uv.reshape(2, 3, n, 2)
    return ((uv[0] - uv[1]) / (2 * h)).transpose(1, 2, 0)


@dataclass(frozen=True)
class _Rows:
    """Scalar residuals e = r + a . dx of one evaluation (a unit, r metres)."""

    vertex: np.ndarray  # (n,) int64
    direction: np.ndarray  # (n, 3) unit a
    residual: np.ndarray  # (n,) metres
    weight: np.ndarray  # (n,) robust x camera weight


@dataclass(frozen=True)
class _Evaluation:
    rows: _Rows
    error: np.ndarray  # (C,) silhouette error per camera
    smoothed_error: np.ndarray  # (C,) the same against the smoothed masks (the LM's measure)
    camera_weights: np.ndarray  # (C,)


class _Problem:
    """The refinement of one frame: cameras, masks and the tracker's structures."""

    def __init__(self, tracker: Tracker, motions: Motions, cameras: Sequence[SilhouetteCamera],
                 masks: Sequence[np.ndarray], rasterize: Rasterize, cfg: RefineConfig) -> None:
        self.anchor = tracker.vertices_of(motions)  # the EM mesh
        p = tracker.patches
        self.face_patch = p.labels[tracker.reference.faces[:, 0]]
        near = np.eye(p.n_patches, dtype=bool)
        near[p.neighbours[:, 0], p.neighbours[:, 1]] = True
        near[p.neighbours[:, 1], p.neighbours[:, 0]] = True
        self.near_patch = near
        self.tracker, self.cameras, self.rasterize, self.cfg = tracker, cameras, rasterize, cfg
        self.faces = tracker.reference.faces
        self.masks = masks
        self.area = np.array([float(np.count_nonzero(m)) for m in masks])
        self.smoothed = [_smooth(m, cfg.mask_smoothing) for m in masks]
        self.sdf = [-mask_signed_distance(m) if a > 0 else None for m, a in zip(self.smoothed, self.area)]
        self.noise = noise = np.array([_boundary_noise(m, ms) for m, ms in zip(masks, self.smoothed)])
        self.noise_weight = 1.0 / (1.0 + (noise / cfg.noise_scale) ** 2) if cfg.noise_scale > 0 \
            else np.ones(len(masks))
        n = int(round(cfg.search_range / cfg.search_step))
        self.s = cfg.search_step * np.arange(-n, n + 1)
        self.h = 1e-3 * tracker.mean_edge
        x0, p = tracker.reference.vertices, tracker.patches
        self.offsets0 = x0 - p.centres[p.labels]
        self.damp_unit = rigid_damping(self.offsets0, p.labels, p.n_patches)

    def _visible(self, vertex: np.ndarray, uv: np.ndarray, m: np.ndarray,
                 face_patch: np.ndarray) -> np.ndarray:
        """(n,) bool: a rim candidate makes the contour, i.e. the surface seen at it or just
        inside it (0.5 and 1.5 px against its projected normal ``m`` (n, 2)) belongs to its own
        or a neighbouring patch, not to a part in front of it."""
        H, W = face_patch.shape
        ok = np.zeros(len(vertex), dtype=bool)
        own = self.tracker.patches.labels[vertex]
        for back in (0.0, 0.5, 1.5):
            p = np.rint(uv - back * m).astype(np.int64)
            p[:, 0] = np.clip(p[:, 0], 0, W - 1)
            p[:, 1] = np.clip(p[:, 1], 0, H - 1)
            seen = face_patch[p[:, 1], p[:, 0]]
            ok |= (seen >= 0) & self.near_patch[own, np.maximum(seen, 0)]
        return ok

    # ------------------------------------------------------------------ residuals
    def _robust(self, r_px: np.ndarray) -> np.ndarray:
        k = self.cfg.robust_scale
        a = np.abs(r_px)
        if self.cfg.robust == "huber":
            return np.where(a <= k, 1.0, k / np.maximum(a, 1e-12))
        return np.where(a < k, (1.0 - (a / k) ** 2) ** 2, 0.0)

    def _camera_rows(self, c: int, x: np.ndarray, n: np.ndarray):
        """(vertex, unit direction a, residual m, residual px) of camera c, and its error."""
        cam, cfg, sdf_in = self.cameras[c], self.cfg, self.sdf[c]
        H, W = cam.height, cam.width
        f = self.faces
        centre = np.asarray(cam.center, dtype=np.float64)
        # Front faces only: their union is the silhouette of a closed mesh, at half the cost.
        v0, v1, v2 = (x[f[:, j]] for j in range(3))
        front = np.einsum("ij,ij->i", np.cross(v1 - v0, v2 - v0), v0 - centre) < 0
        front_idx = np.flatnonzero(front)
        face_id = np.asarray(self.rasterize(cam, x, f[front_idx]))
        if face_id.shape != (H, W):
            raise ValueError(f"rasterize: expected a ({H}, {W}) face-index image, got {face_id.shape}")
        rendered = face_id >= 0
        face_patch = np.where(rendered, self.face_patch[front_idx[np.maximum(face_id, 0)]], -1)
        if sdf_in is None:
            return None, (float("nan"), float("nan"))
        # The rendered mask is smoothed like the input, so that the mesh rendering exactly the
        # input silhouette stays a fixed point.
        rendered_s = _smooth(rendered, cfg.mask_smoothing)
        error = (float(np.count_nonzero(rendered ^ self.masks[c])) / self.area[c],
                 float(np.count_nonzero(rendered_s ^ self.smoothed[c])) / self.area[c])
        uv, z = cam.project_with_depth(x)
        valid = (z > _NEAR) & (uv[:, 0] >= 1) & (uv[:, 0] <= W - 2) & (uv[:, 1] >= 1) \
            & (uv[:, 1] <= H - 2)
        ray = x - centre
        cos = np.einsum("ij,ij->i", n, ray) / np.linalg.norm(ray, axis=1)
        # The rendered distance field is only read near its boundary: crop to the silhouette.
        rows_any = np.flatnonzero(rendered_s.any(axis=1))
        cols_any = np.flatnonzero(rendered_s.any(axis=0))
        if len(rows_any) == 0:
            return None, error
        pad = int(np.ceil(2 * cfg.rim_band + 4))
        r0, c0 = max(rows_any[0] - pad, 0), max(cols_any[0] - pad, 0)
        sdf_r = -mask_signed_distance(rendered_s[r0:rows_any[-1] + pad + 1, c0:cols_any[-1] + pad + 1])
        origin = np.array([c0, r0], dtype=np.float64)
        phi_in = sample_bilinear(sdf_in, uv)
        phi_r = sample_bilinear(sdf_r, uv - origin)
        rim = np.flatnonzero(valid & (np.abs(cos) < cfg.rim_cosine) & (np.abs(phi_r) < cfg.rim_band))
        jac_rim = _projection_jacobian(cam, x[rim], self.h)
        m = np.einsum("nij,nj->ni", jac_rim, n[rim])  # the projected normal
        m /= np.maximum(np.linalg.norm(m, axis=1, keepdims=True), 1e-12)
        seen = self._visible(rim, uv[rim], m, face_patch)
        rim, jac_rim, m = rim[seen], jac_rim[seen], m[seen]
        # outside: in the rendered silhouette (as smoothed) but out of the input one
        out = np.flatnonzero(valid & ~(np.abs(cos) < cfg.rim_cosine) & (phi_r < 0)
                             & (phi_in > cfg.outside_margin) & (phi_in < cfg.search_range))
        idx = np.concatenate([rim, out])
        jac = np.concatenate([jac_rim, _projection_jacobian(cam, x[out], self.h)])
        d2 = np.zeros((len(idx), 2))
        r_px = np.full(len(idx), np.nan)
        # rim: contour displacement along the projected normal
        nr = len(rim)
        short = self.s[np.abs(self.s) <= cfg.rim_band + 1.5]
        line = uv[rim, None, :] + short[None, :, None] * m[:, None, :] - origin
        phi_r_line = sample_bilinear(sdf_r, line.reshape(-1, 2)).reshape(nr, -1)
        s_r = _crossings(phi_r_line, short, np.zeros(nr), 0.0)
        s_r = np.where(np.abs(s_r) <= cfg.rim_band + 1.0, s_r, np.nan)
        line = uv[rim, None, :] + self.s[None, :, None] * m[:, None, :]
        phi_in_line = sample_bilinear(sdf_in, line.reshape(-1, 2)).reshape(nr, -1)
        s_i = _crossings(phi_in_line, self.s, np.nan_to_num(s_r), cfg.edge_agreement)
        target = uv[rim] + np.nan_to_num(s_i)[:, None] * m
        at_border = (target[:, 0] < 1) | (target[:, 0] > W - 2) | (target[:, 1] < 1) \
            | (target[:, 1] > H - 2)
        r_px[:nr] = np.where(at_border, np.nan, s_r - s_i)
        d2[:nr] = m
        # outside: back into the input silhouette along its distance gradient
        uo = uv[out]
        gx = sample_bilinear(sdf_in, uo + [0.5, 0.0]) - sample_bilinear(sdf_in, uo - [0.5, 0.0])
        gy = sample_bilinear(sdf_in, uo + [0.0, 0.5]) - sample_bilinear(sdf_in, uo - [0.0, 0.5])
        g = np.stack([gx, gy], axis=1)
        gl = np.linalg.norm(g, axis=1)
        d2[nr:] = g / np.maximum(gl, 1e-12)[:, None]
        r_px[nr:] = np.where(gl > 1e-6, phi_in[out] - cfg.outside_margin, np.nan)
        a = np.einsum("nij,ni->nj", jac, d2)  # px per metre along the world direction
        s = np.linalg.norm(a, axis=1)
        ok = np.isfinite(r_px) & (s > 1e-9)
        a, s, r_px, idx = a[ok], s[ok], r_px[ok], idx[ok]
        return (idx, a / s[:, None], r_px / s, r_px), error

    def evaluate(self, motions: Motions) -> _Evaluation:
        x = self.tracker.vertices_of(motions)
        n = vertex_normals(x, self.faces)
        per_cam, errors = [], []
        for c in range(len(self.cameras)):
            rows, err = self._camera_rows(c, x, n)
            per_cam.append(rows)
            errors.append(err)
        cfg = self.cfg
        error, smoothed_error = (np.array(e) for e in zip(*errors))
        mean_abs = np.array([np.mean(np.abs(r[3])) if r is not None and len(r[3]) else np.nan
                             for r in per_cam])
        # A camera is down-weighted when its residuals or its silhouette error stand out.
        weights = np.minimum(_outlier_weights(mean_abs, cfg.camera_outlier_ratio, 0.5),
                             _outlier_weights(smoothed_error, cfg.camera_outlier_ratio, 0.01))
        parts = [(r[0], r[1], r[2], self._robust(r[3]) * w * wn)
                 for r, w, wn in zip(per_cam, weights, self.noise_weight) if r is not None and w > 0]
        if parts:
            rows = _Rows(*(np.concatenate([p[j] for p in parts]) for j in range(4)))
        else:
            rows = _Rows(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros(0), np.zeros(0))
        return _Evaluation(rows, error, smoothed_error, weights)

    # ------------------------------------------------------------------ solve
    def step(self, motions: Motions, rows: _Rows, damping: float) -> tuple[Motions, float]:
        """One damped Gauss-Newton step of silhouette + rigidity; (motions, max centre move)."""
        tr, cfg = self.tracker, self.cfg
        p = tr.patches.n_patches
        k = tr.patches.labels[rows.vertex]
        q = np.einsum("nij,nj->ni", motions.rotations[k], self.offsets0[rows.vertex])
        g = np.concatenate([np.cross(q, rows.direction), rows.direction], axis=1)  # (n, 6)
        w = cfg.silhouette_weight * rows.weight
        to_patch = sp.csr_matrix((w, (k, np.arange(len(k)))), shape=(p, len(k)))
        blocks = np.asarray(to_patch @ (g[:, :, None] * g[:, None, :]).reshape(-1, 36)
                            ).reshape(p, 6, 6)
        grad = np.asarray(to_patch @ (g * rows.residual[:, None]))
        blocks[:, np.arange(6), np.arange(6)] += damping * self.damp_unit
        v = self.anchor.shape[0]
        res = tr.solver.step(motions, self.anchor, tr.patches.labels, np.arange(v),
                             np.ones(v), data_scale=cfg.anchor_weight,
                             rigidity_scale=cfg.rigidity_weight, extra_blocks=blocks,
                             extra_grad=grad)
        new = Motions(nearest_rotation(res.motions.rotations), res.motions.centres)
        return new, res.max_move


def _outlier_weights(values: np.ndarray, ratio: float, floor: float) -> np.ndarray:
    """(C,) weights: 1 up to ``ratio`` times the median (at least ``floor``), then falling as
    the inverse fourth power; 0 where the value is NaN (a camera without data)."""
    ok = np.isfinite(values)
    if not np.any(ok):
        return np.zeros(len(values))
    thr = ratio * max(float(np.median(values[ok])), floor)
    safe = np.maximum(np.where(ok, values, 1.0), 1e-12 * thr)
    return np.where(ok, np.minimum(1.0, (thr / safe) ** 4), 0.0)


def _score(error: np.ndarray, weights: np.ndarray) -> float:
    ok = np.isfinite(error) & (weights > 0)
    return float(np.sum(weights[ok] * error[ok]) / max(np.sum(weights[ok]), 1e-300))


def refine_silhouettes(
    tracker: Tracker,
    motions: Motions,
    cameras: Sequence[SilhouetteCamera],
    masks: Sequence[np.ndarray],
    *,
    rasterize: Rasterize,
    config: RefineConfig | None = None,
) -> RefineResult:
    """Lower the silhouette error of one tracked frame under the patch rigidity prior.

    Parameters
    ----------
    tracker : Tracker
        The sequence's tracker (reference, patches, blending, rigidity terms, solver).
    motions : Motions
        The frame's EM result (P patches).
    cameras : sequence of C SilhouetteCamera
        Calibrated cameras (``recon.camera.Camera`` fits).
    masks : sequence of C (H, W) bool
        Input silhouettes, ``masks[c]`` of ``cameras[c]``'s image size.
    rasterize : callable
        ``rasterize(camera, vertices (V, 3) float64, faces (F, 3) int64) -> (H, W) int64``, the
        index into ``faces`` of the nearest face covering each pixel centre, -1 where none
        (``lambda c, v, f: recon.raster.rasterize(c, v, f).face``). Its silhouette is the one
        optimised (the evaluation's rasteriser makes it the one measured); the face indices
        tell which rim vertices make the contour rather than lie behind another part.
    config : RefineConfig, optional

    Returns
    -------
    RefineResult

    Raises
    ------
    ValueError
        Wrong number of masks, a mask of the wrong size or dtype, motions of another patch count.
    EmptyResultError
        Every input silhouette is empty.
    """
    cfg = config or RefineConfig()
    if len(masks) != len(cameras) or not cameras:
        raise ValueError(f"masks: expected one per camera ({len(cameras)}), got {len(masks)}")
    masks = [check_array(m, f"masks[{c}]", shape=(cam.height, cam.width), dtype=bool)
             for c, (m, cam) in enumerate(zip(masks, cameras))]
    if motions.rotations.shape[0] != tracker.n_patches:
        raise ValueError(f"motions: expected {tracker.n_patches} patches, got "
                         f"{motions.rotations.shape[0]}")
    problem = _Problem(tracker, motions, cameras, masks, rasterize, cfg)
    if not np.any(problem.area > 0):
        raise EmptyResultError("refine_silhouettes: every input silhouette is empty")
    ev = problem.evaluate(motions)
    before, weights0 = ev.error, ev.camera_weights
    best = _score(ev.smoothed_error, weights0)
    damping, floor = cfg.damping, 0.01 * cfg.damping
    accepted = iterations = 0
    while iterations < cfg.iterations and len(ev.rows.vertex):
        iterations += 1
        trial, move = problem.step(motions, ev.rows, damping)
        ev_trial = problem.evaluate(trial)
        score = _score(ev_trial.smoothed_error, weights0)
        if score <= best:
            motions, ev, best = trial, ev_trial, score
            accepted += 1
            damping = max(0.5 * damping, floor)
            if move < cfg.convergence * tracker.mean_edge:
                break
        else:
            damping *= 4.0
    vertices = tracker.vertices_of(motions)
    return RefineResult(
        motions=motions,
        vertices=vertices,
        normals=vertex_normals(vertices, tracker.reference.faces),
        error_before=before,
        error_after=ev.error,
        camera_weights=ev.camera_weights,
        mask_noise=problem.noise,
        iterations=iterations,
        accepted=accepted,
    )
