"""Observations for the tracker tests: ground-truth meshes sampled to noisy points with normals."""

from __future__ import annotations

import numpy as np
import trimesh


def sample_points(vertices: np.ndarray, faces: np.ndarray, n: int, *, noise: float,
                  seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` area-uniform surface samples (M, 3) with Gaussian noise ``noise`` metres per axis,
    and their face normals (M, 3)."""
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    pts, face = trimesh.sample.sample_surface(mesh, n, seed=seed)
    rng = np.random.default_rng(seed + 7919)
    return pts + rng.normal(0.0, noise, pts.shape), np.asarray(mesh.face_normals[face])
