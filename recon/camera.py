"""The camera model: OpenCV pinhole with (k1, k2, p1, p2, k3) distortion.

Conventions (docs/conventions.md): ``x_cam = R @ x_world + t``; camera axes x right, y down,
z forward; pixel ``(u, v) = (column, row)`` with integer coordinates at pixel centres.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from mvtrack.checks import check_array

__all__ = ["Camera", "distort_normalized", "look_at_rotation"]

_ROTATION_TOL = 1e-6


@dataclass(frozen=True, eq=False)
class Camera:
    """A calibrated camera.

    Parameters
    ----------
    name : str
        Camera name, unique within a rig (used for file names).
    width, height : int
        Image size in pixels.
    K : (3, 3) float64
        Intrinsics ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]`` in pixels.
    dist : (5,) float64
        OpenCV distortion ``(k1, k2, p1, p2, k3)``.
    R : (3, 3) float64
        Rotation of ``cam_from_world``.
    t : (3,) float64
        Translation of ``cam_from_world`` in metres.

    Raises
    ------
    ValueError
        Naming the camera and the field: bad shape, non-finite values, ``R`` not a rotation,
        ``K`` not invertible, non-positive image size.
    """

    name: str
    width: int
    height: int
    K: np.ndarray
    dist: np.ndarray = field(default_factory=lambda: np.zeros(5))
    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    t: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        who = f"camera {self.name!r}"
        if not isinstance(self.name, str) or not self.name or "/" in self.name:
            raise ValueError(f"{who}: name must be a non-empty string without '/'")
        for attr in ("width", "height"):
            v = getattr(self, attr)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v <= 0:
                raise ValueError(f"{who}: {attr} must be a positive integer, got {v!r}")
            object.__setattr__(self, attr, int(v))
        K = check_array(self.K, f"{who}: K", shape=(3, 3), copy=True)
        dist = check_array(self.dist, f"{who}: dist", shape=(None,), copy=True)
        if dist.shape[0] not in (4, 5):
            raise ValueError(f"{who}: dist: expected 5 coefficients (k1, k2, p1, p2, k3), got {dist.shape[0]}")
        dist = np.concatenate([dist, np.zeros(5 - dist.shape[0])])
        R = check_array(self.R, f"{who}: R", shape=(3, 3), copy=True)
        t = check_array(self.t, f"{who}: t", shape=(3,), copy=True)
        if not np.allclose(K[2], [0.0, 0.0, 1.0]) or K[1, 0] != 0.0:
            raise ValueError(f"{who}: K: expected [[fx, s, cx], [0, fy, cy], [0, 0, 1]], got {K.tolist()}")
        if K[0, 0] <= 0 or K[1, 1] <= 0:
            raise ValueError(f"{who}: K is not invertible (fx={K[0, 0]}, fy={K[1, 1]} must be > 0)")
        orth = np.abs(R @ R.T - np.eye(3)).max()
        if orth > _ROTATION_TOL or np.linalg.det(R) < 0:
            raise ValueError(
                f"{who}: R is not a rotation (|R R^T - I| = {orth:.2e}, det = {np.linalg.det(R):.6f})"
            )
        for attr, val in (("K", K), ("dist", dist), ("R", R), ("t", t)):
            val.setflags(write=False)
            object.__setattr__(self, attr, val)

    # ------------------------------------------------------------------ geometry
    @property
    def center(self) -> np.ndarray:
        """(3,) float64 camera centre in world coordinates (metres)."""
        return -self.R.T @ self.t

    @property
    def cam_from_world(self) -> np.ndarray:
        """(4, 4) float64 homogeneous transform from world to camera coordinates."""
        T = np.eye(4)
        T[:3, :3] = self.R
        T[:3, 3] = self.t
        return T

    @property
    def has_distortion(self) -> bool:
        return bool(np.any(self.dist != 0.0))

    def to_camera(self, points_in_world: np.ndarray) -> np.ndarray:
        """(N, 3) float64 points in camera coordinates."""
        p = check_array(points_in_world, "points_in_world", shape=(None, 3))
        return p @ self.R.T + self.t

    def project_with_depth(self, points_in_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project world points to pixels, with distortion, as ``cv2.projectPoints``.

        Parameters
        ----------
        points_in_world : (N, 3) float64
            Points in metres.

        Returns
        -------
        uv : (N, 2) float64
            Pixel coordinates ``(u, v)``; meaningless where ``depth <= 0``.
        depth : (N,) float64
            ``z`` in camera coordinates (metres).
        """
        p = self.to_camera(points_in_world)
        z = p[:, 2]
        # points on or behind the camera plane get meaningless uv (documented), without warnings
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            x = p[:, 0] / z
            y = p[:, 1] / z
            xd, yd = distort_normalized(x, y, self.dist) if self.has_distortion else (x, y)
            K = self.K
            uv = np.stack([K[0, 0] * xd + K[0, 1] * yd + K[0, 2], K[1, 1] * yd + K[1, 2]], axis=1)
        return uv, z

    def project(self, points_in_world: np.ndarray) -> np.ndarray:
        """(N, 2) float64 pixel coordinates of (N, 3) world points (see ``project_with_depth``)."""
        return self.project_with_depth(points_in_world)[0]

    def undistort_pixels(self, uv: np.ndarray) -> np.ndarray:
        """Normalised image coordinates ``(x/z, y/z)`` of distorted pixels.

        Parameters
        ----------
        uv : (N, 2) float64
            Pixel coordinates.

        Returns
        -------
        (N, 2) float64
            Undistorted normalised coordinates (iterative inverse of the distortion model).
        """
        uv = check_array(uv, "uv", shape=(None, 2))
        K = self.K
        yd = (uv[:, 1] - K[1, 2]) / K[1, 1]
        xd = (uv[:, 0] - K[0, 2] - K[0, 1] * yd) / K[0, 0]
        if not self.has_distortion:
            return np.stack([xd, yd], axis=1)
        return _undistort_normalized(np.stack([xd, yd], axis=1), self.dist)

    def pixel_rays(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World rays through pixels.

        Parameters
        ----------
        uv : (N, 2) float64
            Pixel coordinates (distorted, as seen in the image).

        Returns
        -------
        origins : (N, 3) float64
            The camera centre, repeated (metres, world frame).
        directions : (N, 3) float64
            Unit ray directions in the world frame.
        """
        xy = self.undistort_pixels(uv)
        d_cam = np.concatenate([xy, np.ones((xy.shape[0], 1))], axis=1)
        d = d_cam @ self.R  # R^T applied to each row
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        return np.broadcast_to(self.center, d.shape).copy(), d

    def in_image(self, uv: np.ndarray) -> np.ndarray:
        """(N,) bool: pixel centres ``uv`` round to a pixel inside the image."""
        u = np.rint(uv[:, 0])
        v = np.rint(uv[:, 1])
        return (u >= 0) & (u < self.width) & (v >= 0) & (v < self.height)

    def replace(self, **changes) -> Camera:
        """A copy with some fields changed (validated again)."""
        fields = dict(name=self.name, width=self.width, height=self.height, K=self.K,
                      dist=self.dist, R=self.R, t=self.t)
        fields.update(changes)
        return Camera(**fields)

    def __repr__(self) -> str:
        return (f"Camera({self.name!r}, {self.width}x{self.height}, f=({self.K[0, 0]:.1f}, "
                f"{self.K[1, 1]:.1f}), center={np.round(self.center, 3).tolist()})")


def distort_normalized(x: np.ndarray, y: np.ndarray, dist: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV's distortion of normalised coordinates ``(x/z, y/z)``, elementwise (any shape).

    The one implementation of the model (docs/conventions.md): projection, undistortion and the
    carving's bounds all call it, so they agree to the last bit.
    """
    k1, k2, p1, p2, k3 = dist
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    return (x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y)


def _distort(xy: np.ndarray, dist: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distorted normalised coordinates and their (N, 2, 2) Jacobian."""
    k1, k2, p1, p2, k3 = dist
    x, y = xy[:, 0], xy[:, 1]
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    d_radial = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)  # d radial / d r2
    out = np.stack(distort_normalized(x, y, dist), axis=1)
    J = np.empty((xy.shape[0], 2, 2))
    J[:, 0, 0] = radial + 2 * x * x * d_radial + 2 * p1 * y + 6 * p2 * x
    J[:, 0, 1] = 2 * x * y * d_radial + 2 * p1 * x + 2 * p2 * y
    J[:, 1, 0] = 2 * x * y * d_radial + 2 * p1 * x + 2 * p2 * y
    J[:, 1, 1] = radial + 2 * y * y * d_radial + 6 * p1 * y + 2 * p2 * x
    return out, J


def _undistort_normalized(xy_d: np.ndarray, dist: np.ndarray, iters: int = 20) -> np.ndarray:
    """Invert the distortion by Newton's method (converges in a few steps inside the image)."""
    xy = xy_d.copy()
    for _ in range(iters):
        f, J = _distort(xy, dist)
        r = f - xy_d
        if np.abs(r).max(initial=0.0) < 1e-15:
            break
        xy -= np.linalg.solve(J, r[:, :, None])[:, :, 0]
    return xy


def look_at_rotation(eye: np.ndarray, target: np.ndarray, up: np.ndarray = (0.0, 0.0, 1.0)) -> np.ndarray:
    """(3, 3) float64 ``R`` of ``cam_from_world`` for a camera at ``eye`` looking at ``target``.

    The camera's y axis (down in the image) points along ``-up`` projected on the image plane.
    """
    eye = check_array(eye, "eye", shape=(3,))
    target = check_array(target, "target", shape=(3,))
    up = check_array(up, "up", shape=(3,))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("look_at_rotation: viewing direction is parallel to 'up'")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z])
