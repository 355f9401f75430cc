"""Shared helpers of the importer tests (no tests here): a small known rig, tiny frames,
and comparisons with physical tolerances."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from mvtrack.recon.camera import Camera, look_at_rotation

# Why 1e-9: every format stores at least 16 significant digits in these fixtures (or exact
# Rodrigues/quaternion round trips), so only float rounding separates import from truth.
PARAM_TOL = 1e-9
# Why 1e-6 px: the same rounding, seen through projection of points metres away.
PIXEL_TOL = 1e-6


def rig(
    n: int = 3,
    *,
    width: int = 40,
    height: int = 30,
    seed: int = 0,
    distortion: bool = False,
    skew: bool = False,
) -> list[Camera]:
    """``n`` cameras on a ring looking at (0, 0, 1), with varied intrinsics."""
    rng = np.random.default_rng(seed)
    cams = []
    for i in range(n):
        a = 2 * np.pi * i / n + 0.3
        eye = np.array([3 * np.cos(a), 3 * np.sin(a), 1.2 + 0.3 * i])
        R = look_at_rotation(eye, np.array([0.1, -0.05, 1.0]))
        fx, fy = rng.uniform(30, 60), rng.uniform(30, 60)
        K = np.array(
            [
                [fx, rng.uniform(-0.5, 0.5) if skew else 0.0, (width - 1) / 2 + rng.uniform(-3, 3)],
                [0.0, fy, (height - 1) / 2 + rng.uniform(-3, 3)],
                [0.0, 0.0, 1.0],
            ]
        )
        dist = rng.normal(0, 0.05, 5) if distortion else np.zeros(5)
        cams.append(Camera(f"cam{i + 1}", width, height, K, dist, R, -R @ eye))
    return cams


def assert_same_camera(a: Camera, b: Camera, *, t_scale: float = 1.0) -> None:
    """Same intrinsics, pose and projection.

    ``b``'s world unit is ``t_scale`` times smaller than ``a``'s (``b`` imported from a source in
    ``a``'s unit and converted to metres): ``b.t * t_scale`` is compared with ``a.t`` and a point
    ``X`` of ``a`` is ``X / t_scale`` for ``b``.
    """
    assert (a.width, a.height) == (b.width, b.height), (a.name, b.name)
    np.testing.assert_allclose(b.K, a.K, atol=PARAM_TOL * max(1.0, np.abs(a.K).max()), rtol=0)
    np.testing.assert_allclose(b.dist, a.dist, atol=PARAM_TOL, rtol=0)
    np.testing.assert_allclose(b.R, a.R, atol=PARAM_TOL, rtol=0)
    np.testing.assert_allclose(b.t * t_scale, a.t, atol=PARAM_TOL, rtol=0)
    pts = world_points()
    np.testing.assert_allclose(b.project(pts / t_scale), a.project(pts), atol=PIXEL_TOL, rtol=0)


def world_points(seed: int = 1) -> np.ndarray:
    """(50, 3) points around the rig's target (metres)."""
    return np.random.default_rng(seed).uniform([-0.5, -0.5, 0.5], [0.5, 0.5, 1.5], (50, 3))


def frame_image(width: int, height: int, value: int) -> np.ndarray:
    """(H, W, 3) uint8 BGR test frame with a gradient so frames differ."""
    u = np.arange(width, dtype=np.int64)[None, :, None]
    v = np.arange(height, dtype=np.int64)[:, None, None]
    c = np.arange(3, dtype=np.int64)[None, None, :]
    return ((u * 5 + v * 3 + c * 40 + value * 17) % 256).astype(np.uint8)


def write_png(path: Path, image: np.ndarray) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), image)
    return path


def write_video(path: Path, width: int, height: int, n: int, *, start: int = 0) -> Path:
    """A tiny MJPG AVI of ``n`` frames (a non-mp4 container, as in the studio set)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 25.0, (width, height))
    assert w.isOpened()
    for i in range(n):
        w.write(frame_image(width, height, start + i))
    w.release()
    return path


def lie_about_frame_count(path: Path, announced: int) -> Path:
    """Rewrite an AVI's header frame counts (main header ``dwTotalFrames`` and the video
    stream's ``dwLength``) to ``announced``, as the studio set's writer did (428 for 426)."""
    import struct

    data = bytearray(path.read_bytes())
    # 'avih' chunk: fourcc, size, then MicroSecPerFrame, MaxBytesPerSec, Padding, Flags, TotalFrames
    # 'strh' chunk: fourcc, size, then fccType, fccHandler, Flags, Priority+Language,
    # InitialFrames, Scale, Rate, Start, Length
    for tag, offset in ((b"avih", 8 + 16), (b"strh", 8 + 32)):
        struct.pack_into("<I", data, data.index(tag) + offset, announced)
    path.write_bytes(bytes(data))
    cap = cv2.VideoCapture(str(path))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == announced  # the reader believes it
    cap.release()
    return path


def decode_all(path: Path) -> list[np.ndarray]:
    cap = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        frames.append(f)
    cap.release()
    return frames
