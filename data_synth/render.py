"""Rendering of a scene through a camera: exact silhouettes, shaded textured frames, clean plates.

The studio is a floor plane z = 0 inside a cylindrical back wall (radius ``WALL_RADIUS`` about
the world origin), both with procedural textures, ray-cast per pixel through the full camera
model (distortion included). Objects are rasterised with ``recon.raster.rasterize``, so the
nearest surface wins (correct occlusion) and the covered pixels are exactly the silhouette.
Surface texture is a solid texture evaluated at the rest (frame 0) position of each surface
point, interpolated with perspective-correct barycentrics, so it moves with the surface; shading
is Lambertian in the face normal of the current frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from mvtrack.checks import check_array
from mvtrack.recon.camera import Camera
from mvtrack.recon.raster import Fragments, rasterize

__all__ = ["Light", "WALL_RADIUS", "CLUTTER_PALETTE", "PLAIN_PLATE_COLOURS", "pixel_grid", "background_plate",
           "studio", "shade_objects", "render_view", "object_albedo", "plate_colours"]

WALL_RADIUS = 6.0  # metres
_PALETTE = np.array([  # base colours per object id (RGB in [0, 1]); cycled
    [0.80, 0.22, 0.18],
    [0.90, 0.45, 0.10],
    [0.25, 0.55, 0.85],
    [0.45, 0.75, 0.35],
    [0.80, 0.30, 0.55],
])


# the cluttered plate's blotch colours (RGB in [0, 1]): a multi-coloured studio wall and floor
CLUTTER_PALETTE = np.array([
    [0.20, 0.52, 0.55],  # teal
    [0.80, 0.64, 0.22],  # mustard
    [0.62, 0.30, 0.24],  # brick
    [0.28, 0.32, 0.56],  # slate blue
    [0.46, 0.52, 0.26],  # olive
    [0.80, 0.78, 0.70],  # off-white
])
# the plain plate's own colours: the warm wall panels and the grey floor, at their mean brightness
PLAIN_PLATE_COLOURS = np.array([
    [0.59, 0.55, 0.47],
    [0.51, 0.49, 0.46],
])


def plate_colours(clutter: float) -> np.ndarray:
    """(K, 3) RGB in [0, 1]: the colours of the plate ``studio(..., clutter=clutter)`` paints
    (what ``camouflage`` draws the subject's texture from)."""
    return CLUTTER_PALETTE if clutter > 0 else PLAIN_PLATE_COLOURS


@dataclass(frozen=True)
class Light:
    """A directional key light plus ambient.

    Attributes
    ----------
    direction : (3,) float
        Unit vector from the scene towards the light (world frame).
    ambient : float
        Fraction of the albedo lit regardless of orientation.
    """

    direction: tuple[float, float, float] = (0.35, -0.45, 0.82)
    ambient: float = 0.35

    def unit(self) -> np.ndarray:
        d = np.asarray(self.direction, dtype=np.float64)
        return d / np.linalg.norm(d)


def pixel_grid(camera: Camera) -> np.ndarray:
    """(H * W, 2) float64 pixel centres ``(u, v)`` in row-major order."""
    v, u = np.mgrid[0:camera.height, 0:camera.width]
    return np.stack([u.ravel(), v.ravel()], axis=1).astype(np.float64)


def _hash_noise(p: np.ndarray, scale: float, seed: int) -> np.ndarray:
    """Smooth value noise in [0, 1] at (N, 3) points, cell size ``scale`` metres (deterministic)."""
    q = p / scale + 17.0 * seed
    i = np.floor(q)
    f = q - i
    f = f * f * (3 - 2 * f)

    def h(c):
        return np.modf(np.abs(np.sin(c @ np.array([12.9898, 78.233, 37.719])) * 43758.5453))[0]

    out = 0.0
    for dx in (0, 1):
        for dy in (0, 1):
            for dz in (0, 1):
                w = ((f[:, 0] if dx else 1 - f[:, 0]) * (f[:, 1] if dy else 1 - f[:, 1])
                     * (f[:, 2] if dz else 1 - f[:, 2]))
                out = out + w * h(i + np.array([dx, dy, dz], dtype=np.float64))
    return out


def background_plate(camera: Camera, *, seed: int = 0, clutter: float = 0.0) -> np.ndarray:
    """The empty studio seen by ``camera``: (H, W, 3) uint8 RGB (see ``studio``)."""
    return studio(camera, seed=seed, clutter=clutter)[0]


def studio(camera: Camera, *, seed: int = 0, clutter: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The empty studio seen by ``camera``: textured floor and back wall.

    Parameters
    ----------
    camera : Camera
    seed : int
        Shifts the procedural noise (same seed, same plate).
    clutter : float
        In [0, 1]: blend towards a cluttered, multi-coloured plate — blotches about 0.3 m
        across (value noise quantised into ``CLUTTER_PALETTE``) on the wall and the floor.
        0 = the plain studio.

    Returns
    -------
    plate : (H, W, 3) uint8
        RGB image.
    floor : (H, W) bool
        Pixels whose ray meets the floor before the wall.
    """
    origins, dirs = camera.pixel_rays(pixel_grid(camera))
    o, d = origins, dirs
    # wall: |o_xy + t d_xy| = R, the far root
    a = d[:, 0] ** 2 + d[:, 1] ** 2
    b = 2 * (o[:, 0] * d[:, 0] + o[:, 1] * d[:, 1])
    c = o[:, 0] ** 2 + o[:, 1] ** 2 - WALL_RADIUS ** 2
    disc = np.maximum(b * b - 4 * a * c, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_wall = (-b + np.sqrt(disc)) / (2 * a)
        t_floor = np.where(d[:, 2] < -1e-9, -o[:, 2] / d[:, 2], np.inf)
    floor = t_floor < t_wall
    t = np.where(floor, t_floor, t_wall)
    t = np.where(np.isfinite(t), t, 50.0)
    p = o + t[:, None] * d
    n1 = _hash_noise(p, 0.35, seed)
    n2 = _hash_noise(p, 0.07, seed + 1)
    # floor: 0.5 m grey checker with noise; wall: warm vertical panels with a height gradient
    check = (np.floor(p[:, 0] / 0.5) + np.floor(p[:, 1] / 0.5)) % 2
    floor_rgb = (0.42 + 0.14 * check + 0.10 * n1 + 0.06 * n2)[:, None] * np.array([1.0, 0.97, 0.92])
    ang = np.arctan2(p[:, 1], p[:, 0])
    panel = (np.floor(ang / (2 * np.pi) * 48) % 2)
    grad = np.clip(p[:, 2] / 4.0, 0, 1)
    wall_rgb = ((0.55 + 0.08 * panel - 0.15 * grad + 0.12 * n1 + 0.06 * n2)[:, None]
                * np.array([0.95, 0.88, 0.75]))
    # floor darkens with distance (soft studio falloff)
    fall = 1.0 / (1.0 + 0.02 * np.linalg.norm(p[:, :2], axis=1) ** 2)
    rgb = np.where(floor[:, None], floor_rgb, wall_rgb)
    if clutter > 0:
        blotch = _hash_noise(p, 0.3, seed + 5)
        # value noise is bell-shaped: spread it before quantising so every colour appears
        idx = np.clip(((blotch - 0.2) / 0.6 * len(CLUTTER_PALETTE)).astype(np.int64), 0, len(CLUTTER_PALETTE) - 1)
        blotched = CLUTTER_PALETTE[idx] * (0.88 + 0.12 * n2)[:, None]
        rgb = (1.0 - clutter) * rgb + clutter * blotched
    rgb = np.where(floor[:, None], rgb * fall[:, None], rgb)
    img = np.clip(rgb * 255.0 + 0.5, 0, 255).astype(np.uint8)
    return img.reshape(camera.height, camera.width, 3), floor.reshape(camera.height, camera.width)


def _camouflage_level(fraction: float, seed: int) -> float:
    """The value-noise level below which a fraction ``fraction`` of space lies (the noise at
    20 000 fixed points: its quantile), so the patch pattern covers about that share."""
    if fraction <= 0:
        return -1.0
    if fraction >= 1:
        return 2.0
    pts = np.random.default_rng(12345).uniform(-1.0, 1.0, size=(20_000, 3)) + [0.0, 0.0, 1.0]
    return float(np.quantile(_hash_noise(pts, 0.07, seed + 11), fraction))


def object_albedo(rest_points: np.ndarray, object_id: np.ndarray, *, bodies: tuple[int, ...] = (),
                  seed: int = 0, camouflage: float = 0.0, camouflage_colours: np.ndarray | None = None) -> np.ndarray:
    """Solid texture: (N, 3) float64 RGB in [0, 1] at rest-pose points of objects ``object_id``.

    Objects listed in ``bodies`` get skin, shirt and trousers by rest height; every object
    carries stripes and noise at a few centimetres, so the surface is trackable. With
    ``camouflage`` = S > 0 about a fraction S of every object's surface (patches about 7 cm
    across, value noise below its S-quantile) takes colours of ``camouflage_colours`` (the
    plate's own, ``plate_colours``; patches of about 15 cm each), with a little noise.
    """
    base = _PALETTE[object_id % len(_PALETTE)].copy()
    z = rest_points[:, 2]
    body = np.isin(object_id, np.asarray(bodies, dtype=np.int64))
    shirt = body & (z > 0.92) & (z < 1.45)
    trousers = body & (z <= 0.92)
    base[body] = [0.85, 0.60, 0.45]  # skin
    base[shirt] = [0.25, 0.45, 0.70]
    base[trousers] = [0.30, 0.28, 0.35]
    stripes = 0.5 + 0.5 * np.sin(rest_points @ np.array([41.0, 23.0, 57.0]))
    n = _hash_noise(rest_points, 0.03, seed + 7)
    albedo = np.clip(base * (0.70 + 0.18 * stripes + 0.25 * n)[:, None], 0.0, 1.0)
    if camouflage > 0:
        colours = PLAIN_PLATE_COLOURS if camouflage_colours is None else np.asarray(camouflage_colours, float)
        patch = _hash_noise(rest_points, 0.07, seed + 11) < _camouflage_level(camouflage, seed)
        pick = _hash_noise(rest_points, 0.15, seed + 13)
        idx = np.clip(((pick - 0.2) / 0.6 * len(colours)).astype(np.int64), 0, len(colours) - 1)
        albedo[patch] = np.clip(colours[idx[patch]] * (0.95 + 0.1 * n[patch])[:, None], 0.0, 1.0)
    return albedo


def shade_objects(camera: Camera, fragments: Fragments, vertices: np.ndarray, faces: np.ndarray,
                  rest_vertices: np.ndarray, object_id: np.ndarray, *, light: Light = Light(),
                  bodies: tuple[int, ...] = (), seed: int = 0, camouflage: float = 0.0,
                  camouflage_colours: np.ndarray | None = None) -> np.ndarray:
    """Shaded colour of the covered pixels.

    Parameters
    ----------
    camera : Camera
    fragments : Fragments
        From ``rasterize(camera, vertices, faces)``.
    vertices, rest_vertices : (V, 3) float64
        Current and rest (texture) positions, metres.
    faces : (F, 3) int64
    object_id : (V,) int64
    bodies : tuple of int
        Object ids textured as clothed bodies.
    camouflage, camouflage_colours
        As in ``object_albedo``.

    Returns
    -------
    (N, 3) float64
        RGB in [0, 1] of the covered pixels in row-major order (``fragments.mask``).
    """
    cov = fragments.mask
    fidx = fragments.face[cov]
    bary = fragments.bary[cov]
    tri = faces[fidx]
    rest = np.einsum("nk,nkc->nc", bary, rest_vertices[tri])
    albedo = object_albedo(rest, object_id[tri[:, 0]], bodies=bodies, seed=seed, camouflage=camouflage,
                           camouflage_colours=camouflage_colours)
    v = vertices[tri]
    n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    lam = np.clip(n @ light.unit(), 0.0, 1.0)
    # a little light from the camera keeps faces turned away from the key light readable
    view = camera.center - np.einsum("nk,nkc->nc", bary, v)
    view /= np.linalg.norm(view, axis=1, keepdims=True)
    fill = 0.25 * np.abs(np.sum(n * view, axis=1))
    return albedo * np.clip(light.ambient + (1 - light.ambient) * lam + fill, 0.0, 1.3)[:, None]


def render_view(camera: Camera, vertices: np.ndarray, faces: np.ndarray, rest_vertices: np.ndarray,
                object_id: np.ndarray, background: np.ndarray, *, light: Light = Light(),
                bodies: tuple[int, ...] = (), seed: int = 0, camouflage: float = 0.0,
                camouflage_colours: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Colour frame and exact silhouette of one frame in one camera.

    Parameters
    ----------
    camera : Camera
    vertices : (V, 3) float64
        This frame's positions (metres, world).
    faces : (F, 3) int64
    rest_vertices : (V, 3) float64
        Frame-0 positions, where the solid texture is evaluated.
    object_id : (V,) int64
    background : (H, W, 3) uint8
        The clean plate (``background_plate``).
    bodies : tuple of int
        Object ids textured as clothed bodies (``SceneTruth.bodies``).
    camouflage, camouflage_colours
        As in ``object_albedo``: a fraction of the texture in the plate's colours.

    Returns
    -------
    image : (H, W, 3) uint8
        RGB, objects over the plate, nearest surface in front.
    mask : (H, W) bool
        Exact silhouette (pixel centres inside a projected triangle).
    """
    v = check_array(vertices, "vertices", shape=(None, 3))
    r = check_array(rest_vertices, "rest_vertices", shape=v.shape)
    bg = check_array(background, "background", shape=(camera.height, camera.width, 3), dtype=np.uint8)
    frags = rasterize(camera, v, faces)
    img = bg.copy()
    mask = frags.mask
    if mask.any():
        rgb = shade_objects(camera, frags, v, np.asarray(faces, np.int64), r, np.asarray(object_id, np.int64),
                            light=light, bodies=bodies, seed=seed, camouflage=camouflage,
                            camouflage_colours=camouflage_colours)
        img[mask] = np.clip(rgb * 255.0 + 0.5, 0, 255).astype(np.uint8)
    return img, mask
