"""Camera rigs around a volume of interest: a ring at one height, or a dome of rings.

Every camera looks at ``target`` (the volume's centre by default) with the world +z up in its
image; the focal length (shared by the rig, as for identical studio cameras) is the largest that
keeps the eight corners of ``volume`` inside every image with ``margin`` to spare, so the subject
is framed fully in every view.
"""

from __future__ import annotations

import numpy as np
from mvtrack.checks import check_array, check_positive
from mvtrack.recon.camera import Camera, look_at_rotation

__all__ = ["ring_rig", "dome_rig", "DEFAULT_VOLUME"]

DEFAULT_VOLUME = (np.array([-1.0, -1.0, 0.0]), np.array([1.0, 1.0, 2.0]))  # metres


def _corners(volume) -> np.ndarray:
    lo = check_array(volume[0], "volume min", shape=(3,))
    hi = check_array(volume[1], "volume max", shape=(3,))
    if np.any(hi <= lo):
        raise ValueError(f"volume: max {hi.tolist()} must exceed min {lo.tolist()} on every axis")
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


def _distortion(distortion) -> np.ndarray:
    if distortion is None:
        return np.zeros(5)
    d = check_array(distortion, "distortion", shape=(None,))
    if d.shape[0] == 3:  # (k1, k2, k3): radial only
        return np.array([d[0], d[1], 0.0, 0.0, d[2]])
    if d.shape[0] == 5:
        return d
    raise ValueError(f"distortion: expected (k1, k2, k3) or (k1, k2, p1, p2, k3), got {d.shape[0]} values")


def _build(eyes: np.ndarray, target: np.ndarray, *, width: int, height: int, focal_px, fov_deg,
           volume, distortion, margin: float) -> list[Camera]:
    for name, v in (("width", width), ("height", height)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 8:
            raise ValueError(f"{name}: expected an image size >= 8 pixels, got {v!r}")
    if focal_px is not None and fov_deg is not None:
        raise ValueError("focal_px, fov_deg: give at most one")
    if not 0.0 <= margin < 0.5:
        raise ValueError(f"margin: expected a fraction in [0, 0.5), got {margin!r}")
    dist = _distortion(distortion)
    cx, cy = (width - 1) / 2.0, (height - 1) / 2.0
    Rs = [look_at_rotation(e, target) for e in eyes]
    if focal_px is not None:
        check_positive(focal_px, "focal_px")
        f = float(focal_px)
    elif fov_deg is not None:
        if not 1.0 <= fov_deg < 179.0:
            raise ValueError(f"fov_deg: expected a horizontal field of view in [1, 179) degrees, got {fov_deg!r}")
        f = 0.5 * width / np.tan(np.radians(fov_deg) / 2)
    else:
        corners = _corners(volume)
        f = np.inf
        for R, e in zip(Rs, eyes, strict=True):
            p = (corners - e) @ R.T
            if np.any(p[:, 2] <= 0.05):
                raise ValueError("radius: cameras are inside the volume of interest; increase it")
            x = np.abs(p[:, 0] / p[:, 2]).max()
            y = np.abs(p[:, 1] / p[:, 2]).max()
            f = min(f, (1 - margin) * cx / x, (1 - margin) * cy / y)
        # barrel/pincushion distortion moves the corners: shrink until they fit
        for _ in range(60):
            cams = _cameras(eyes, Rs, f, cx, cy, width, height, dist)
            uv = np.concatenate([c.project(corners) for c in cams])
            lo_px = margin * 0.5 * np.array([width, height])
            if np.all(uv >= lo_px - 0.5) and np.all(uv <= np.array([width, height]) - lo_px - 0.5):
                break
            f *= 0.97
        return cams
    return _cameras(eyes, Rs, f, cx, cy, width, height, dist)


def _cameras(eyes, Rs, f, cx, cy, width, height, dist) -> list[Camera]:
    K = np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])
    return [Camera(f"cam{i:02d}", int(width), int(height), K, dist, R, -R @ e)
            for i, (e, R) in enumerate(zip(eyes, Rs, strict=True))]


def _target(target, volume) -> np.ndarray:
    if target is None:
        return 0.5 * (np.asarray(volume[0], float) + np.asarray(volume[1], float))
    return check_array(target, "target", shape=(3,))


def ring_rig(n_cameras: int = 8, *, width: int = 640, height: int = 480, focal_px: float | None = None,
             fov_deg: float | None = None, radius: float = 3.5, elevation: float = 1.8,
             target=None, volume=DEFAULT_VOLUME, distortion=None, margin: float = 0.06,
             jitter: float = 0.0, seed: int = 0) -> list[Camera]:
    """C cameras evenly spaced on a horizontal circle, all looking at the volume.

    Parameters
    ----------
    n_cameras : int
        C, at least 1.
    width, height : int
        Image size in pixels.
    focal_px, fov_deg : float, optional
        Focal length in pixels, or horizontal field of view in degrees; by default the largest
        focal length that frames ``volume`` in every view with ``margin``.
    radius : float
        Horizontal distance of the cameras from the target (metres).
    elevation : float
        Height of the cameras above the floor (metres, world z).
    target : (3,) float64, optional
        Look-at point (metres); default the centre of ``volume``.
    volume : ((3,), (3,)) float64
        ``(min, max)`` corners of the volume of interest to frame (metres, world).
    distortion : sequence, optional
        ``(k1, k2, k3)`` radial or the full OpenCV ``(k1, k2, p1, p2, k3)``.
    margin : float
        Fraction of the half-image left free around the framed volume.
    jitter : float
        Standard deviation (metres) of a random offset of each camera position (seeded).
    seed : int

    Returns
    -------
    list of Camera
        Named ``cam00``, ``cam01``, ...
    """
    if isinstance(n_cameras, bool) or not isinstance(n_cameras, (int, np.integer)) or n_cameras < 1:
        raise ValueError(f"n_cameras: expected an integer >= 1, got {n_cameras!r}")
    check_positive(radius, "radius")
    tgt = _target(target, volume)
    a = 2 * np.pi * np.arange(n_cameras) / n_cameras - np.pi / 2  # cam00 in front (-y)
    eyes = np.stack([tgt[0] + radius * np.cos(a), tgt[1] + radius * np.sin(a),
                     np.full(n_cameras, float(elevation))], axis=1)
    eyes += jitter * np.random.default_rng(seed).standard_normal(eyes.shape)
    return _build(eyes, tgt, width=width, height=height, focal_px=focal_px, fov_deg=fov_deg,
                  volume=volume, distortion=distortion, margin=margin)


def dome_rig(n_cameras: int = 8, *, width: int = 640, height: int = 480, focal_px: float | None = None,
             fov_deg: float | None = None, radius: float = 3.5, elevations_deg=(10.0, 45.0),
             target=None, volume=DEFAULT_VOLUME, distortion=None, margin: float = 0.06,
             jitter: float = 0.0, seed: int = 0) -> list[Camera]:
    """C cameras on a hemisphere of ``radius`` around the target, in rings of given elevations.

    The cameras are shared out over the rings (the lower rings get the remainder), and each ring
    is rotated by half a step against the one below so that no two cameras are stacked.
    ``elevations_deg`` are the angles above the horizontal plane through the target (each in
    [-30, 80] degrees: a camera straight above would have no defined "up"). Other parameters as
    in :func:`ring_rig`.
    """
    if isinstance(n_cameras, bool) or not isinstance(n_cameras, (int, np.integer)) or n_cameras < 1:
        raise ValueError(f"n_cameras: expected an integer >= 1, got {n_cameras!r}")
    check_positive(radius, "radius")
    elev = [float(e) for e in elevations_deg]
    if not elev or any(not -30.0 <= e <= 80.0 for e in elev):
        raise ValueError(f"elevations_deg: expected angles in [-30, 80] degrees, got {elevations_deg!r}")
    tgt = _target(target, volume)
    n_ring = len(elev)
    counts = [n_cameras // n_ring + (1 if i < n_cameras % n_ring else 0) for i in range(n_ring)]
    eyes = []
    for i, (e, n) in enumerate(zip(elev, counts, strict=True)):
        if n == 0:
            continue
        a = 2 * np.pi * (np.arange(n) + 0.5 * (i % 2)) / n - np.pi / 2
        er = np.radians(e)
        eyes.append(np.stack([tgt[0] + radius * np.cos(er) * np.cos(a),
                              tgt[1] + radius * np.cos(er) * np.sin(a),
                              np.full(n, tgt[2] + radius * np.sin(er))], axis=1))
    eyes = np.concatenate(eyes)
    eyes += jitter * np.random.default_rng(seed).standard_normal(eyes.shape)
    return _build(eyes, tgt, width=width, height=height, focal_px=focal_px, fov_deg=fov_deg,
                  volume=volume, distortion=distortion, margin=margin)
