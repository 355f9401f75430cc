"""Degradations of rendered views, separate from the truth, each with a strength and a seed.

=================  =========================================================================
name               what it changes (nothing else)
=================  =========================================================================
``shadows``        darkens floor pixels outside the silhouette under the subject's cast shadow
                   (colour frames only; factor ``1 - 0.7 * strength``)
``occluders``      a static pillar near a camera hides a shoulder and upper arm in a
                   fraction ``strength`` of the views: painted into the colour frames and the
                   clean plate, and removed from the given masks; the exact masks are unchanged
``mask_noise``     flips given-mask pixels within 2 px of the silhouette boundary with
                   probability ``0.5 * strength``
``mask_holes``     punches ~``20 * strength`` small holes (radius 1-4 px) into each given mask
``calib_jitter``   perturbs the cameras written to calibration.json: rotation ``strength``
                   degrees, centre ``strength`` cm, focal ``strength`` % (standard deviations)
``compression``    JPEG round trip of the colour frames at quality ``95 - 85 * strength``
                   (the blocking and ringing of a low-bit-rate video)
``clutter``        the clean plate (and so every frame's background) blends by ``strength``
                   towards multi-coloured blotches about 0.3 m across (``render.studio``)
``camouflage``     a fraction ``strength`` of the subject's texture takes the plate's own
                   colours (``render.object_albedo``; the cluttered palette with ``clutter``)
``view_miss``      in a fraction ``strength`` of the frames, one random camera's given mask
                   loses a disk of a limb (0.12 m across at the limb's depth)
=================  =========================================================================
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import cv2
import numpy as np
from mvtrack.checks import check_array
from mvtrack.geometry import rotations_from_axis_angle
from mvtrack.recon.camera import Camera
from mvtrack.recon.raster import silhouette

__all__ = ["Degradations", "parse_degradations", "shadow_region", "apply_shadow", "Occluder",
           "make_occluder", "apply_occluder_image", "apply_occluder_mask", "mask_noise", "mask_holes",
           "jitter_camera", "compress", "ViewMiss", "view_miss", "apply_view_miss"]


@dataclass(frozen=True)
class Degradations:
    """Strengths in [0, 1] (0 = off) of each degradation (``calib_jitter`` up to 10)."""

    shadows: float = 0.0
    occluders: float = 0.0
    mask_noise: float = 0.0
    mask_holes: float = 0.0
    calib_jitter: float = 0.0
    compression: float = 0.0
    clutter: float = 0.0
    camouflage: float = 0.0
    view_miss: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            hi = 10.0 if f.name == "calib_jitter" else 1.0
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0.0 <= v <= hi:
                raise ValueError(f"degrade.{f.name}: expected a strength in [0, {hi:g}], got {v!r}")
            object.__setattr__(self, f.name, float(v))

    def active(self) -> dict[str, float]:
        """The non-zero strengths by name."""
        return {f.name: getattr(self, f.name) for f in fields(self) if getattr(self, f.name) > 0}


def parse_degradations(text: str | dict | Degradations | None) -> Degradations:
    """``"shadows=0.5,occluders=0.2"`` (or a dict) as :class:`Degradations`; a bare name means 1."""
    if text is None or isinstance(text, Degradations):
        return text or Degradations()
    if isinstance(text, dict):
        items = dict(text)
    else:
        items = {}
        for part in filter(None, (p.strip() for p in text.split(","))):
            key, _, val = part.partition("=")
            try:
                items[key.strip()] = float(val) if val else 1.0
            except ValueError:
                raise ValueError(f"degrade: {part!r}: strength must be a number") from None
    known = [f.name for f in fields(Degradations)]
    unknown = sorted(set(items) - set(known))
    if unknown:
        raise ValueError(f"degrade: unknown degradation(s) {unknown}; known: {known}")
    return Degradations(**items)


# ------------------------------------------------------------------------------ shadows
def shadow_region(camera: Camera, vertices: np.ndarray, faces: np.ndarray,
                  light_direction: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels seeing floor points shadowed from a directional light.

    The mesh is projected onto the floor z = 0 along ``light_direction`` (unit vector towards
    the light, positive z) and the flattened triangles are rasterised.
    """
    v = check_array(vertices, "vertices", shape=(None, 3))
    L = check_array(light_direction, "light_direction", shape=(3,))
    if L[2] <= 0.05:
        raise ValueError("light_direction: the light must be above the floor (z > 0.05)")
    flat = v - (v[:, 2] / L[2])[:, None] * L
    flat[:, 2] = 0.0
    return silhouette(camera, flat, faces)


def apply_shadow(image: np.ndarray, shadow: np.ndarray, floor: np.ndarray, subject: np.ndarray,
                 strength: float) -> np.ndarray:
    """Darken ``image`` (H, W, 3) uint8 on floor pixels in ``shadow`` and outside ``subject``.

    The shadow edge is softened over ~2 px, but only pixels of ``shadow & floor & ~subject``
    (dilated by the softening) change, and only darker.
    """
    soft = cv2.GaussianBlur(shadow.astype(np.float32), (5, 5), 1.0)
    factor = 1.0 - 0.7 * strength * soft
    factor[~floor | subject] = 1.0
    out = image.astype(np.float32) * factor[..., None]
    return np.minimum(np.rint(out), image).astype(np.uint8)


# ------------------------------------------------------------------------------ occluders
@dataclass(frozen=True)
class Occluder:
    """A pillar near one camera: the image rectangle ``[u0, u1) x [0, v1)`` it covers."""

    camera: str
    u0: int
    u1: int
    v1: int
    colour: tuple[int, int, int] = (70, 60, 55)

    def region(self, height: int, width: int) -> np.ndarray:
        m = np.zeros((height, width), dtype=bool)
        m[: self.v1, self.u0: self.u1] = True
        return m


def make_occluder(camera: Camera, first_mask: np.ndarray, rng: np.random.Generator) -> Occluder | None:
    """A pillar over one shoulder and upper arm of the subject's frame-0 silhouette.

    It spans from the top of the image down to ~55% of the silhouette's height, and from 4%
    to 28% of the silhouette's width away from its centre column on a random side: the
    shoulder and upper arm are there in every pose. Returns None when the subject is not
    visible.
    """
    rows = np.nonzero(first_mask.any(axis=1))[0]
    cols = np.nonzero(first_mask.any(axis=0))[0]
    if rows.size == 0:
        return None
    top, bottom, left, right = rows[0], rows[-1], cols[0], cols[-1]
    centre, w = 0.5 * (left + right), right - left + 1
    sign = 1 if rng.random() < 0.5 else -1
    a, b = sorted((centre + sign * 0.04 * w, centre + sign * 0.28 * w))
    u0 = int(np.clip(np.floor(a), 0, camera.width - 1))
    u1 = int(np.clip(np.ceil(b), u0 + 1, camera.width))
    v1 = int(top + 0.55 * (bottom - top + 1))
    return Occluder(camera.name, u0, u1, max(v1, 1))


def apply_occluder_image(image: np.ndarray, occ: Occluder) -> np.ndarray:
    """The colour frame or plate with the pillar painted over (vertical wood-like grain)."""
    out = image.copy()
    h = occ.v1
    u = np.arange(occ.u0, occ.u1)
    grain = (0.85 + 0.15 * np.sin(u * 0.9))[None, :, None]
    out[:h, occ.u0:occ.u1] = np.clip(np.asarray(occ.colour) * grain, 0, 255).astype(np.uint8)
    return out


def apply_occluder_mask(mask: np.ndarray, occ: Occluder) -> np.ndarray:
    """The given mask with the foreground hidden by the pillar removed (never adds any)."""
    return mask & ~occ.region(*mask.shape)


# ------------------------------------------------------------------------------ masks
def mask_noise(mask: np.ndarray, strength: float, rng: np.random.Generator) -> np.ndarray:
    """Flip pixels within 2 px of the silhouette boundary with probability ``0.5 * strength``."""
    k = np.ones((5, 5), np.uint8)
    m8 = mask.astype(np.uint8)
    band = (cv2.dilate(m8, k) > 0) & ~(cv2.erode(m8, k) > 0)
    flip = band & (rng.random(mask.shape) < 0.5 * strength)
    return mask ^ flip


def mask_holes(mask: np.ndarray, strength: float, rng: np.random.Generator) -> np.ndarray:
    """Remove ~``20 * strength`` discs of radius 1-4 px centred on foreground pixels."""
    ys, xs = np.nonzero(mask)
    n = rng.poisson(20.0 * strength)
    if ys.size == 0 or n == 0:
        return mask.copy()
    holes = np.zeros(mask.shape, np.uint8)
    pick = rng.integers(0, ys.size, size=n)
    for i, r in zip(pick, rng.integers(1, 5, size=n), strict=True):
        cv2.circle(holes, (int(xs[i]), int(ys[i])), int(r), 1, thickness=-1)
    return mask & ~(holes > 0)


# ------------------------------------------------------------------------------ calibration
def jitter_camera(camera: Camera, strength: float, rng: np.random.Generator) -> Camera:
    """A perturbed copy: rotation ``strength`` deg, centre ``strength`` cm, focal ``strength`` %."""
    if strength == 0:
        return camera
    w = np.radians(strength) * rng.standard_normal(3) / np.sqrt(3)
    R = rotations_from_axis_angle(w[None])[0] @ camera.R
    centre = camera.center + 0.01 * strength * rng.standard_normal(3) / np.sqrt(3)
    K = camera.K.copy()
    K[0, 0] *= 1 + 0.01 * strength * rng.standard_normal()
    K[1, 1] = K[0, 0] * camera.K[1, 1] / camera.K[0, 0]
    return camera.replace(K=K, R=R, t=-R @ centre)


# ------------------------------------------------------------------------------ compression
def compress(image: np.ndarray, strength: float) -> np.ndarray:
    """JPEG round trip of an (H, W, 3) uint8 RGB frame at quality ``95 - 85 * strength``."""
    if strength == 0:
        return image
    q = int(round(95 - 85 * strength))
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, q])
    if not ok:
        raise RuntimeError("compress: cv2.imencode failed")
    return cv2.imdecode(buf, cv2.IMREAD_COLOR)


# ------------------------------------------------------------------------------ view misses
@dataclass(frozen=True)
class ViewMiss:
    """One frame's segmentation miss: camera ``camera`` loses the disk of radius ``radius_m``
    (metres, at the limb's depth) around the world point ``centre`` from its given mask."""

    camera: int
    centre: tuple[float, float, float]
    radius_m: float = 0.06


def view_miss(vertices: np.ndarray, n_cameras: int, strength: float, seed: int, frame: int) -> ViewMiss | None:
    """The miss of ``frame`` (or None): with probability ``strength`` a random camera and a random
    limb point — a vertex among the 30% farthest from the body's vertical axis through its
    centroid, or below 40% of its height (arms, hands, legs, feet).

    The draw depends on ``(seed, frame)`` only, so every camera's render job agrees on it.
    """
    if strength <= 0:
        return None
    rng = np.random.default_rng([int(seed), 97, int(frame)])
    if rng.random() >= strength:
        return None
    v = check_array(vertices, "vertices", shape=(None, 3))
    axis = np.linalg.norm(v[:, :2] - v[:, :2].mean(axis=0), axis=1)
    z = v[:, 2]
    limb = (axis >= np.quantile(axis, 0.7)) | (z <= z.min() + 0.4 * (z.max() - z.min()))
    pick = rng.choice(np.flatnonzero(limb))
    return ViewMiss(int(rng.integers(n_cameras)), tuple(float(x) for x in v[pick]))


def apply_view_miss(mask: np.ndarray, camera: Camera, miss: ViewMiss) -> np.ndarray:
    """The given mask without the pixels within ``miss.radius_m`` (at the point's depth) of the
    projected centre (never adds any)."""
    (uv,), (depth,) = camera.project_with_depth(np.asarray([miss.centre], dtype=np.float64))
    out = mask.copy()
    if depth <= 0:
        return out
    r = miss.radius_m * camera.K[0, 0] / depth
    disk = np.zeros(mask.shape, np.uint8)
    cv2.circle(disk, (int(round(uv[0])), int(round(uv[1]))), max(int(round(r)), 1), 1, thickness=-1)
    return out & ~(disk > 0)
