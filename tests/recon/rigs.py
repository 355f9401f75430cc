"""Small analytic rigs and shapes for the recon tests (until and besides data_synth)."""

from __future__ import annotations

import numpy as np
import trimesh

from recon.camera import Camera, look_at_rotation
from recon.raster import silhouette


def ring(n: int = 8, width: int = 160, height: int = 120, *, radius: float = 3.0, z: float = 1.5,
         target=(0.0, 0.0, 0.8), fov_deg: float = 50.0, dist=None, jitter: float = 0.0,
         seed: int = 0) -> list[Camera]:
    """``n`` cameras on a horizontal circle looking at ``target`` (metres, world z up)."""
    rng = np.random.default_rng(seed)
    f = 0.5 * width / np.tan(np.radians(fov_deg) / 2)
    K = np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1.0]])
    cams = []
    for i in range(n):
        a = 2 * np.pi * i / n + jitter * rng.standard_normal()
        eye = np.array([radius * np.cos(a), radius * np.sin(a), z + jitter * rng.standard_normal()])
        R = look_at_rotation(eye, np.asarray(target, dtype=float))
        cams.append(Camera(f"cam{i:02d}", width, height, K, np.zeros(5) if dist is None else dist,
                           R, -R @ eye))
    return cams


def sphere(center=(0.0, 0.0, 0.8), radius: float = 0.4, subdivisions: int = 4):
    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return np.asarray(m.vertices) + np.asarray(center), np.asarray(m.faces, dtype=np.int64)


def box(center=(0.0, 0.0, 0.8), extents=(0.5, 0.3, 0.9)):
    m = trimesh.creation.box(extents=extents)
    return np.asarray(m.vertices) + np.asarray(center), np.asarray(m.faces, dtype=np.int64)


def masks_of(cameras, vertices, faces):
    return [silhouette(c, vertices, faces) for c in cameras]
